"""Reading and validating TOML configuration (tool files, teach programs).

Every fault is a `ConfigError(file, dotted key, problem)`: one line naming the file, the key and
what is wrong. Rotations: quaternions are w-x-y-z; `rpy_deg = [roll, pitch, yaw]` in degrees means
R = Rz(yaw) @ Ry(pitch) @ Rx(roll) (about the fixed x, then y, then z axis, as in URDF).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np

from wtp.errors import ConfigError
from wtp.files import read_input_text

FRAME_KEYS = ("position_m", "quaternion_wxyz", "rpy_deg")


def read_toml(path: Path) -> dict:
    """The parsed TOML file, or a ConfigError naming it (missing, unreadable, not a file, too long, bad syntax)."""
    if Path(path).suffix.lower() == ".json":  # teach's program.json given for its program: a TOML syntax error
        raise ConfigError(path, "", "is JSON, not a TOML file: program.json, teach.json and trajectory.json are "
                                    "what wtp writes; give their folder to wtp replay, report or export")
    return parse_toml(read_input_text(path), path)


def parse_toml(text: str, source: str | Path) -> dict:
    """TOML text read from `source`, parsed; a ConfigError naming it on a syntax error or on arrays or tables
    nested deeper than Python's recursion limit lets tomllib read (valid TOML, but no wtp file nests so)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(source, "", f"TOML syntax error: {e}") from None
    except RecursionError:
        raise ConfigError(source, "", "arrays or tables nested too deep to read (hundreds of levels)") from None


def resolve_named_file(path: str | Path, folder: Path, what: str, elsewhere: dict[str, str] | None = None) -> Path:
    """A path as given, or a shipped name resolved to folder/NAME.toml.

    A name is a relative path without a suffix and without "..": "gripper" is folder/gripper.toml,
    "zoo/spindle" is folder/zoo/spindle.toml. Anything with a suffix is a path, as given.
    `elsewhere`: sub-folders that hold something else ({"studies": "a study: run it with `wtp sweep`"}),
    left out of the names and refused with that hint.
    """
    elsewhere = elsewhere or {}
    p = Path(path)
    if p.suffix == "" and not p.is_absolute() and ".." not in p.parts and p.parts:
        if p.parts[0] in elsewhere and (folder / f"{p}.toml").is_file():
            raise ConfigError(folder / f"{p}.toml", "", f"not a {what} but {elsewhere[p.parts[0]]}")
        p = folder / f"{p}.toml"
        if not p.is_file():
            names = sorted(name for f in folder.rglob("*.toml")
                           if (name := f.relative_to(folder).with_suffix("").as_posix()).split("/")[0] not in elsewhere)
            raise ConfigError(p, "", f"no {what} named {str(path)!r}; {_available(str(path), names)}")
    return p


def _available(asked: str, names: list[str]) -> str:
    """The names near `asked` first, then the top-level ones, and a sub-folder's in full when `asked` is in it,
    else counted (the zoo has dozens)."""
    import difflib

    near = difflib.get_close_matches(asked, names, n=3, cutoff=0.6)
    asked_folder = asked.split("/")[0] if "/" in asked else None
    listed, folders = [], {}
    for name in names:
        folder = name.split("/")[0] if "/" in name else None
        if folder is None or folder == asked_folder:
            listed.append(name)
        else:
            folders[folder] = folders.get(folder, 0) + 1
    listed = ", ".join(listed + [f"{n} in {folder}/" for folder, n in sorted(folders.items())]) or "none"
    return (f"did you mean {' or '.join(repr(n) for n in near)}? " if near else "") + f"available: {listed}"


_OTHER_KIND = {"study": "a study: run it with `wtp sweep`", "program": "a teach program: run it with `wtp teach`",
               "tool": "a tool file: name it as a program's `tool`"}


def refuse_other_kind(data: dict, source: str, what: str) -> None:
    """A ConfigError(source, "", "not a WHAT but ...") when the parsed file has the shape of another kind of
    wtp file (a study: axes and program; a program: steps; a tool: mass_kg), rather than its unknown keys."""
    if "axes" in data and "program" in data:
        kind = "study"
    elif "steps" in data:
        kind = "program"
    elif "mass_kg" in data:
        kind = "tool"
    else:
        return
    if kind != what:
        raise ConfigError(source, "", f"not a {what} but {_OTHER_KIND[kind]}")


def is_number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def numeric_tree(x: object) -> bool:
    return is_number(x) or (isinstance(x, list) and all(numeric_tree(v) for v in x))


def shape_words(shape: tuple[int, ...]) -> str:
    if shape == ():
        return "a number"
    if len(shape) == 1:
        return f"a list of {shape[0]} numbers"
    return f"a {'x'.join(map(str, shape))} array of numbers (list of lists)"


def read_array(value: object, shape: tuple[int, ...], source: str, key: str) -> np.ndarray:
    """A TOML value as a float array of `shape` (a 0-d array for a number), finite."""
    arr = None
    if numeric_tree(value):
        try:
            arr = np.array(value, dtype=float)
        except ValueError:
            arr = None
    if arr is None or arr.shape != shape:
        raise ConfigError(source, key, f"expected {shape_words(shape)}, got {short(value)}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(source, key, f"non-finite value: {short(value)}")
    return arr


def read_table(value: object, source: str, key: str) -> dict:
    if not isinstance(value, dict):
        raise ConfigError(source, key, f"expected a table, got {short(value)}")
    return value


def read_bound(value: object, source: str, key: str, extra_keys: tuple[str, ...] = ()) -> dict[str, float]:
    """An [expect] entry {max = x} / {min = x} / both (min <= max) as floats; `extra_keys` are the caller's.

    An unquoted figure name (teach.hold_drift_mm = {max = 1}) is a TOML table of tables: said so, with the fix."""
    table = read_table(value, source, key)
    nested, inner = [], table
    while (name := next((n for n, v in inner.items() if isinstance(v, dict)), None)) is not None:
        nested.append(name)
        inner = inner[name]
    if nested:
        figure = ".".join([key.split(".", 1)[-1], *nested])
        raise ConfigError(source, f"{key}.{'.'.join(nested)}", f'a figure\'s name has dots, so it is quoted: write '
                                                               f'"{figure}" = {{ max = ... }}')
    check_keys(table, ("max", "min", *extra_keys), source, key)
    if "max" not in table and "min" not in table:
        raise ConfigError(source, key, "give max and/or min")
    bound = {side: float(read_array(table[side], (), source, f"{key}.{side}")) for side in ("max", "min")
             if side in table}
    if bound.get("min", -math.inf) > bound.get("max", math.inf):
        raise ConfigError(source, key, f"min {bound['min']:g} is above max {bound['max']:g}: the check can never hold")
    return bound


def require(table: dict, key: str, source: str, prefix: str) -> object:
    if key not in table:
        raise ConfigError(source, f"{prefix}.{key}" if prefix else key, "missing key")
    return table[key]


def check_keys(table: dict, valid: tuple[str, ...], source: str, prefix: str) -> None:
    for k in table:
        if k not in valid:
            raise ConfigError(source, f"{prefix}.{k}" if prefix else k,
                              f"unknown key; valid keys: {', '.join(valid)}")


def read_header(data: dict, valid: tuple[str, ...], source: str, version: int) -> str:
    """Checks a format-versioned file's top-level keys and `format`; returns its `name`."""
    check_keys(data, valid, source, "")
    found = require(data, "format", source, "")
    if not (type(found) is int and found == version):  # 1.0 and true are not the integer 1
        raise ConfigError(source, "format", f"unsupported format version {found!r}; this wtp reads {version}")
    return read_string(require(data, "name", source, ""), source, "name")


def read_string(value: object, source: str, key: str) -> str:
    if not isinstance(value, str):
        raise ConfigError(source, key, f"expected a string, got {short(value)}")
    return value


def as_given(value: object) -> str:
    """A number for a message as it was given: the shortest text that reads back as the same float (1.0000001,
    where %g said 1 and "--speed must be at most 1, got 1" made no sense), an integral one without ".0" (2, not
    2.0), an integer as written; numpy's scalars alike; anything else as `short`."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        text = repr(float(value))
        return text[:-2] if text.endswith(".0") else text
    return short(value)


def short(value: object, limit: int = 60) -> str:
    text = repr(value).replace("\n", " ")
    return text if len(text) <= limit else text[: limit - 3] + "..."


def read_frame(value: object, source: str, key: str) -> tuple[np.ndarray, np.ndarray]:
    table = read_table(value, source, key)
    check_keys(table, FRAME_KEYS, source, key)
    position = read_array(require(table, "position_m", source, key), (3,), source, f"{key}.position_m")
    if "quaternion_wxyz" in table and "rpy_deg" in table:
        raise ConfigError(source, key, "give at most one of quaternion_wxyz and rpy_deg")
    if "quaternion_wxyz" in table:
        q = read_array(table["quaternion_wxyz"], (4,), source, f"{key}.quaternion_wxyz")
        scale = float(np.max(np.abs(q)))  # scaled first: the norm of [1e300, 1e300, 0, 0] overflows to inf
        if scale < 1e-9:  # then its norm is below 2e-9
            raise ConfigError(source, f"{key}.quaternion_wxyz", "quaternion has zero norm")
        q = q / scale
        return position, quat_wxyz_to_matrix(q / np.linalg.norm(q))
    if "rpy_deg" in table:
        rpy = read_array(table["rpy_deg"], (3,), source, f"{key}.rpy_deg")
        return position, rpy_to_matrix(np.radians(rpy))
    return position, np.eye(3)


def quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of the unit quaternion (w, x, y, z) (scipy)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(np.asarray(q, dtype=float), scalar_first=True).as_matrix()


def rpy_to_matrix(rpy_rad: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) @ Ry(pitch) @ Rx(roll) (scipy: extrinsic x, y, z)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", np.asarray(rpy_rad, dtype=float)).as_matrix() + 0.0  # -0.0 to 0.0 for printing


def frozen_array(values, dtype=float) -> np.ndarray:
    """A read-only copy of `values` as an array (for frozen dataclasses and constants)."""
    out = np.array(values, dtype=dtype)
    out.setflags(write=False)
    return out


def param_vector(owner: str, name: str, values, n: int) -> np.ndarray:
    """A parameter of n finite numbers as a read-only array, or ConfigError(owner, name, ...)."""
    out = None
    if isinstance(values, np.ndarray) or numeric_tree(values):
        try:
            out = np.array(values, dtype=float)
        except (TypeError, ValueError):
            out = None
    if out is None or out.shape != (n,) or not np.all(np.isfinite(out)):
        raise ConfigError(owner, name, f"expected {n} finite numbers, got {short(values)}")
    out.setflags(write=False)
    return out


def param_number(owner: str, name: str, value, low: float = -np.inf, high: float = np.inf,
                 low_open: bool = False) -> float:
    """A parameter that is one finite number in [low, high] (or (low, high] with low_open), as a float."""
    if not (is_number(value) or isinstance(value, (np.floating, np.integer))) or not np.isfinite(value):
        raise ConfigError(owner, name, f"expected a finite number, got {short(value)}")
    if value < low or value > high or (low_open and value == low):
        bounds = f"{'(' if low_open else '['}{low:g}, {high:g}]"
        raise ConfigError(owner, name, f"must be in {bounds}, got {as_given(value)}")
    return float(value)
