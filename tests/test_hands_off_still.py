"""Hands off, the arm stays where it was let go, whatever the tool and pose: the limits' own motion (a joint held
at its margin, the posture pull near a singularity) must not become the admittance's motion."""

import numpy as np

from randomized import random_start, random_tool_toml
from wtp.model.robot import Kinematics
from wtp.model.tool import load_tool
from wtp.teach.scenario import scenario_from_dict
from wtp.teach.session import TeachSession

# probe 9's case: a 5.8 kg tool with tight [uncertainty] bounds, turned until joint 2 is held at its margin by a
# 3 N push; after the release the TCP rose 11 mm at up to 24 mm/s (joints 3 and 5 swinging at 2 rad/s, the free
# joints' Jacobian singular with joint 2 held), the contact wrench zero throughout
PROBE_TOOL = """format = 1
name = "rt02c"
mass_kg = 5.76234
com_m = [0.0108251, 0.0570209, 0.063751]
[inertia]
about_com_kgm2 = [[0.00268855, -0.000325167, 0.000102259], [-0.000325167, 0.00107914, 0.000204986],
                  [0.000102259, 0.000204986, 0.00308674]]
[mount]
position_m = [0.00858838, -0.00023863, 0.0379577]
rpy_deg = [-45.3837, 0, 164.745]
[tcp]
position_m = [0.00541254, 0.0285104, 0.359075]
rpy_deg = [-33.3526, -1.72937, -7.0015]
[grasp]
position_m = [-0.0166377, 0.0569628, 0.0463397]
[uncertainty]
mass_kg = 0.00145
com_m = [9.4e-06, 2.1e-05, 1.2e-05]
inertia_kgm2 = [1.0e-04, 7.5e-05, 4.8e-05, 1.3e-04, 5.7e-05, 7.7e-05]
"""
PROBE_STEPS = [
    {"action": "move", "offset_m": [0.0, 0.0, -0.05], "turn_deg": [0.0, 35.0, 0.0], "duration_s": 2.5},
    {"action": "hold", "duration_s": 0.5}, {"action": "release", "duration_s": 1.5},
    {"action": "push", "force_N": [2.0, 0.0, 0.0], "duration_s": 2.0}, {"action": "release", "duration_s": 1.0},
    {"action": "push", "force_N": [0.0, 0.0, -3.0], "duration_s": 2.0}, {"action": "release", "duration_s": 1.0}]


def _drift_mm(tmp_path, name: str, tool_text: str, steps: list, teach: dict | None = None, seed: int = 3) -> float:
    tool = tmp_path / f"{name}.toml"
    tool.write_text(tool_text)
    scenario = scenario_from_dict({"format": 1, "name": name, "tool": str(tool), "seed": seed,
                                   "teach": teach or {}, "steps": steps}, tmp_path / f"{name}_program.toml")
    summary = TeachSession(scenario).run(None).summary
    return summary["hold_drift_mm"]


def test_a_joint_held_at_its_margin_does_not_set_the_arm_moving_after_the_release(tmp_path):
    """Probe 9's session: drift at rest 10.2 mm before; the simulator's TCP within 0.5 mm now."""
    assert _drift_mm(tmp_path, "probe", PROBE_TOOL, PROBE_STEPS) < 0.5


def test_random_tools_let_go_at_random_poses_stay_put(tmp_path):
    """8 random tools (0.2-7 kg) started with 0-3 joints at their margins, pushed 15-40 N one way for 0.8 s, then
    let go for 1.5 s: the true TCP moves at most 0.75 mm once it has come to rest (`hold_drift_mm`). Before, three
    of them drifted 0.29, 1.12 and 1.20 mm; now 0.004-0.09 mm but one, 0.50 mm: the posture pull's own leak into the
    TCP (0.4 mm/s, joint 6 next to its margin), which the admittance no longer takes up and carries on."""
    rng = np.random.default_rng(2026)
    worst = 0.0
    for run in range(8):
        text = random_tool_toml(rng, f"tool{run}")
        (tmp_path / "k.toml").write_text(text)
        kin = Kinematics(load_tool(tmp_path / "k.toml"))
        margin = np.radians(5.0)
        while True:  # a start whose TCP is inside the default workspace box, 50 mm from its walls
            start_q = random_start(rng, kin.limits.position_lower + margin, kin.limits.position_upper - margin,
                                   kin.home)
            tcp = kin.frame_pose(start_q, "tcp")[1]
            if np.all(tcp > [-0.25, -0.75, 0.07]) and np.all(tcp < [0.95, 0.75, 1.25]):
                break
        direction = rng.normal(size=3)
        force = (rng.uniform(15, 40) * direction / np.linalg.norm(direction)).tolist()
        steps = [{"action": "push", "force_N": force, "duration_s": 0.8}, {"action": "release", "duration_s": 1.5}]
        drift = _drift_mm(tmp_path, f"r{run}", text, steps, {"start_q": start_q.tolist(), "settle_s": 0.1}, run)
        worst = max(worst, drift)
    assert worst < 0.75, worst
