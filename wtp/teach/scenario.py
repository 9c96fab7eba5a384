"""Teach programs (`programs/*.toml`, format 1): what the operator does, with which tool and settings.

```toml
format = 1
name = "pick_and_place"           # a plain name (letters, digits, _ and -): it names the output folder
description = "..."
tool = "hollow_cylinder"          # the tool FILE the controller uses (bare name: tools/NAME.toml)
seed = 0

[true_tool]                       # optional: the tool physically mounted, if it differs from the file
mass_scale = 1.10

[teach]                           # all optional
compensation = "full"             # none | tare | static | full
motion = "command"                # command (default) | kalman | reference (wtp/control/estimation.md)
f_min = [0.75, 0.75, 0.75, 0.015, 0.015, 0.015]   # threshold floor F_min [N, N m]
adaptive_threshold = true         # |V dphi| + F_min (eq. 11); false: F_min only
start_q = [7 numbers]             # default: the robot's home keyframe [rad]
settle_s = 0.3                    # hands off at rest before the tare and the script
script_tolerance_mm = 10.0        # a move whose end is farther from its target is reported as missed
script_tolerance_deg = 5.0        # (teach.json / report.json script.*)

[admittance]  mass = [6], damping = [6]          # default: the paper's Lambda_d, D_d
              input_filter_hz = [6]              # low-pass before the admittance [Hz], 0 = none (default)
[safety]      see wtp.control.safety.SafetyParams (tcp_speed_max_m_s, workspace_min_m, ...)
[sensor]      noise_std, offset, drift_per_s, quantum, range [6 each], sample_rate_hz,
              faults = [{kind = "nan"|"drop", start_s, duration_s}]   (times from the session start)
[encoder]     resolution_rad, noise_std_rad
[hand]        the operator's hand as a spring-damper with saturation (wtp.operators.hand.HandParams)

[[steps]]     the script, in order; each is one of
  {action = "move", position_m = [x,y,z] | offset_m = [dx,dy,dz], rpy_deg = [r,p,y] | turn_deg = [rx,ry,rz],
   duration_s}                       TCP target, world; turn_deg: a rotation vector [deg] (world axes) from
                                     the previous target's orientation
  {action = "hold", duration_s}        hand holds the tool still at the last target
  {action = "release", duration_s}     hands off
  {action = "push", force_N = [3], torque_Nm = [3], duration_s, at = "grasp"|"tcp"}   a steady push
  {action = "mark", label = "pick"}    mark this pose as significant
  {action = "tare", duration_s = 0.5}  hands off; at its end, with the arm at rest, re-tare the sensor
  (a step, and the whole script, lasts at most MAX_SCRIPT_S = 3600 s)

[replay]      how `wtp batch` replays it (optional): timing = "toppra"|"ruckig"|"recorded" (default
              toppra), jerk_limited = true|false (toppra: also hold the jerk limits), speed (0, 1]
[expect]      thresholds for `wtp report --check`: "report.key" = {max = x} or {min = x}
```
"""

from __future__ import annotations

import math
import re
import unicodedata
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from wtp.control.admittance import AdmittanceParams
from wtp.config import (as_given, check_keys, is_number, read_array, read_bound, read_header, read_string, read_table,
                        read_toml, refuse_other_kind, require, resolve_named_file)
from wtp.errors import ConfigError
from wtp.model.tool import MIN_MASS_KG, RATED_PAYLOAD_KG, Tool, load_tool, with_mass_scaled
from wtp.names import COMPENSATION_MODES, JOINT_NAMES, MAX_LABEL_CHARS, MAX_SEED, MOTION_SOURCES, TIMING_METHODS
from wtp.operators.hand import HandParams
from wtp.paths import NOT_PROGRAMS, PROGRAMS_DIR
from wtp.control.safety import SafetyParams
from wtp.cell.sensor import EncoderParams, FTSensorParams, SensorFault

if TYPE_CHECKING:  # Pinocchio and MuJoCo (~0.2 s to import) only where a set-up is checked against the arm
    from wtp.model.robot import Kinematics

FORMAT_VERSION = 1
NAME_PATTERN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_-]{0,63}")
MAX_SCRIPT_S = 3600.0  # a script (and each step) lasts at most an hour of simulated time
F_MIN_MAX = (50.0,) * 3 + (5.0,) * 3  # [N, N m]: the threshold floor stays below a hand's push
STEP_VECTOR_MAX = {"position_m": 3.0, "offset_m": 3.0, "rpy_deg": 360.0, "turn_deg": 360.0}
"""[m, deg]: the arm reaches 1.2 m; beyond these a target is a typo (pushes are left free: tests push hard)."""
SCRIPT_TOLERANCE_MAX = {"script_tolerance_mm": 1000.0, "script_tolerance_deg": 180.0}
MAX_SETTLE_S = 60.0
ACTIONS = {
    "move": ("duration_s",),
    "hold": ("duration_s",),
    "release": ("duration_s",),
    "push": ("duration_s",),
    "mark": (),
    "tare": (),
}
_STEP_KEYS = ("action", "duration_s", "position_m", "offset_m", "rpy_deg", "turn_deg", "force_N", "torque_Nm", "label", "at")
PUSH_POINTS = ("grasp", "tcp")
_TOP_KEYS = ("format", "name", "description", "tool", "seed", "true_tool", "teach", "admittance", "safety",
             "sensor", "encoder", "hand", "steps", "replay", "expect")
_TEACH_KEYS = ("compensation", "motion", "f_min", "adaptive_threshold", "start_q", "settle_s", "script_tolerance_mm",
               "script_tolerance_deg")
_SENSOR_VECTORS = ("noise_std", "offset", "drift_per_s", "quantum", "range")


@dataclass(frozen=True)
class ReplaySettings:
    """How `wtp batch` replays the taught program: `wtp replay --timing T [--jerk-limited] --speed S`."""

    timing: str = "toppra"
    jerk_limited: bool = False
    speed: float = 1.0


def _read_replay(table: dict, src: str) -> ReplaySettings:
    check_keys(table, ("timing", "jerk_limited", "speed"), src, "replay")
    timing = table.get("timing", "toppra")
    if timing not in TIMING_METHODS:
        raise ConfigError(src, "replay.timing", f"expected one of {list(TIMING_METHODS)}, got {timing!r}")
    jerk_limited = table.get("jerk_limited", False)
    if not isinstance(jerk_limited, bool):
        raise ConfigError(src, "replay.jerk_limited", f"expected true or false, got {jerk_limited!r}")
    speed = table.get("speed", 1.0)
    if not (is_number(speed) and 0.01 <= speed <= 1.0):  # wtp.replay.session.MIN_SPEED
        raise ConfigError(src, "replay.speed", f"expected a number in [0.01, 1], got {speed!r}")
    return ReplaySettings(str(timing), jerk_limited, float(speed))


@dataclass(frozen=True)
class Step:
    """One action of the scripted operator (see the module docstring)."""

    action: str
    duration_s: float = 0.0
    position_m: np.ndarray | None = None
    offset_m: np.ndarray | None = None
    rpy_deg: np.ndarray | None = None
    turn_deg: np.ndarray | None = None
    force_N: np.ndarray | None = None
    torque_Nm: np.ndarray | None = None
    label: str | None = None
    at: str = "grasp"


@dataclass(frozen=True)
class TeachSettings:
    compensation: str = "full"
    motion: str = "command"
    f_min: np.ndarray = field(default_factory=lambda: np.array([0.75] * 3 + [0.015] * 3))
    adaptive_threshold: bool = True
    start_q: np.ndarray | None = None
    settle_s: float = 0.3
    script_tolerance_mm: float = 10.0
    script_tolerance_deg: float = 5.0


@dataclass(frozen=True)
class Scenario:
    """A teach program, validated."""

    name: str
    source: str
    description: str
    tool_file: Path
    seed: int
    true_mass_scale: float
    teach: TeachSettings
    admittance: AdmittanceParams
    safety: SafetyParams
    sensor: FTSensorParams
    encoder: EncoderParams
    hand: HandParams
    steps: tuple[Step, ...]
    expect: dict
    replay: ReplaySettings = ReplaySettings()

    @property
    def script_duration_s(self) -> float:
        """The script's length [s], without the settling time."""
        return float(sum(s.duration_s for s in self.steps))


def load_scenario(path: str | Path) -> Scenario:
    """A teach program from its file (or a bare name resolved in programs/)."""
    p = resolve_named_file(path, PROGRAMS_DIR, "program", NOT_PROGRAMS)
    return scenario_from_dict(read_toml(p), p)


def scenario_from_dict(data: dict, path: Path) -> Scenario:
    src = str(path)
    refuse_other_kind(data, src, "program")
    name = read_header(data, _TOP_KEYS, src, FORMAT_VERSION)
    if not NAME_PATTERN.fullmatch(name):
        raise ConfigError(src, "name", f"{name!r} is not a plain name (letters, digits, _ and -, at most 64; it names "
                                       f"the output folder)")
    tool_name = read_string(require(data, "tool", src, ""), src, "tool")
    tool_path = Path(tool_name)
    if tool_path.suffix and not tool_path.is_absolute():
        tool_path = (path.parent / tool_path) if (path.parent / tool_path).exists() else tool_path
    seed = data.get("seed", 0)
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
        raise ConfigError(src, "seed", f"expected a non-negative integer, got {seed!r}")
    if seed > MAX_SEED:  # as --seed: program.json, the recordings' metadata and a study's table hold it in 64 bits
        raise ConfigError(src, "seed", f"must be at most {MAX_SEED} (2^63 - 1), got {seed}")
    true_tool = read_table(data.get("true_tool", {}), src, "true_tool")
    check_keys(true_tool, ("mass_scale",), src, "true_tool")
    mass_scale = float(read_array(true_tool.get("mass_scale", 1.0), (), src, "true_tool.mass_scale"))
    if mass_scale <= 0:
        raise ConfigError(src, "true_tool.mass_scale", f"must be positive, got {mass_scale}")
    steps = tuple(_read_step(s, src, i) for i, s in enumerate(_list_of_tables(require(data, "steps", src, ""), src, "steps")))
    if not steps:
        raise ConfigError(src, "steps", "the script is empty")
    script_s = sum(step.duration_s for step in steps)
    if script_s > MAX_SCRIPT_S:
        raise ConfigError(src, "steps", f"the script lasts {script_s:g} s; at most {MAX_SCRIPT_S:g} s")
    expect = read_table(data.get("expect", {}), src, "expect")
    for key, bound in expect.items():
        read_bound(bound, src, f"expect.{key}")
    return Scenario(
        name=name, source=src, description=read_string(data.get("description", ""), src, "description"),
        tool_file=tool_path, seed=seed, true_mass_scale=mass_scale,
        teach=_read_teach(read_table(data.get("teach", {}), src, "teach"), src),
        admittance=_build(AdmittanceParams, read_table(data.get("admittance", {}), src, "admittance"),
                          src, "admittance", ("mass", "damping", "input_filter_hz")),
        safety=_build(SafetyParams, read_table(data.get("safety", {}), src, "safety"), src, "safety",
                      tuple(SafetyParams.__dataclass_fields__)),
        sensor=_read_sensor(read_table(data.get("sensor", {}), src, "sensor"), src),
        encoder=_build(EncoderParams, read_table(data.get("encoder", {}), src, "encoder"), src, "encoder",
                       ("resolution_rad", "noise_std_rad")),
        hand=_build(HandParams, read_table(data.get("hand", {}), src, "hand"), src, "hand",
                    tuple(HandParams.__dataclass_fields__)),
        steps=steps, expect=expect, replay=_read_replay(read_table(data.get("replay", {}), src, "replay"), src),
    )


def load_program_tools(scenario: Scenario) -> tuple[Tool, Tool]:
    """(the tool file the program names, the tool physically mounted: `[true_tool]` applied).

    A fault in the tool file names the program too ("programs/x.toml: tool: tools/y.toml: mass_kg: ...").
    """
    try:
        tool = load_tool(scenario.tool_file)
    except ConfigError as error:
        raise ConfigError(scenario.source, "tool", str(error)) from None
    if scenario.true_mass_scale == 1.0:
        return tool, tool
    # checked before the scaled tool is built: that one's own check would name the tool file, not the program's key
    mass = tool.mass_kg * scenario.true_mass_scale
    if not MIN_MASS_KG <= mass <= RATED_PAYLOAD_KG:  # the key is a scale: say what it makes of the tool's mass
        raise ConfigError(scenario.source, "true_tool.mass_scale",
                          f"{scenario.true_mass_scale:g} x {tool.mass_kg:g} kg makes a true tool of {mass:.4g} kg; it "
                          f"must weigh {MIN_MASS_KG:g}-{RATED_PAYLOAD_KG:g} kg (what the sensor resolves, the LWR 4+'s "
                          f"rated payload)")
    return tool, with_mass_scaled(tool, scenario.true_mass_scale)


def check_setup(scenario: Scenario, kinematics: Kinematics, start_q: np.ndarray | None = None) -> list[str]:
    """The program against the arm carrying its tool, before a session: a ConfigError or warnings.

    Errors: `start_q` outside the joint limits less the `[safety]` margin, or a start with the TCP
    outside the workspace box. Warnings (one line each, naming the file and the step's key): move
    targets outside the workspace box (the arm stops at the wall) or beyond the arm's reach (the
    shoulder-to-wrist length plus the wrist-to-TCP distance: certainly out of reach).
    """
    src, safety = scenario.source, scenario.safety
    limits = kinematics.limits
    chosen = (scenario.teach.start_q is None and start_q is not None  # wtp's, for a TCP outside the box at home
              and not np.array_equal(start_q, kinematics.home))
    if start_q is None:
        start_q = kinematics.home if scenario.teach.start_q is None else scenario.teach.start_q
    start_q = np.asarray(start_q, dtype=float)
    key = ("teach.start_q" if scenario.teach.start_q is not None else
           "the start wtp chose" if chosen else "the home keyframe")
    for name, q, lower, upper in zip(JOINT_NAMES, start_q, *safety.joint_bounds(limits.position_lower,
                                                                                limits.position_upper)):
        if not lower <= q <= upper:
            raise ConfigError(src, "teach.start_q", f"{name} = {math.degrees(q):.2f} deg is outside its limits less "
                              f"the {safety.joint_margin_deg:g} deg margin [{math.degrees(lower):.1f}, "
                              f"{math.degrees(upper):.1f}] deg")
    low, high = safety.workspace_min_m, safety.workspace_max_m
    p_start = kinematics.frame_pose(start_q, "tcp")[1]
    if safety.box_margin_m(p_start) < 0:
        hint = "" if scenario.teach.start_q is not None else (
            "; no pose of the home orientation puts it inside (out of reach, or past a joint's margin): set "
            "[teach] start_q to a start with the TCP inside the box")
        raise ConfigError(src, "teach.start_q" if scenario.teach.start_q is not None else "safety",
                          f"the TCP starts ({key}) at {_metres(p_start)} m, outside the workspace box "
                          f"{_metres(low)} .. {_metres(high)} m{hint}")
    shoulder, wrist = _joint_origins(kinematics, np.zeros(kinematics.nq), ("joint2", "joint6"))
    reach = float(np.linalg.norm(wrist - shoulder))
    shoulder, wrist = _joint_origins(kinematics, start_q, ("joint2", "joint6"))
    reach += float(np.linalg.norm(p_start - wrist))  # the same at every pose: joints 6 and 7 turn about the wrist
    warnings, target = [], p_start
    for i, step in enumerate(scenario.steps):
        if step.action != "move" or (step.position_m is None and step.offset_m is None):
            continue
        target = np.array(step.position_m, dtype=float) if step.position_m is not None else target + step.offset_m
        where = f"{src}: steps[{i}].{'position_m' if step.position_m is not None else 'offset_m'}"
        if safety.box_margin_m(target) < 0:
            warnings.append(f"{where}: the target {_metres(target)} m is outside the workspace box "
                            f"{_metres(low)} .. {_metres(high)} m: the arm stops at the wall")
        distance = float(np.linalg.norm(target - shoulder))
        if distance > reach:
            warnings.append(f"{where}: the target {_metres(target)} m is out of reach ({distance:.3f} m from the "
                            f"shoulder; the arm with this tool reaches {reach:.3f} m)")
    end_s = scenario.teach.settle_s + scenario.script_duration_s
    for i, fault in enumerate(scenario.sensor.faults):
        if fault.start_s >= end_s:  # accepted without a word: the program meant a fault and never had one
            warnings.append(f"{src}: sensor.faults[{i}].start_s: {fault.start_s:g} s is after the scripted session's "
                            f"end ({end_s:g} s): the fault never happens")
    return warnings


def _joint_origins(kinematics: Kinematics, q: np.ndarray, names: tuple[str, ...]) -> list[np.ndarray]:
    import pinocchio as pin

    model, data = kinematics.model, kinematics.data
    pin.forwardKinematics(model, data, q)
    return [data.oMi[model.getJointId(name)].translation.copy() for name in names]


def _metres(p: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.3f}" for v in p) + "]"


def _list_of_tables(value, src: str, key: str) -> list[dict]:
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise ConfigError(src, key, f"expected an array of tables ([[{key}]])")
    return value


def _read_step(table: dict, src: str, index: int) -> Step:
    key = f"steps[{index}]"
    check_keys(table, _STEP_KEYS, src, key)
    action = read_string(require(table, "action", src, key), src, f"{key}.action")
    if action not in ACTIONS:
        raise ConfigError(src, f"{key}.action", f"unknown action {action!r}; valid: {', '.join(ACTIONS)}")
    for needed in ACTIONS[action]:
        require(table, needed, src, key)
    fields = {"action": action}
    if action == "mark" and "duration_s" in table:  # it was taken and ignored: the script ran shorter than written
        raise ConfigError(src, f"{key}.duration_s", "a mark takes no time: leave duration_s out (a hold keeps the "
                                                    "arm where it is for a while)")
    if "duration_s" in table:
        fields["duration_s"] = float(read_array(table["duration_s"], (), src, f"{key}.duration_s"))
        if not 0 < fields["duration_s"] <= MAX_SCRIPT_S:
            raise ConfigError(src, f"{key}.duration_s", f"must be in (0, {MAX_SCRIPT_S:g}] s, got {as_given(fields['duration_s'])}")
    for vector in ("position_m", "offset_m", "rpy_deg", "turn_deg", "force_N", "torque_Nm"):
        if vector in table:
            fields[vector] = read_array(table[vector], (3,), src, f"{key}.{vector}")
            if vector in STEP_VECTOR_MAX and np.any(np.abs(fields[vector]) > STEP_VECTOR_MAX[vector]):
                raise ConfigError(src, f"{key}.{vector}", f"expected 3 numbers within +-{STEP_VECTOR_MAX[vector]:g}, "
                                  f"got {fields[vector].tolist()}")
    turns = "rpy_deg" in table or "turn_deg" in table
    if action == "move" and ("position_m" in table) == ("offset_m" in table) and not turns:
        raise ConfigError(src, key, "a move needs exactly one of position_m and offset_m (or only rpy_deg / turn_deg)")
    if "rpy_deg" in table and "turn_deg" in table:
        raise ConfigError(src, key, "give rpy_deg or turn_deg, not both")
    if "position_m" in table and "offset_m" in table:
        raise ConfigError(src, key, "give position_m or offset_m, not both")
    if action == "push" and "force_N" not in table and "torque_Nm" not in table:
        raise ConfigError(src, key, "a push needs force_N and/or torque_Nm")
    if "label" in table:
        fields["label"] = read_string(table["label"], src, f"{key}.label")
        control = next((c for c in fields["label"] if unicodedata.category(c) in ("Cc", "Zl", "Zp")), None)
        if control is not None:  # a label is one line of text: the plots, the KRL comments and the tables show it
            raise ConfigError(src, f"{key}.label", f"contains the control character U+{ord(control):04X}; a label "
                                                   f"is one line of printable text")
        if len(fields["label"]) > MAX_LABEL_CHARS:
            raise ConfigError(src, f"{key}.label", f"is {len(fields['label'])} characters long; at most "
                                                   f"{MAX_LABEL_CHARS} (it becomes a KRL comment and a plot label)")
    if "at" in table:
        fields["at"] = read_string(table["at"], src, f"{key}.at")
        if action != "push" or fields["at"] not in PUSH_POINTS:
            raise ConfigError(src, f"{key}.at", f"only a push has a point of action: one of {', '.join(PUSH_POINTS)}")
    return Step(**fields)


def _read_teach(table: dict, src: str) -> TeachSettings:
    check_keys(table, _TEACH_KEYS, src, "teach")
    fields = {}
    for name, choices in (("compensation", COMPENSATION_MODES), ("motion", MOTION_SOURCES)):
        if name in table:
            value = read_string(table[name], src, f"teach.{name}")
            if value not in choices:
                raise ConfigError(src, f"teach.{name}", f"{value!r} is not one of {', '.join(choices)}")
            fields[name] = value
    if "f_min" in table:
        fields["f_min"] = read_array(table["f_min"], (6,), src, "teach.f_min")
        if np.any(fields["f_min"] < 0) or np.any(fields["f_min"] > F_MIN_MAX):
            raise ConfigError(src, "teach.f_min", f"expected 6 numbers in [0, {F_MIN_MAX[0]:g}] N for forces and "
                              f"[0, {F_MIN_MAX[3]:g}] N m for torques (a floor above a hand's push swallows it), "
                              f"got {fields['f_min'].tolist()}")
    if "adaptive_threshold" in table:
        if not isinstance(table["adaptive_threshold"], bool):
            raise ConfigError(src, "teach.adaptive_threshold", "expected true or false")
        fields["adaptive_threshold"] = table["adaptive_threshold"]
    if "start_q" in table:
        fields["start_q"] = read_array(table["start_q"], (7,), src, "teach.start_q")
    for name in ("script_tolerance_mm", "script_tolerance_deg"):
        if name in table:
            fields[name] = float(read_array(table[name], (), src, f"teach.{name}"))
            if not 0 < fields[name] <= SCRIPT_TOLERANCE_MAX[name]:
                raise ConfigError(src, f"teach.{name}", f"must be in (0, {SCRIPT_TOLERANCE_MAX[name]:g}], "
                                  f"got {as_given(fields[name])}")
    if "settle_s" in table:
        fields["settle_s"] = float(read_array(table["settle_s"], (), src, "teach.settle_s"))
        if fields["settle_s"] < 0.05:
            raise ConfigError(src, "teach.settle_s", "must be at least 0.05 s (the tare needs a rest)")
        if fields["settle_s"] > MAX_SETTLE_S:
            raise ConfigError(src, "teach.settle_s", f"at most {MAX_SETTLE_S:g} s, got {as_given(fields['settle_s'])}")
    return TeachSettings(**fields)


def _read_sensor(table: dict, src: str) -> FTSensorParams:
    check_keys(table, (*_SENSOR_VECTORS, "sample_rate_hz", "faults"), src, "sensor")
    fields = {}
    for name in _SENSOR_VECTORS:
        if name in table:
            fields[name] = read_array(table[name], (6,), src, f"sensor.{name}")
    if "sample_rate_hz" in table:
        fields["sample_rate_hz"] = float(read_array(table["sample_rate_hz"], (), src, "sensor.sample_rate_hz"))
    faults = []
    for i, fault in enumerate(_list_of_tables(table.get("faults", []), src, "sensor.faults")):
        key = f"sensor.faults[{i}]"
        check_keys(fault, ("kind", "start_s", "duration_s"), src, key)
        kind = read_string(require(fault, "kind", src, key), src, f"{key}.kind")
        start_s = float(read_array(require(fault, "start_s", src, key), (), src, f"{key}.start_s"))
        duration_s = float(read_array(require(fault, "duration_s", src, key), (), src, f"{key}.duration_s"))
        try:
            faults.append(SensorFault(kind, start_s, duration_s))
        except ConfigError as error:  # its keys are "faults" and "faults.kind": this one is faults[i]
            field_name = error.key.removeprefix("faults").lstrip(".")
            raise ConfigError(src, f"{key}.{field_name}" if field_name else key, error.problem) from None
    fields["faults"] = tuple(faults)
    return _wrap(lambda: FTSensorParams(**fields), src, "sensor")


def _build(cls, table: dict, src: str, key: str, valid: tuple[str, ...]):
    """A params dataclass from a TOML table; its own validation errors are re-labelled with the file."""
    check_keys(table, valid, src, key)
    return _wrap(lambda: cls(**table), src, key)


def _wrap(make, src: str, key: str):
    try:
        return make()
    except ConfigError as error:
        raise ConfigError(src, f"{key}.{error.key}" if error.key and not error.key.startswith(key) else error.key or key,
                          error.problem) from None
    except (TypeError, ValueError) as error:
        raise ConfigError(src, key, str(error)) from None
