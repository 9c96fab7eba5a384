"""The tool on the F/T sensor: mass, centre of mass, inertia, mounting, TCP and grasp.

A tool is read from a TOML file (format: tools/README.md) into a frozen, validated `Tool`.
Frames: `ft_sensor` (the sensor's measuring frame), `tool` (the file's frame, placed on
the sensor by `[mount]`), `tcp`. Conventions used throughout:

- quaternions are w-x-y-z;
- `rpy_deg = [roll, pitch, yaw]` in degrees means R = Rz(yaw) @ Ry(pitch) @ Rx(roll)
  (rotate about the fixed x, then the fixed y, then the fixed z axis, as in URDF);
- products of inertia are tensor elements, I_xy = -integral(x y dm).
"""

from __future__ import annotations

import dataclasses
import math
import unicodedata
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wtp.config import (as_given, check_keys, is_number, parse_toml, read_array, read_frame, require,
                        resolve_named_file, refuse_other_kind, short, shape_words, read_string, read_table)
from wtp.errors import ConfigError
from wtp.files import read_input_text
from wtp.names import MAX_LABEL_CHARS
from wtp.paths import TOOLS_DIR

__all__ = [
    "FORMAT_VERSION",
    "ParameterUncertainty",
    "Tool",
    "check_mass",
    "check_plausible",
    "load_tool",
    "tool_from_dict",
    "with_mass_scaled",
]

FORMAT_VERSION = 1
MIN_MASS_KG = 0.01

RATED_PAYLOAD_KG = 7.0
"""The LWR 4+'s rated payload (robots/lwr4plus/README.md): the heaviest tool a file may describe."""
COM_DISTANCE_MAX_M = 0.3
"""The tool's centre of mass at most this far from the sensor origin (the LWR's load diagram ends
well inside it: 7 kg at 0.3 m already loads the wrist with 21 N m)."""
MOUNT_DISTANCE_MAX_M = 0.3
"""The tool frame's origin (`[mount] position_m`) at most this far from the sensor origin."""
GYRATION_MIN_M = 1e-4
"""Every principal moment about the centre of mass at least mass * GYRATION_MIN_M^2 (a radius of gyration
of 0.1 mm: no tool is that thin about any axis; MuJoCo refuses moments of 1e-15 kg m^2 and below)."""

REACH_MAX_M = 1.0
"""TCP and grasp at most this far from the sensor origin; every part of a tool within this radius,
so no principal moment about the centre of mass can exceed mass * REACH_MAX_M^2."""

DEFAULT_MASS_UNCERTAINTY = 0.05
"""Default |dm| as a fraction of the mass."""
DEFAULT_COM_UNCERTAINTY_M = 0.002
"""Default |dc| per sensor axis [m]."""
DEFAULT_INERTIA_UNCERTAINTY = 0.10
"""Default |dI| of all six elements, as a fraction of the largest diagonal element of the
inertia about the sensor origin."""

_TOP_KEYS = ("format", "name", "description", "mass_kg", "com_m", "inertia", "geometry",
             "mount", "tcp", "grasp", "uncertainty")
_INERTIA_KEYS = ("about_com_kgm2", "ixx", "iyy", "izz", "ixy", "ixz", "iyz")
_SHAPES = {
    "hollow_cylinder": ("inner_radius_m", "outer_radius_m", "height_m"),
    "cylinder": ("radius_m", "height_m"),
    "box": ("size_m",),
}
_UNCERTAINTY_KEYS = ("mass_kg", "com_m", "inertia_kgm2")


@dataclass(frozen=True, eq=False)
class ParameterUncertainty:
    """Bounds |dphi| on the tool's inertial parameters, all in the ft_sensor frame.

    Attributes:
        mass_kg: |dm| in [kg], >= 0.
        com_m: (3,) |dc| per sensor axis in [m], >= 0.
        inertia_kgm2: (6,) |dI| for [Ixx, Ixy, Ixz, Iyy, Iyz, Izz] about the sensor origin,
            sensor axes, in [kg m^2], >= 0.
    """

    mass_kg: float
    com_m: np.ndarray
    inertia_kgm2: np.ndarray

    def __post_init__(self) -> None:
        where = "ParameterUncertainty"
        for name, shape in (("mass_kg", ()), ("com_m", (3,)), ("inertia_kgm2", (6,))):
            _set(self, name, _bounded(_as_array(getattr(self, name), shape, where, name), (np.inf, ""), where, name))
        object.__setattr__(self, "mass_kg", float(self.mass_kg))


@dataclass(frozen=True, eq=False)
class Tool:
    """A rigid tool on the F/T sensor; arrays are read-only float64.

    Attributes:
        name: short identifier.
        source: path of the file it came from.
        mass_kg: mass in [kg], > 0.
        com_m: (3,) centre of mass in the tool frame [m].
        inertia_com_kgm2: (3, 3) inertia about the COM, tool axes [kg m^2].
        mount_position_m: (3,) tool-frame origin in the ft_sensor frame [m].
        mount_rotation: (3, 3) R_sensor_tool, tool axes expressed in sensor axes.
        tcp_position_m: (3,) TCP in the tool frame [m].
        tcp_rotation: (3, 3) R_tool_tcp.
        grasp_position_m: (3,) where the operator's hand acts, tool frame [m].
        uncertainty: parameter bounds for the adaptive threshold.
        description: free text.
        text: the tool file's text as read (None: a tool built in code).
        com_sensor_m: (3,) COM in the ft_sensor frame [m] (derived).
        inertia_com_sensor_kgm2: (3, 3) inertia about the COM, sensor axes (derived).
        tcp_sensor_position_m: (3,) TCP in the ft_sensor frame [m] (derived).
        tcp_sensor_rotation: (3, 3) R_sensor_tcp (derived).
        grasp_sensor_position_m: (3,) grasp point in the ft_sensor frame [m] (derived).
    """

    name: str
    source: str
    mass_kg: float
    com_m: np.ndarray
    inertia_com_kgm2: np.ndarray
    mount_position_m: np.ndarray
    mount_rotation: np.ndarray
    tcp_position_m: np.ndarray
    tcp_rotation: np.ndarray
    grasp_position_m: np.ndarray
    uncertainty: ParameterUncertainty
    description: str = ""
    text: str | None = field(default=None, repr=False, compare=False)
    com_sensor_m: np.ndarray = field(init=False, repr=False)
    inertia_com_sensor_kgm2: np.ndarray = field(init=False, repr=False)
    tcp_sensor_position_m: np.ndarray = field(init=False, repr=False)
    tcp_sensor_rotation: np.ndarray = field(init=False, repr=False)
    grasp_sensor_position_m: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        src = self.source
        mass = _as_array(self.mass_kg, (), src, "mass_kg")
        if not mass >= MIN_MASS_KG:
            raise ConfigError(src, "mass_kg", f"must be at least {MIN_MASS_KG:g} kg, got {as_given(float(mass))}")
        object.__setattr__(self, "mass_kg", float(mass))
        for name in ("com_m", "mount_position_m", "tcp_position_m", "grasp_position_m"):
            _set(self, name, _as_array(getattr(self, name), (3,), src, name))
        _set(self, "inertia_com_kgm2",
             _check_inertia(_as_array(self.inertia_com_kgm2, (3, 3), src, "inertia_com_kgm2"),
                            src, "inertia_com_kgm2"))
        for name in ("mount_rotation", "tcp_rotation"):
            _set(self, name, _check_rotation(_as_array(getattr(self, name), (3, 3), src, name), src, name))

        p, R = self.mount_position_m, self.mount_rotation
        _set(self, "com_sensor_m", p + R @ self.com_m)
        _set(self, "inertia_com_sensor_kgm2", _symmetrised(R @ self.inertia_com_kgm2 @ R.T))
        _set(self, "tcp_sensor_position_m", p + R @ self.tcp_position_m)
        _set(self, "tcp_sensor_rotation", R @ self.tcp_rotation)
        _set(self, "grasp_sensor_position_m", p + R @ self.grasp_position_m)


def load_tool(path: str | Path) -> Tool:
    """Loads a tool file, or a bare name resolved in TOOLS_DIR ("gripper" -> tools/gripper.toml)."""
    p = resolve_named_file(path, TOOLS_DIR, "tool")
    text = read_input_text(p)
    return tool_from_dict(parse_toml(text, p), str(p), text=text)


def tool_from_dict(data: dict, source: str, text: str | None = None) -> Tool:
    """Builds a Tool from the parsed TOML structure, validating as `load_tool` does (`text`: the file it came
    from, kept as `Tool.text`: program.json carries it, so that a replay uses the tool as taught)."""
    refuse_other_kind(data, source, "tool")
    check_keys(data, _TOP_KEYS, source, "")
    version = require(data, "format", source, "")
    if not (type(version) is int and version == FORMAT_VERSION):  # 1.0 and true are not the integer 1
        raise ConfigError(source, "format",
                          f"unsupported format version {version!r}; this wtp reads format {FORMAT_VERSION}")
    name = read_string(require(data, "name", source, ""), source, "name")
    if not name:
        raise ConfigError(source, "name", "must not be empty")
    control = next((c for c in name if unicodedata.category(c) in ("Cc", "Zl", "Zp")), None)
    if control is not None:  # it is shown in one-line warnings, the summaries and the identified file's header
        raise ConfigError(source, "name", f"contains the control character U+{ord(control):04X}; a name is one line")
    if len(name) > MAX_LABEL_CHARS:
        raise ConfigError(source, "name", f"is {len(name)} characters long; at most {MAX_LABEL_CHARS}")
    description = read_string(data.get("description", ""), source, "description")

    mass = float(read_array(require(data, "mass_kg", source, ""), (), source, "mass_kg"))
    check_mass(mass, source)
    com = read_array(require(data, "com_m", source, ""), (3,), source, "com_m")

    has_inertia, has_geometry = "inertia" in data, "geometry" in data
    if has_inertia == has_geometry:
        raise ConfigError(source, "inertia/geometry",
                          "give exactly one of [inertia] and [geometry], "
                          + ("not both" if has_inertia else "found neither"))
    if has_inertia:
        inertia = _read_inertia(data["inertia"], source)
    else:
        inertia = _geometry_inertia(data["geometry"], mass, source)

    mount_p, mount_R = read_frame(require(data, "mount", source, ""), source, "mount")
    tcp_p, tcp_R = read_frame(require(data, "tcp", source, ""), source, "tcp")
    grasp = read_table(require(data, "grasp", source, ""), source, "grasp")
    check_keys(grasp, ("position_m",), source, "grasp")
    grasp_p = read_array(require(grasp, "position_m", source, "grasp"), (3,), source, "grasp.position_m")

    _check_distance(mount_p, MOUNT_DISTANCE_MAX_M, source, "mount.position_m")  # before any inertia is moved there
    _check_distance(mount_p + mount_R @ com, COM_DISTANCE_MAX_M, source, "com_m")
    uncertainty = _read_uncertainty(data.get("uncertainty", {}), mass, com, inertia, mount_p, mount_R, source)
    tool = Tool(name=name, source=source, mass_kg=mass, com_m=com, inertia_com_kgm2=inertia,
                mount_position_m=mount_p, mount_rotation=mount_R, tcp_position_m=tcp_p,
                tcp_rotation=tcp_R, grasp_position_m=grasp_p, uncertainty=uncertainty,
                description=description, text=text)
    inertia_key = "geometry"
    if has_inertia:
        inertia_key = "inertia.about_com_kgm2" if "about_com_kgm2" in data["inertia"] else "inertia"
    check_plausible(tool, inertia_key=inertia_key)
    return tool


def check_mass(mass_kg: float, source: str, key: str = "mass_kg") -> None:
    """A ConfigError unless MIN_MASS_KG <= mass_kg <= RATED_PAYLOAD_KG."""
    if not mass_kg >= MIN_MASS_KG:
        raise ConfigError(source, key, f"must be at least {MIN_MASS_KG:g} kg (lighter is below what the sensor "
                                       f"resolves), got {as_given(mass_kg)}")
    if mass_kg > RATED_PAYLOAD_KG:
        raise ConfigError(source, key, f"{as_given(mass_kg)} kg is above the LWR 4+'s rated payload of "
                                       f"{RATED_PAYLOAD_KG:g} kg (robots/lwr4plus/README.md)")


def check_plausible(tool: Tool, mass_key: str = "mass_kg", inertia_key: str = "inertia") -> None:
    """A ConfigError (file, key, the limit) unless the tool is one the arm can carry and the simulator integrate.

    Mass within [MIN_MASS_KG, RATED_PAYLOAD_KG]; centre of mass, mount, TCP and grasp within their
    distances from the sensor origin; the principal moments about the centre of mass between
    mass * GYRATION_MIN_M^2 and mass * REACH_MAX_M^2 (symmetry, positive definiteness and the triangle inequality are the
    Tool's own checks). `mass_key` names where the mass came from (e.g. a program's scale).
    """
    src, m = tool.source, tool.mass_kg
    check_mass(m, src, mass_key)
    for key, point, limit in (("mount.position_m", tool.mount_position_m, MOUNT_DISTANCE_MAX_M),
                              ("com_m", tool.com_sensor_m, COM_DISTANCE_MAX_M),
                              ("tcp.position_m", tool.tcp_sensor_position_m, REACH_MAX_M),
                              ("grasp.position_m", tool.grasp_sensor_position_m, REACH_MAX_M)):
        _check_distance(point, limit, src, key)
    moments = np.linalg.eigvalsh(tool.inertia_com_kgm2)
    smallest, least = float(moments[0]), m * GYRATION_MIN_M ** 2
    if smallest < least:
        raise ConfigError(src, inertia_key, f"principal moment {smallest:.6g} kg m^2 is below mass * "
                          f"({1e3 * GYRATION_MIN_M:g} mm)^2 = {least:.6g} kg m^2 (no {m:.6g} kg tool is that thin)")
    largest = float(moments[-1])
    bound = m * REACH_MAX_M ** 2
    if largest > bound:
        raise ConfigError(src, inertia_key, f"principal moment {largest:.6g} kg m^2 is above mass * ({REACH_MAX_M:g} m)^2 "
                          f"= {bound:.6g} kg m^2 (no {m:.6g} kg tool within {REACH_MAX_M:g} m of the sensor has it)")


def _check_distance(point: np.ndarray, limit: float, source: str, key: str) -> None:
    scale = float(np.max(np.abs(point)))  # scaled: 1e308 is far, not an overflow
    distance = scale * float(np.linalg.norm(point / scale)) if scale > 0 else 0.0
    if distance > limit:
        raise ConfigError(source, key, f"{distance:.6g} m from the sensor origin; at most {limit:g} m")


def with_mass_scaled(tool: Tool, factor: float) -> Tool:
    """A copy with mass and inertia scaled by `factor` (> 0), COM and uncertainty kept.

    Used for the "wrong tool file" scenario: the true tool differs from what the file says.
    """
    if not (is_number(factor) and math.isfinite(factor) and factor > 0.0):
        raise ConfigError(tool.source, "mass_scale", f"must be a positive finite number, got {factor!r}")
    return dataclasses.replace(tool, mass_kg=tool.mass_kg * factor,
                               inertia_com_kgm2=tool.inertia_com_kgm2 * factor)


def _read_inertia(value: object, source: str) -> np.ndarray:
    table = read_table(value, source, "inertia")
    check_keys(table, _INERTIA_KEYS, source, "inertia")
    components = [k for k in _INERTIA_KEYS[1:] if k in table]
    if "about_com_kgm2" in table:
        if components:
            raise ConfigError(source, "inertia",
                              f"give either about_com_kgm2 or ixx..iyz, not both (found {', '.join(components)})")
        key = "inertia.about_com_kgm2"
        I = read_array(table["about_com_kgm2"], (3, 3), source, key)
    else:
        key = "inertia"
        if not components:
            raise ConfigError(source, "inertia.about_com_kgm2", "missing key (or give ixx, iyy, izz [, ixy, ixz, iyz])")
        v = {}
        for k in _INERTIA_KEYS[1:]:
            raw = require(table, k, source, "inertia") if k in ("ixx", "iyy", "izz") else table.get(k, 0.0)
            v[k] = float(read_array(raw, (), source, f"inertia.{k}"))
        I = np.array([[v["ixx"], v["ixy"], v["ixz"]],
                      [v["ixy"], v["iyy"], v["iyz"]],
                      [v["ixz"], v["iyz"], v["izz"]]])
    return _check_inertia(I, source, key)


def _geometry_inertia(value: object, mass: float, source: str) -> np.ndarray:
    """Inertia [kg m^2] about the COM of a uniform body of `mass`; cylinder axes along tool z."""
    table = read_table(value, source, "geometry")
    shape = read_string(require(table, "shape", source, "geometry"), source, "geometry.shape")
    if shape not in _SHAPES:
        raise ConfigError(source, "geometry.shape",
                          f"unknown shape {shape!r}; valid shapes: {', '.join(_SHAPES)}")
    check_keys(table, ("shape", *_SHAPES[shape]), source, "geometry")
    dims = {}
    for k in _SHAPES[shape]:
        d = read_array(require(table, k, source, "geometry"), (3,) if k == "size_m" else (), source, f"geometry.{k}")
        if np.any(d <= 0.0):
            hint = ' (a solid one is shape = "cylinder")' if k == "inner_radius_m" else ""
            raise ConfigError(source, f"geometry.{k}", f"must be positive, got {d.tolist()}{hint}")
        dims[k] = d
    if shape == "box":
        x2, y2, z2 = dims["size_m"] ** 2
        return np.diag([y2 + z2, x2 + z2, x2 + y2]) * mass / 12.0
    if shape == "cylinder":
        r1, r2 = 0.0, float(dims["radius_m"])
    else:
        r1, r2 = float(dims["inner_radius_m"]), float(dims["outer_radius_m"])
        if r1 >= r2:
            raise ConfigError(source, "geometry.inner_radius_m",
                              f"must be smaller than outer_radius_m ({r1} >= {r2})")
    h = float(dims["height_m"])
    ixx = mass / 12.0 * (3.0 * (r1**2 + r2**2) + h**2)
    izz = mass / 2.0 * (r1**2 + r2**2)
    return np.diag([ixx, ixx, izz])


def _read_uncertainty(value: object, mass: float, com: np.ndarray, inertia: np.ndarray,
                      mount_p: np.ndarray, mount_R: np.ndarray, source: str) -> ParameterUncertainty:
    table = read_table(value, source, "uncertainty")
    check_keys(table, _UNCERTAINTY_KEYS, source, "uncertainty")
    c = mount_p + mount_R @ com
    I_origin = mount_R @ inertia @ mount_R.T + mass * (c @ c * np.eye(3) - np.outer(c, c))
    defaults = {
        "mass_kg": DEFAULT_MASS_UNCERTAINTY * mass,
        "com_m": np.full(3, DEFAULT_COM_UNCERTAINTY_M),
        "inertia_kgm2": np.full(6, DEFAULT_INERTIA_UNCERTAINTY * float(np.max(np.diag(I_origin)))),
    }
    shapes = {"mass_kg": (), "com_m": (3,), "inertia_kgm2": (6,)}
    # an uncertainty beyond the value itself (or the plausibility bounds) is no tool model: calibrate instead
    highs = {"mass_kg": (mass, "the tool's mass [kg]"), "com_m": (COM_DISTANCE_MAX_M, "the COM's bound [m]"),
             "inertia_kgm2": (mass * REACH_MAX_M**2, "the mass times the reach squared [kg m^2]")}
    values = {}
    for k in _UNCERTAINTY_KEYS:
        key = f"uncertainty.{k}"
        values[k] = (_bounded(read_array(table[k], shapes[k], source, key), highs[k], source, key)
                     if k in table else defaults[k])
    return ParameterUncertainty(mass_kg=float(values["mass_kg"]), com_m=values["com_m"],
                                inertia_kgm2=values["inertia_kgm2"])


def _check_inertia(I: np.ndarray, source: str, key: str) -> np.ndarray:
    """Returns the symmetrised inertia after checking symmetry, SPD and the triangle inequality."""
    scale = float(np.max(np.abs(I)))
    if np.max(np.abs(I - I.T)) > 1e-9 * scale:
        raise ConfigError(source, key, "inertia is not symmetric")
    I = _symmetrised(I)
    moments = np.linalg.eigvalsh(I)
    if moments[0] <= 0.0:
        raise ConfigError(source, key, f"inertia is not positive definite (principal moments {_fmt(moments)})")
    if moments[2] > moments[0] + moments[1] + 1e-9 * moments.sum():
        raise ConfigError(source, key, "principal moments break the triangle inequality "
                          f"({moments[2]:.6g} > {moments[0]:.6g} + {moments[1]:.6g})")
    return I


def _check_rotation(R: np.ndarray, source: str, key: str) -> np.ndarray:
    if np.max(np.abs(R @ R.T - np.eye(3))) > 1e-9 or np.linalg.det(R) <= 0.0:
        raise ConfigError(source, key, "not a rotation matrix")
    return R


def _as_array(value: object, shape: tuple[int, ...], source: str, key: str) -> np.ndarray:
    """Any array-like as a read-only float64 copy of `shape`, finite."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(source, key, f"expected {shape_words(shape)}, got {short(value)}") from None
    if arr.shape != shape:
        raise ConfigError(source, key, f"expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(source, key, "non-finite value")
    arr.setflags(write=False)
    return arr


def _bounded(arr: np.ndarray, high: tuple[float, str], source: str, key: str) -> np.ndarray:
    if np.any(arr < 0.0):
        raise ConfigError(source, key, f"uncertainty must be >= 0, got {arr.tolist()}")
    if np.any(arr > high[0]):
        raise ConfigError(source, key, f"uncertainty above {high[0]:g} ({high[1]}): the adaptive threshold would "
                          f"swallow every push; identify the tool with `wtp calibrate`, got {arr.tolist()}")
    return arr


def _symmetrised(I: np.ndarray) -> np.ndarray:
    return 0.5 * (I + I.T)


def _set(obj: object, name: str, arr: np.ndarray) -> None:
    arr = np.array(arr, dtype=float)
    arr.setflags(write=False)
    object.__setattr__(obj, name, arr)


def _fmt(values: np.ndarray) -> str:
    return ", ".join(f"{v:.6g}" for v in values)


