"""Sliding along a wall with a heavy tool: the reference never stops dead there (probe 9: a 5.2 kg tool on brisk
moves into the floor faulted as "overpowered", its contact estimate 146 N off)."""

import numpy as np

from randomized import random_tool_toml
from wtp.model.robot import Kinematics
from wtp.model.tool import load_tool
from wtp.recording.reader import read_recording
from wtp.teach.scenario import scenario_from_dict
from wtp.teach.session import TeachSession

BRISK = [{"action": "move", "offset_m": [0.0, -0.30, -0.06], "duration_s": 0.7}, {"action": "hold", "duration_s": 0.3},
         {"action": "move", "offset_m": [0.0, 0.55, 0.0], "duration_s": 0.9}, {"action": "hold", "duration_s": 0.3}]


def test_heavy_tools_slide_briskly_along_the_floor_without_a_dead_stop(tmp_path):
    """6 random tools of 3-7 kg, moved at up to 1.2 m/s down into a floor 0-20 mm under the TCP and along it: every
    session runs to its end (before: one "overpowered" fault), the reference's joint accelerations stay within 1.5x
    their limits (before: up to 87x, a dead stop from a residual into-wall speed of 2e-7 m/s), the contact estimate
    within 5 N of the operator's true force (before: up to 149 N off) and the true TCP within 0.05 mm of the floor."""
    rng = np.random.default_rng(7)
    for run in range(6):
        text = random_tool_toml(rng, f"tool{run}")
        while float(text.split("mass_kg = ")[1].split("\n")[0]) < 3.0:
            text = random_tool_toml(rng, f"tool{run}")
        tool = tmp_path / f"tool{run}.toml"
        tool.write_text(text)
        kin = Kinematics(load_tool(tool))
        floor = kin.frame_pose(kin.home, "tcp")[1][2] - rng.uniform(0.0, 0.02)
        scenario = scenario_from_dict({
            "format": 1, "name": f"wall{run}", "tool": str(tool), "seed": run,
            "safety": {"tcp_speed_max_m_s": 1.2, "tcp_angular_speed_max_rad_s": 3.0,
                       "workspace_min_m": [-0.3, -0.8, float(floor)]},
            "hand": {"stiffness_N_m": 900.0, "damping_N_s_m": 30.0, "force_max_N": 40.0},
            "steps": BRISK}, tmp_path / f"wall{run}.toml")
        summary = TeachSession(scenario).run(tmp_path / f"out{run}").summary
        recording = read_recording(tmp_path / f"out{run}" / "teach.mcap")
        acceleration = np.abs(np.diff(recording.qd_reference, axis=0)) / (kin.limits.acceleration * 0.002)
        error = np.linalg.norm(recording.wrenches["contact_unthresholded"][:, :3]
                               - recording.wrenches["operator_truth"][:, :3], axis=1)
        assert summary["ended_by"] == "script", (run, summary["ended_by"])
        assert acceleration.max() <= 1.5, (run, acceleration.max())
        assert error.max() < 5.0, (run, error.max())
        assert summary["workspace_margin_min_mm"] > -0.05, (run, summary["workspace_margin_min_mm"])


# probe 10's floor_slide_3: a 6.9 kg tool slid briskly along the floor; the slide left 1e-15 m/s into the wall with the
# reference 2e-7 m past it, which the box's scale turned into a dead stop from 1.28 rad/s: the sensor saturated
PROBE_TOOL = """format = 1
name = "w3"
mass_kg = 6.94276
com_m = [-0.00852531, 0.0481134, 0.0497572]
[geometry]
shape = "box"
size_m = [0.107582, 0.159234, 0.230766]
[mount]
position_m = [0, 0, 0.023388]
rpy_deg = [-0.129508, 0.22891, -10.2875]
[tcp]
position_m = [0.00892832, 0.0257752, 0.223891]
[grasp]
position_m = [0.01306, -0.0469984, 0.0310268]
"""


def test_a_rounding_level_speed_past_a_wall_does_not_stop_the_arm_dead(tmp_path):
    """Probe 10's case: the session runs to its end (before: a saturated sensor's fault), the reference within 1.5x
    its joints' acceleration limits (before: 70x)."""
    tool = tmp_path / "w3.toml"
    tool.write_text(PROBE_TOOL)
    kin = Kinematics(load_tool(tool))
    scenario = scenario_from_dict({
        "format": 1, "name": "floor_slide_3", "tool": str(tool), "seed": 3,
        "safety": {"tcp_speed_max_m_s": 1.2, "tcp_angular_speed_max_rad_s": 3.0,
                   "workspace_min_m": [-0.3, -0.8, 0.1247460530732517]},
        "hand": {"stiffness_N_m": 900.0, "damping_N_s_m": 30.0, "force_max_N": 40.0},
        "steps": BRISK + [{"action": "move", "offset_m": [0.0, 0.0, 0.25], "duration_s": 0.5},
                          {"action": "hold", "duration_s": 0.3}]}, tmp_path / "floor_slide_3.toml")
    summary = TeachSession(scenario).run(tmp_path / "out").summary
    recording = read_recording(tmp_path / "out" / "teach.mcap")
    acceleration = np.abs(np.diff(recording.qd_reference, axis=0)) / (kin.limits.acceleration * 0.002)
    assert summary["ended_by"] == "script", summary["ended_by"]
    assert acceleration.max() <= 1.5, acceleration.max()
