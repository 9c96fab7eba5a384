"""Did the operator's hand do what the script said? Each move's end against its target.

The scripted hand is a spring towards the script's target; a speed cap, a joint-limit margin, a
workspace wall or the hand's own saturation (a wrist gives a few N m) can keep the tool from
getting there. Per move: the TCP's position error [mm] and orientation error [deg] at the move's
end; a move farther than the program's tolerance is "missed", with the reasons seen during it.
"""

from __future__ import annotations

HAND_SATURATION_FRACTION = 0.2
"""A move during which the hand was at its force or torque limit this often names it as a reason."""
_REASONS = {"speed": "speed cap", "joints": "joint-limit margin", "workspace": "workspace wall",
            "wrench": "contact wrench limit"}


def script_figures(move_ends: list[dict], events: list[dict], tolerance_mm: float, tolerance_deg: float) -> dict:
    """teach.json's `script` section from the operator's move ends and the session's events."""
    moves = []
    for end in move_ends:
        missed = end["position_error_mm"] > tolerance_mm or end["orientation_error_deg"] > tolerance_deg
        reasons = []
        if missed:
            codes = {e.get("code") for e in events if e["kind"] == "limit" and end["start_s"] - 1e-9 <= e["time_s"] <= end["end_s"]}
            reasons = [text for code, text in _REASONS.items() if code in codes]
            if end["hand_saturated_fraction"] >= HAND_SATURATION_FRACTION:
                reasons.append(f"hand saturation ({100 * end['hand_saturated_fraction']:.0f} % of the move)")
            if not reasons:
                reasons.append("the arm lagged the hand (no limit was hit)")
        moves.append({**end, "missed": missed, "reasons": reasons})
    return {
        "tolerance_mm": tolerance_mm,
        "tolerance_deg": tolerance_deg,
        "moves": len(moves),
        "missed": sum(m["missed"] for m in moves),
        "position_error_max_mm": max((m["position_error_mm"] for m in moves), default=None),
        "orientation_error_max_deg": max((m["orientation_error_deg"] for m in moves), default=None),
        "per_move": moves,
    }


def missed_lines(script: dict) -> list[str]:
    """One line per missed move, for the teach summary."""
    return [f"script step {m['step'] + 1} (move ending at {m['end_s']:.2f} s) missed its target by "
            f"{m['position_error_mm']:.1f} mm / {m['orientation_error_deg']:.1f} deg (tolerance "
            f"{script['tolerance_mm']:g} mm / {script['tolerance_deg']:g} deg): {', '.join(m['reasons'])}"
            for m in script["per_move"] if m["missed"]]
