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
