"""Script targets: each move's end against the script's target, with the reason when it is missed."""

import numpy as np

from wtp.teach.scenario import scenario_from_dict
from wtp.teach.script_targets import missed_lines, script_figures
from wtp.teach.session import TeachSession


def _program(steps, **teach):
    return {"format": 1, "name": "targets", "tool": "hollow_cylinder", "seed": 2,
            "teach": {"settle_s": 0.1, **teach}, "steps": steps}


def test_reachable_moves_are_reached_and_a_wall_is_named(tmp_path):
    """A 60 mm move and a 30 deg turn end within 10 mm / 5 deg of their targets; a move into the table is
    missed by about its depth below the workspace floor, with the workspace wall named as the reason."""
    steps = [{"action": "move", "offset_m": [0.0, 0.06, 0.0], "turn_deg": [0.0, 0.0, 30.0], "duration_s": 1.5},
             {"action": "hold", "duration_s": 0.5},
             {"action": "move", "offset_m": [0.0, 0.0, -0.40], "duration_s": 1.5},
             {"action": "hold", "duration_s": 0.3}]
    session = TeachSession(scenario_from_dict(_program(steps), tmp_path / "t.toml"))
    script = session.run(None).summary["script"]
    first, second = script["per_move"]
    assert not first["missed"] and first["position_error_mm"] < 10 and first["orientation_error_deg"] < 5
    assert first["end_s"] > first["start_s"] + 1.9  # ended with the hold after it
    start_z = 0.3416  # the cylinder's TCP at home [m]
    floor_z = session.scenario.safety.workspace_min_m[2]
    expected_miss_mm = 1e3 * (floor_z - (start_z - 0.40))
    assert second["missed"] and abs(second["position_error_mm"] - expected_miss_mm) < 15
    assert "workspace wall" in second["reasons"]
    assert script["missed"] == 1 and script["moves"] == 2
    assert "workspace wall" in missed_lines(script)[0]


def test_tolerance_is_settable_and_hand_saturation_is_named():
    """The tolerance comes from the program; a move during which the hand sat at its limit names it."""
    ends = [{"step": 0, "start_s": 0.0, "end_s": 1.0, "position_error_mm": 6.0, "orientation_error_deg": 1.0,
             "hand_saturated_fraction": 0.6}]
    assert script_figures(ends, [], 10.0, 5.0)["missed"] == 0
    tight = script_figures(ends, [], 5.0, 5.0)
    assert tight["missed"] == 1 and tight["per_move"][0]["reasons"] == ["hand saturation (60 % of the move)"]
    speed = [{"time_s": 0.5, "kind": "limit", "code": "speed", "message": "capped"}]
    assert "speed cap" in script_figures(ends, speed, 5.0, 5.0)["per_move"][0]["reasons"]
    late = [{"time_s": 1.5, "kind": "limit", "code": "speed", "message": "capped"}]
    assert "speed cap" not in script_figures(ends, late, 5.0, 5.0)["per_move"][0]["reasons"]
    assert np.isclose(script_figures(ends, [], 5.0, 5.0)["position_error_max_mm"], 6.0)
