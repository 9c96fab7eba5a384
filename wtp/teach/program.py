"""The taught program: its significant poses (`SignificantPose`, `TaughtProgram`) and OUT/program.json.

`write_program` / `load_program` keep a program in `OUT/program.json` (format "wtp.program",
version 1): written atomically, read strictly (a malformed file is a ConfigError naming the key).
The poses come from `wtp.teach.keyframes.extract_significant_poses`.

Conventions: q in [rad] in `JOINT_NAMES` order; positions in [m] in world; quaternions x-y-z-w
(Foxglove, Pinocchio order), unlike MuJoCo's w-x-y-z.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wtp.errors import ConfigError, ProgramError
from wtp.files import read_input_text, write_text_atomic
from wtp.names import JOINT_NAMES, N_JOINTS, POSE_KINDS

__all__ = ["FORMAT", "KINDS", "VERSION", "SignificantPose", "TaughtProgram", "load_program", "pose_kinds_array",
           "program_from_dict", "program_to_dict", "teach_program_file", "tool_file_changed", "write_program"]

FORMAT = "wtp.program"
VERSION = 1
KINDS = POSE_KINDS

_TOP_KEYS = ("format", "version", "run_id", "joint_names", "teach_duration_s", "tool", "settings", "extraction",
             "poses")
_OPTIONAL_TOP_KEYS = ("run_id",)
_POSE_KEYS = ("index", "kind", "time_s", "q", "tcp_position_m", "tcp_quaternion_xyzw", "label")
_OPTIONAL_POSE_KEYS = ("label",)
_QUATERNION_NORM_TOLERANCE = 1e-6


def _frozen(value: object, shape: tuple[int, ...], name: str) -> np.ndarray:
    array = np.array(value, dtype=float)
    if array.shape != shape:
        raise ProgramError(f"{name}: shape {array.shape}, expected {shape}")
    if not np.all(np.isfinite(array)):
        raise ProgramError(f"{name}: not finite: {array.tolist()}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class SignificantPose:
    """One pose of the taught program.

    Attributes:
        index: position in the program, 0 based.
        kind: "stop" (the operator held still there, marked it, or the session began or ended
            there: the replay halts) or "via" (passed through).
        time_s: when it was taught [s], on the session's clock.
        q: (7,) joint positions [rad], joint1..joint7.
        tcp_position_m: (3,) TCP position in world [m].
        tcp_quaternion_xyzw: (4,) TCP orientation in world, unit quaternion x-y-z-w.
        label: the label of a mark event ("pick", "place"), else None.
    """

    index: int
    kind: str
    time_s: float
    q: np.ndarray
    tcp_position_m: np.ndarray
    tcp_quaternion_xyzw: np.ndarray
    label: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ProgramError(f"kind {self.kind!r}: expected one of {KINDS}")
        if not math.isfinite(self.time_s):
            raise ProgramError(f"time_s: not finite: {self.time_s}")
        if self.label is not None and not isinstance(self.label, str):
            raise ProgramError(f"label: expected a string or None, got {self.label!r}")
        object.__setattr__(self, "index", int(self.index))
        object.__setattr__(self, "time_s", float(self.time_s))
        object.__setattr__(self, "q", _frozen(self.q, (N_JOINTS,), "q"))
        object.__setattr__(self, "tcp_position_m", _frozen(self.tcp_position_m, (3,), "tcp_position_m"))
        object.__setattr__(self, "tcp_quaternion_xyzw", _frozen(self.tcp_quaternion_xyzw, (4,), "tcp_quaternion_xyzw"))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SignificantPose):
            return NotImplemented
        return (self.index, self.kind, self.time_s, self.label) == (other.index, other.kind, other.time_s, other.label) \
            and all(np.array_equal(getattr(self, f), getattr(other, f))
                    for f in ("q", "tcp_position_m", "tcp_quaternion_xyzw"))

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class TaughtProgram:
    """What a teach session produced: the significant poses and how they were obtained.

    Attributes:
        poses: the significant poses in time order; the first and the last are stops.
        joint_names: names of the 7 joints, the order of every q.
        teach_duration_s: length of the teach session [s].
        tool: the tool as used while teaching: {"name", "file", "mass_kg", "true_mass_kg", "toml": the tool
            file's text as taught (replay and report use it, not the file, which may have changed since)}.
        settings: how the session ran (compensation mode, motion source, seed, program file,
            admittance parameters, ...): free-form JSON.
        extraction: the rule's parameters and result figures (see `extract_significant_poses`).
        run_id: the identity of the teach session (also in teach.mcap, teach.json and what replay
            and report write); None in a file written before run ids.
    """

    poses: tuple[SignificantPose, ...]
    joint_names: tuple[str, ...]
    teach_duration_s: float
    tool: dict
    settings: dict
    extraction: dict
    run_id: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "poses", tuple(self.poses))
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        object.__setattr__(self, "teach_duration_s", float(self.teach_duration_s))


def tool_file_changed(program: TaughtProgram) -> str | None:
    """A sentence when the tool file named in program.json is no longer the one taught with (edited, recalibrated
    over, gone): replay and report use the tool as taught, and say so. None when it is the same, or unknown."""
    text, file = program.tool.get("toml"), program.tool.get("file", "")
    if text is None:
        return None
    try:  # read as the teach read it (a regular file, its byte-order mark dropped): a pipe must not block here
        now = read_input_text(Path(file))
    except ConfigError as error:
        return (f"the tool file {file} cannot be read ({error.problem}): the tool as taught is used (program.json "
                f"keeps its text)")
    if now != text:
        return f"the tool file {file} has changed since the teach: the tool as taught is used (program.json keeps it)"
    return None


def pose_kinds_array(program: TaughtProgram) -> np.ndarray:
    """The kinds of the program's poses, (n,) read-only array of "stop" / "via" strings."""
    kinds = np.array([pose.kind for pose in program.poses], dtype="<U4")
    kinds.setflags(write=False)
    return kinds


def program_to_dict(program: TaughtProgram) -> dict:
    """The program as plain JSON types (the layout of program.json)."""
    return {
        "format": FORMAT,
        "version": VERSION,
        **({"run_id": program.run_id} if program.run_id is not None else {}),
        "joint_names": list(program.joint_names),
        "teach_duration_s": float(program.teach_duration_s),
        "tool": program.tool,
        "settings": program.settings,
        "extraction": program.extraction,
        "poses": [
            {
                "index": pose.index,
                "kind": pose.kind,
                "time_s": pose.time_s,
                "q": pose.q.tolist(),
                "tcp_position_m": pose.tcp_position_m.tolist(),
                "tcp_quaternion_xyzw": pose.tcp_quaternion_xyzw.tolist(),
                "label": pose.label,
            }
            for pose in program.poses
        ],
    }


def write_program(path: str | Path, program: TaughtProgram) -> None:
    """Writes program.json atomically: all or nothing, an existing file stays intact on failure.

    The text is serialised first (a non-JSON or non-finite value in tool/settings/extraction
    raises TypeError/ValueError before anything is written), then written with
    `wtp.files.write_text_atomic` (an OutputError when the disk is full or the folder read-only).
    """
    path = Path(path)
    text = json.dumps(program_to_dict(program), indent=2, allow_nan=False) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, text)


def load_program(path: str | Path) -> TaughtProgram:
    """Reads and validates program.json; any problem is a ConfigError naming the file and the key."""
    path = Path(path)
    text = read_input_text(path)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(path, "", f"not valid JSON ({e.msg} at line {e.lineno} column {e.colno})") from None
    return program_from_dict(data, str(path))


def program_from_dict(data: object, source: str) -> TaughtProgram:
    """Validates the layout of program.json (format, version, keys, shapes, numbers, kinds) into a TaughtProgram."""
    if not isinstance(data, dict):
        raise ConfigError(source, "", f"expected a JSON object, got {type(data).__name__}")
    _check_keys(data, _TOP_KEYS, _OPTIONAL_TOP_KEYS, source, "")
    run_id = data.get("run_id")
    if run_id is not None and not (isinstance(run_id, str) and run_id):
        raise ConfigError(source, "run_id", f"expected a non-empty string, got {run_id!r}")
    if data["format"] != FORMAT:
        raise ConfigError(source, "format", f"expected {FORMAT!r}, got {data['format']!r}")
    version = data["version"]
    if isinstance(version, bool) or version != VERSION:
        raise ConfigError(source, "version", f"this wtp reads version {VERSION}, got {version!r}")
    names = data["joint_names"]
    if not isinstance(names, list) or tuple(names) != JOINT_NAMES:
        raise ConfigError(source, "joint_names", f"expected {list(JOINT_NAMES)}, got {names!r}")
    duration = _number(data["teach_duration_s"], source, "teach_duration_s")
    if duration < 0:
        raise ConfigError(source, "teach_duration_s", f"must be >= 0, got {duration}")
    for key in ("tool", "settings", "extraction"):
        if not isinstance(data[key], dict):
            raise ConfigError(source, key, f"expected a JSON object, got {type(data[key]).__name__}")
    for key in ("name", "file"):
        if not isinstance(data["tool"].get(key), str) or not data["tool"][key]:
            raise ConfigError(source, f"tool.{key}", "missing or not a string")
    if "toml" in data["tool"] and not isinstance(data["tool"]["toml"], str):
        raise ConfigError(source, "tool.toml", "expected the tool file's text (a string)")
    for key in ("mass_kg", "true_mass_kg"):
        if key in data["tool"] and _number(data["tool"][key], source, f"tool.{key}") <= 0:
            raise ConfigError(source, f"tool.{key}", f"must be positive, got {data['tool'][key]!r}")
    raw_poses = data["poses"]
    if not isinstance(raw_poses, list):
        raise ConfigError(source, "poses", f"expected a list, got {type(raw_poses).__name__}")
    if not raw_poses:
        raise ConfigError(source, "poses", "no poses: a program needs at least one")
    poses = []
    for n, raw in enumerate(raw_poses):
        key = f"poses[{n}]"
        if not isinstance(raw, dict):
            raise ConfigError(source, key, f"expected a JSON object, got {type(raw).__name__}")
        _check_keys(raw, _POSE_KEYS, _OPTIONAL_POSE_KEYS, source, key)
        index = raw["index"]
        if isinstance(index, bool) or index != n:
            raise ConfigError(source, f"{key}.index", f"expected {n}, got {index!r}")
        kind = raw["kind"]
        if kind not in KINDS:
            raise ConfigError(source, f"{key}.kind", f"expected one of {list(KINDS)}, got {kind!r}")
        time = _number(raw["time_s"], source, f"{key}.time_s")
        if poses and time <= poses[-1].time_s:
            raise ConfigError(source, f"{key}.time_s", f"{time} is not after poses[{n - 1}]'s {poses[-1].time_s}")
        q = _vector(raw["q"], N_JOINTS, source, f"{key}.q")
        position = _vector(raw["tcp_position_m"], 3, source, f"{key}.tcp_position_m")
        quaternion = _vector(raw["tcp_quaternion_xyzw"], 4, source, f"{key}.tcp_quaternion_xyzw")
        if abs(float(np.linalg.norm(quaternion)) - 1.0) > _QUATERNION_NORM_TOLERANCE:
            raise ConfigError(source, f"{key}.tcp_quaternion_xyzw",
                              f"not a unit quaternion (norm {np.linalg.norm(quaternion):.9g})")
        label = raw.get("label")
        if label is not None and (not isinstance(label, str) or not label):
            raise ConfigError(source, f"{key}.label", f"expected a non-empty string or null, got {label!r}")
        poses.append(SignificantPose(index=n, kind=kind, time_s=time, q=q, tcp_position_m=position,
                                     tcp_quaternion_xyzw=quaternion, label=label))
    for n in (0, len(poses) - 1):
        if poses[n].kind != "stop":
            raise ConfigError(source, f"poses[{n}].kind", "the first and the last pose must be stops")
    return TaughtProgram(poses=tuple(poses), joint_names=tuple(names), teach_duration_s=duration,
                         tool=data["tool"], settings=data["settings"], extraction=data["extraction"], run_id=run_id)


def _check_keys(table: dict, allowed: tuple[str, ...], optional: tuple[str, ...], source: str, where: str) -> None:
    prefix = f"{where}." if where else ""
    for key in table:
        if key not in allowed:
            raise ConfigError(source, f"{prefix}{key}", f"unknown key; expected one of {list(allowed)}")
    for key in allowed:
        if key not in table and key not in optional:
            raise ConfigError(source, f"{prefix}{key}", "missing key")


def _is_number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _number(value: object, source: str, key: str) -> float:
    if not _is_number(value):
        raise ConfigError(source, key, f"expected a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(source, key, f"not a finite number: {value!r}")
    return float(value)


def _vector(value: object, length: int, source: str, key: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) != length:
        got = f"{len(value)} elements" if isinstance(value, list) else repr(value)
        raise ConfigError(source, key, f"expected a list of {length} numbers, got {got}")
    for m, x in enumerate(value):
        if not _is_number(x):
            raise ConfigError(source, f"{key}[{m}]", f"expected a number, got {x!r}")
        if not math.isfinite(x):
            raise ConfigError(source, f"{key}[{m}]", f"not a finite number: {x!r}")
    return np.array(value, dtype=float)


def teach_program_file(program) -> str | None:
    """The teach program a program.json came from: its absolute path, or the path as given if that one is gone
    (older files stored only the path as given, relative to where teach ran)."""
    stored, given = program.settings.get("program"), program.settings.get("program_as_given")
    if stored and Path(stored).is_absolute() and not Path(stored).is_file() and given and Path(given).is_file():
        return given
    return stored
