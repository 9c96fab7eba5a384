"""`wtp export --format krl`: the taught program as KUKA KRL for the LWR 4+'s KR C (a NAME.src and a NAME.dat).

- Every significant pose is an E6AXIS in NAME.dat (XP1, XP2, ... in program order), in degrees with
  6 decimals; wtp's joint1..joint7 are written as the LWR 4+'s axes A1, A2, E1, A3, A4, A5, A6 (on the
  KR C the redundant third joint is the external axis E1), with wtp's zero and sign conventions.
- NAME.src moves through them in order: a stop is an exact PTP, a via an approximated PTP (C_PTP, the
  approximation `$APO.CPTP` percent), each with a comment naming its index, kind and label. Where the
  trajectory rests at a stop (the `recorded` timing: as long as the hand held still there), a WAIT SEC
  of that rest follows its PTP.
- Before each motion the axis velocity and acceleration overrides ($VEL_AXIS[1..6], $VEL_EXTAX[1],
  $ACC_AXIS, $ACC_EXTAX, integer percent) are set from the replay's trajectory: per axis, the peak
  |qd| (|qdd|) of that stretch over the model's velocity (acceleration) limit, rounded up, 1..100.
  The first motion, from wherever the arm stands, runs at the replay's soft-start fraction (25 %, or the
  trajectory's --speed when lower).
- The header says plainly that the program comes from a simulation and must be checked at reduced
  speed (T1) on the real cell.
- Both files are Windows-1252 (`KRL_ENCODING`, what a KR C reads): a label keeps its é, ä, ß, °; a character
  that code page has not (or a control character) is written ?, and `changed_labels` says which labels were.
"""

from __future__ import annotations

import math
import re

import numpy as np

from wtp.errors import WtpError
from wtp.export.source import ExportSource
from wtp.names import MAX_LABEL_CHARS

KRL_ENCODING = "cp1252"
"""The encoding of NAME.src and NAME.dat: a KR C reads Windows-1252."""
AXES = ("A1", "A2", "E1", "A3", "A4", "A5", "A6")
"""KRL axis of wtp's joint1..joint7 (the LWR 4+ on a KR C: the third joint is E1)."""
APPROXIMATION_CPTP = 50
"""$APO.CPTP [%] for the vias."""
FIRST_MOVE_PERCENT = 25
"""Velocity and acceleration override [%] of the first motion (the replay's soft start is 25 % too); a trajectory
re-timed at a lower --speed moves first at that speed."""
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,23}")
_POINT = re.compile(r"XP[0-9]+")
KRL_KEYWORDS = frozenset("""
    AND ANIN ANOUT B_AND B_EXOR B_NOT B_OR BOOL BRAKE C_DIS C_ORI C_PTP C_VEL CASE CCLOSE CHANNEL CHAR CIRC
    CIRC_REL CONST CONTINUE COPEN CREAD CWRITE DECL DEF DEFAULT DEFDAT DEFFCT DELAY DISTANCE DO ELSE END
    ENDDAT ENDFCT ENDFOR ENDIF ENDLOOP ENDSWITCH ENDWHILE ENUM EXIT EXOR EXT EXTFCT FALSE FOR FRAME GLOBAL
    GOTO HALT IF IMPORT IN INT INTERRUPT IS LIN LIN_REL LOOP MAXIMUM MINIMUM NOT OR PRIO PTP PTP_REL PUBLIC
    REAL REPEAT RESUME RETURN SEC SIGNAL SPLINE STRUC SWITCH THEN TO TRIGGER TRUE UNTIL WAIT WHEN WHILE
    AXIS E6AXIS E6POS POS BAS
""".split())
"""Words a KRL module cannot be named (the language's reserved words, its basic types, and BAS, the system module
the program's INI fold calls)."""


def check_program_name(name: str) -> str:
    """A KRL program name (the file's stem): a letter or _, then letters, digits, _, at most 24 characters; not
    a reserved word of KRL and not one of the module's own point names (XP1, XP2, ...)."""
    if not _NAME.fullmatch(name):
        raise WtpError(f"{name!r}: not a KRL program name (a letter or _, then letters, digits or _, at most 24 "
                       "characters); the .src and .dat take it from --out")
    if name.upper() in KRL_KEYWORDS or _POINT.fullmatch(name.upper()):
        what = "a reserved word of KRL" if name.upper() in KRL_KEYWORDS else "the name of one of its poses (XP1, XP2, ...)"
        raise WtpError(f"{name!r}: not a KRL program name: it is {what} and the KR C would not compile it; "
                       f"name the program otherwise with --out")
    return name


def _comment(text: str) -> str:
    """Text made safe for one KRL comment line: printable characters that Windows-1252 holds, any other ?, at most
    MAX_LABEL_CHARS characters (a label read from a program is never longer; program.json's of earlier sessions
    may be)."""
    return "".join(c if _writable(c) else "?" for c in text)[:MAX_LABEL_CHARS]


def _writable(c: str) -> bool:
    if not c.isprintable():  # a line break, a tab, an escape, a format character
        return False
    try:
        c.encode(KRL_ENCODING)
    except UnicodeEncodeError:
        return False
    return True


def changed_labels(source: ExportSource) -> list[str]:
    """Each pose label the KRL files hold with a ? for a character Windows-1252 has not (or a control character):
    "pose I: 'taught' as 'written'" (see `_comment`)."""
    return [f"pose {pose.index}: {pose.label!r} as {_comment(pose.label)!r}" for pose in source.poses
            if pose.label and _comment(pose.label) != pose.label[:MAX_LABEL_CHARS]]


def _percent(peak: np.ndarray, limit: np.ndarray) -> list[int]:
    return [int(min(100, max(1, math.ceil(100 * p / l - 1e-9)))) for p, l in zip(peak, limit)]


def segment_overrides(source: ExportSource) -> list[tuple[list[int], list[int]]]:
    """Per pose after the first, the (velocity, acceleration) overrides [%] per axis of the stretch that
    ends there: from the previous pose's time to this one's (the whole trajectory where a time is unknown)."""
    times = source.pose_times_s
    n = len(source.q)
    overrides = []
    for k in range(1, len(source.poses)):
        t0, t1 = times[k - 1], times[k]
        if np.isfinite(t0) and np.isfinite(t1) and t1 > t0:
            i0, i1 = int(round(t0 / source.dt_s)), min(n, int(round(t1 / source.dt_s)) + 1)
        else:
            i0, i1 = 0, n
        qd, qdd = np.abs(source.qd[i0:i1]).max(axis=0), np.abs(source.qdd[i0:i1]).max(axis=0)
        overrides.append((_percent(qd, source.limits.velocity), _percent(qdd, source.limits.acceleration)))
    return overrides


REST_SPEED_RAD_S = 1e-6
"""A trajectory sample whose joints all move slower than this [rad/s] is at rest."""
MIN_WAIT_S = 0.01
"""A rest at a stop shorter than this [s] gets no WAIT (a rest-to-rest timing passes a stop in one sample)."""


def stop_rests(source: ExportSource) -> list[float]:
    """Per pose, how long the trajectory rests there [s], the whole stillness around the pose's time (0 for a via,
    the last pose, or a pose the trajectory does not pass): the `recorded` timing rests at a stop as long as the
    hand held still there, and the PTP arrives at the start of that rest."""
    rests = []
    moving = np.max(np.abs(source.qd), axis=1) >= REST_SPEED_RAD_S
    for k, pose in enumerate(source.poses):
        t = source.pose_times_s[k]
        if pose.kind != "stop" or k == len(source.poses) - 1 or not np.isfinite(t):
            rests.append(0.0)
            continue
        i = min(int(round(t / source.dt_s)), len(moving) - 1)
        if moving[i]:
            rests.append(0.0)
            continue
        # the whole rest around the pose's time: the recorded timing puts a pose amid the hand's stillness
        before, after = np.flatnonzero(moving[:i]), np.flatnonzero(moving[i:])
        start = before[-1] + 1 if before.size else 0
        end = i + after[0] if after.size else len(moving)
        rests.append(float(end - start) * source.dt_s)
    return rests


def _axis_lines(velocity: list[int], acceleration: list[int]) -> list[str]:
    """The override statements of one motion, one per line."""
    lines = []
    for j, axis in enumerate(AXES):
        vel, acc = ("$VEL_AXIS", "$ACC_AXIS") if axis[0] == "A" else ("$VEL_EXTAX", "$ACC_EXTAX")
        lines += [f"{vel}[{axis[1]}]={velocity[j]}", f"{acc}[{axis[1]}]={acceleration[j]}"]
    return lines


def krl_files(source: ExportSource, name: str) -> tuple[str, str]:
    """(NAME.src text, NAME.dat text); lines end in CR LF, as on the KR C."""
    check_program_name(name)
    header = [
        "; ======================================================================",
        "; GENERATED BY wtp export FROM A SIMULATION (simulated KUKA LWR 4+ in MuJoCo).",
        "; It has NOT been run on a real robot. Run it first on the real cell at",
        "; reduced speed (T1), with the real tool mounted, and check every pose,",
        "; the approximation of the vias, the workspace and the axis conventions",
        "; (wtp joint1..joint7 = A1 A2 E1 A3 A4 A5 A6, wtp's zero and signs).",
        "; ======================================================================",
        f"; source: {_comment(str(source.directory))}",
        f"; timing: {_comment(source.method)}, speed {source.speed:g}; {len(source.poses)} poses",
        "; overrides: per axis, peak speed / acceleration of each stretch over the",
        "; model's limits (acceleration limits are wtp's, no data-sheet value)",
    ]
    src = ["&ACCESS RVP", "&REL 1", f"DEF {name}( )", *header,
           ";FOLD INI", "  BAS (#INITMOV,0 )", ";ENDFOLD (INI)", f"$APO.CPTP={APPROXIMATION_CPTP}"]
    first = max(1, min(FIRST_MOVE_PERCENT, math.ceil(100 * source.speed - 1e-9)))  # not above the program's --speed
    overrides = [([first] * 7, [first] * 7)] + segment_overrides(source)
    for pose, (velocity, acceleration), rest in zip(source.poses, overrides, stop_rests(source)):
        label = f" {_comment(pose.label)}" if pose.label else ""
        src.append(f"; pose {pose.index}: {pose.kind}{label}")
        src += _axis_lines(velocity, acceleration)
        approximate = " C_PTP" if pose.kind == "via" and pose.index != len(source.poses) - 1 else ""
        src.append(f"PTP XP{pose.index + 1}{approximate}")
        if rest >= MIN_WAIT_S:  # the taught pace rests here (recorded timing): the cell does too
            src.append(f"WAIT SEC {rest:.2f}")
    src.append("END")
    dat = ["&ACCESS RVP", "&REL 1", f"DEFDAT {name} PUBLIC", *header]
    for pose in source.poses:
        degrees = np.degrees(pose.q)
        values = {axis: degrees[j] for j, axis in enumerate(AXES)}
        fields = [f"{axis} {values[axis]:.6f}" for axis in ("A1", "A2", "A3", "A4", "A5", "A6", "E1")]
        fields += [f"E{i} 0.0" for i in range(2, 7)]
        label = f" ; {pose.kind}{' ' + _comment(pose.label) if pose.label else ''}"
        dat.append(f"DECL E6AXIS XP{pose.index + 1}={{{','.join(fields)}}}{label}")
    dat.append("ENDDAT")
    return "\r\n".join(src) + "\r\n", "\r\n".join(dat) + "\r\n"
