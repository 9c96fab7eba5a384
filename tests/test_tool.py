"""Tests of wtp.model.tool: loading, validation and frame transforms of tool descriptions."""

import dataclasses

import numpy as np
import pytest

from wtp.errors import ConfigError
from wtp.paths import TOOLS_DIR
from wtp.model.tool import Tool, load_tool, tool_from_dict, with_mass_scaled

BASE = """\
format = 1
name = "probe"
mass_kg = 1.0
com_m = [0.0, 0.0, 0.05]

[inertia]
about_com_kgm2 = [[0.002, 0.0, 0.0], [0.0, 0.002, 0.0], [0.0, 0.0, 0.001]]

[mount]
position_m = [0.0, 0.0, 0.0]
quaternion_wxyz = [1.0, 0.0, 0.0, 0.0]

[tcp]
position_m = [0.0, 0.0, 0.1]

[grasp]
position_m = [0.0, 0.0, 0.05]
"""
INERTIA = "[inertia]\nabout_com_kgm2 = [[0.002, 0.0, 0.0], [0.0, 0.002, 0.0], [0.0, 0.0, 0.001]]\n"


def _geometry(body: str) -> str:
    return BASE.replace(INERTIA, f"[geometry]\n{body}\n")


def _inertia(matrix: str) -> str:
    return BASE.replace(INERTIA, f"[inertia]\nabout_com_kgm2 = {matrix}\n")


BAD = {
    "not_spd": (_inertia("[[0.002, 0.0, 0.0], [0.0, 0.002, 0.0], [0.0, 0.0, -0.001]]"),
                "inertia.about_com_kgm2", "positive definite"),
    "triangle": (_inertia("[[0.001, 0.0, 0.0], [0.0, 0.001, 0.0], [0.0, 0.0, 0.003]]"),
                 "inertia.about_com_kgm2", "triangle inequality"),
    "asymmetric": (_inertia("[[0.002, 0.0005, 0.0], [0.0, 0.002, 0.0], [0.0, 0.0, 0.001]]"),
                   "inertia.about_com_kgm2", "not symmetric"),
    "unknown_grasp_key": (BASE + 'colour = "red"\n', "grasp.colour", "valid keys: position_m"),
    "unknown_key": (BASE.replace('name = "probe"', 'name = "probe"\ncolour = "red"'),
                    "colour", "unknown key"),
    "unknown_nested_key": (BASE.replace("[mount]\n", "[mount]\noffset_m = 0.1\n"),
                           "mount.offset_m", "unknown key"),
    "missing_mass": (BASE.replace("mass_kg = 1.0\n", ""), "mass_kg", "missing key"),
    "missing_grasp_position": (BASE.replace("position_m = [0.0, 0.0, 0.05]\n", ""),
                               "grasp.position_m", "missing key"),
    "com_wrong_shape": (BASE.replace("com_m = [0.0, 0.0, 0.05]", "com_m = [0.0, 0.05]"),
                        "com_m", "list of 3 numbers"),
    "inertia_wrong_shape": (_inertia("[[0.002, 0.0], [0.0, 0.002]]"), "inertia.about_com_kgm2", "3x3"),
    "mass_wrong_type": (BASE.replace("mass_kg = 1.0", 'mass_kg = "1.0"'), "mass_kg", "expected a number"),
    "mass_bool": (BASE.replace("mass_kg = 1.0", "mass_kg = true"), "mass_kg", "expected a number"),
    "mass_nan": (BASE.replace("mass_kg = 1.0", "mass_kg = nan"), "mass_kg", "non-finite"),
    "com_inf": (BASE.replace("com_m = [0.0, 0.0, 0.05]", "com_m = [0.0, inf, 0.05]"), "com_m", "non-finite"),
    "mass_zero": (BASE.replace("mass_kg = 1.0", "mass_kg = 0.0"), "mass_kg", "must be at least 0.01 kg"),
    "mass_negative": (BASE.replace("mass_kg = 1.0", "mass_kg = -1.0"), "mass_kg", "must be at least 0.01 kg"),
    "both_inertia_geometry": (BASE + '[geometry]\nshape = "cylinder"\nradius_m = 0.03\nheight_m = 0.05\n',
                              "inertia/geometry", "not both"),
    "neither_inertia_geometry": (BASE.replace(INERTIA, ""), "inertia/geometry", "found neither"),
    "unknown_shape": (_geometry('shape = "sphere"\nradius_m = 0.03'), "geometry.shape", "valid shapes"),
    "wrong_shape_key": (_geometry('shape = "box"\nradius_m = 0.03'), "geometry.radius_m", "valid keys"),
    "negative_radius": (_geometry('shape = "cylinder"\nradius_m = -0.03\nheight_m = 0.05'),
                        "geometry.radius_m", "must be positive"),
    "zero_box_edge": (_geometry('shape = "box"\nsize_m = [0.1, 0.0, 0.1]'), "geometry.size_m", "must be positive"),
    "inner_ge_outer": (_geometry('shape = "hollow_cylinder"\ninner_radius_m = 0.04\n'
                                 'outer_radius_m = 0.03\nheight_m = 0.05'),
                       "geometry.inner_radius_m", "smaller than outer_radius_m"),
    "zero_quaternion": (BASE.replace("[1.0, 0.0, 0.0, 0.0]", "[0.0, 0.0, 0.0, 0.0]"),
                        "mount.quaternion_wxyz", "zero norm"),
    "quaternion_and_rpy": (BASE.replace("[mount]\n", "[mount]\nrpy_deg = [0.0, 0.0, 30.0]\n"),
                           "mount", "at most one"),
    "negative_uncertainty": (BASE + "[uncertainty]\nmass_kg = -0.01\n", "uncertainty.mass_kg", ">= 0"),
    "negative_com_uncertainty": (BASE + "[uncertainty]\ncom_m = [0.001, -0.001, 0.001]\n",
                                 "uncertainty.com_m", ">= 0"),
    "format_version": (BASE.replace("format = 1", "format = 2"), "format", "unsupported format version 2"),
    "format_missing": (BASE.replace("format = 1\n", ""), "format", "missing key"),
    "syntax_error": (BASE.replace("mass_kg = 1.0", "mass_kg = = 1.0"), "", "TOML syntax error"),
    # implausible set-ups: beyond the arm's payload, or no physical tool on a wrist sensor
    "above_payload": (BASE.replace("mass_kg = 1.0", "mass_kg = 500.0"), "mass_kg", "above the LWR 4+'s rated payload of 7 kg"),
    "next_to_nothing": (BASE.replace("mass_kg = 1.0", "mass_kg = 1e-300"), "mass_kg", "must be at least 0.01 kg"),
    "com_10_m_away": (BASE.replace("com_m = [0.0, 0.0, 0.05]", "com_m = [10.0, 0.0, 0.05]"), "com_m",
                      "10.0001 m from the sensor origin; at most 0.3 m"),
    "inertia_1e12": (_inertia("[[1e12, 0.0, 0.0], [0.0, 1e12, 0.0], [0.0, 0.0, 1e12]]"), "inertia.about_com_kgm2",
                     "principal moment 1e+12 kg m^2 is above mass * (1 m)^2"),
    # a point mass: MuJoCo's and Pinocchio's inertia checks raised ValueError (a traceback) at 1e-15 and below
    "inertia_1e-300": (_inertia("[[1e-300, 0.0, 0.0], [0.0, 1e-300, 0.0], [0.0, 0.0, 1e-300]]"),
                       "inertia.about_com_kgm2", "principal moment 1e-300 kg m^2 is below mass * (0.1 mm)^2"),
    "thin_as_a_hair": (_inertia("[[1e-3, 0.0, 0.0], [0.0, 1e-3, 0.0], [0.0, 0.0, 5e-9]]"), "inertia.about_com_kgm2",
                       "principal moment 5e-09 kg m^2 is below mass * (0.1 mm)^2 = 1e-08 kg m^2"),
    "tiny_geometry": (_geometry('shape = "box"\nsize_m = [1e-9, 1e-9, 1e-9]'), "geometry", "is below mass"),
    "inertia_components_1e300": (BASE.replace(INERTIA, "[inertia]\nixx = 1e300\niyy = 1e300\nizz = 1e300\n"),
                                 "inertia", "is above mass"),
    "huge_geometry": (_geometry('shape = "box"\nsize_m = [3.0, 3.0, 3.0]'), "geometry", "is above mass"),
    "mount_5_m_out": (BASE.replace("[mount]\nposition_m = [0.0, 0.0, 0.0]", "[mount]\nposition_m = [0.0, 5.0, 0.0]"),
                      "mount.position_m", "at most 0.3 m"),
    "tcp_far_out": (BASE.replace("[tcp]\nposition_m = [0.0, 0.0, 0.1]", "[tcp]\nposition_m = [0.0, 0.0, 2.5]"),
                    "tcp.position_m", "2.5 m from the sensor origin; at most 1 m"),
}


def _write(tmp_path, text: str, name: str = "bad_tool.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _rotation_z(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _random_rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@pytest.mark.parametrize("name", ["hollow_cylinder", "gripper"])
def test_shipped_tools_load(name):
    """Each shipped tool file loads into a Tool named after its file."""
    tool = load_tool(TOOLS_DIR / f"{name}.toml")
    assert isinstance(tool, Tool)
    assert tool.name == name
    assert tool.source.endswith(f"{name}.toml")
    assert tool.description


def test_cylinder_matches_paper():
    """The hollow cylinder has the paper's mass, COM, TCP, grasp and inertia (1e-8)."""
    tool = load_tool("hollow_cylinder")
    assert tool.mass_kg == 1.075
    np.testing.assert_allclose(tool.inertia_com_kgm2, np.diag([5.2744e-4, 5.2744e-4, 7.6822e-4]), rtol=0, atol=1e-8)
    np.testing.assert_array_equal(tool.mount_rotation, np.eye(3))
    np.testing.assert_array_equal(tool.com_sensor_m, [0.0, 0.0, 0.02])
    np.testing.assert_array_equal(tool.tcp_sensor_position_m, [0.0, 0.0, 0.04])
    np.testing.assert_array_equal(tool.grasp_sensor_position_m, [0.0, 0.0, 0.02])
    np.testing.assert_array_equal(tool.inertia_com_sensor_kgm2, tool.inertia_com_kgm2)


def test_gripper_is_asymmetric_and_rotated():
    """The gripper has products of inertia, an off-axis COM and a mount turned 30 deg about z."""
    tool = load_tool("gripper")
    assert 1.8 <= tool.mass_kg <= 2.2
    assert np.count_nonzero(tool.inertia_com_kgm2 - np.diag(np.diag(tool.inertia_com_kgm2))) == 6
    np.testing.assert_allclose(tool.mount_rotation, _rotation_z(30.0), atol=1e-12)
    assert 0.030 <= np.hypot(*tool.com_sensor_m[:2]) <= 0.050
    assert 0.080 <= tool.com_sensor_m[2] <= 0.100
    assert 0.14 <= np.linalg.norm(tool.tcp_sensor_position_m) <= 0.17


def test_derived_sensor_frame_quantities():
    """Sensor-frame COM is p + R c, inertia rotates as R I R^T with invariant eigenvalues, TCP composes."""
    tool = load_tool("gripper")
    R, p = tool.mount_rotation, tool.mount_position_m
    np.testing.assert_allclose(tool.com_sensor_m, p + R @ tool.com_m, atol=1e-15)
    np.testing.assert_allclose(tool.inertia_com_sensor_kgm2, R @ tool.inertia_com_kgm2 @ R.T, atol=1e-15)
    np.testing.assert_allclose(np.linalg.eigvalsh(tool.inertia_com_sensor_kgm2),
                               np.linalg.eigvalsh(tool.inertia_com_kgm2), rtol=1e-12)
    np.testing.assert_allclose(tool.tcp_sensor_position_m, p + R @ tool.tcp_position_m, atol=1e-15)
    np.testing.assert_allclose(tool.tcp_sensor_rotation, R @ tool.tcp_rotation, atol=1e-15)
    np.testing.assert_allclose(tool.grasp_sensor_position_m, p + R @ tool.grasp_position_m, atol=1e-15)
    np.testing.assert_array_equal(tool.inertia_com_sensor_kgm2, tool.inertia_com_sensor_kgm2.T)


def test_random_mount_rotations():
    """For random mount quaternions, inertia eigenvalues and COM distance from the mount origin are invariant."""
    rng = np.random.default_rng(7)
    base = load_tool("gripper")
    for _ in range(20):
        q = rng.normal(size=4)
        tool = tool_from_dict(_dict_of(base, mount={"position_m": [0.01, -0.02, 0.03],
                                                    "quaternion_wxyz": q.tolist()}), "random")
        R = tool.mount_rotation
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(np.linalg.eigvalsh(tool.inertia_com_sensor_kgm2),
                                   np.linalg.eigvalsh(base.inertia_com_kgm2), rtol=1e-12)
        assert np.linalg.norm(tool.com_sensor_m - tool.mount_position_m) == pytest.approx(
            np.linalg.norm(tool.com_m), rel=1e-12)


def test_quaternion_and_rpy_agree():
    """rpy_deg = [r, p, y] means Rz(y) Ry(p) Rx(r) and equals the matching w-x-y-z quaternion."""
    base = load_tool("gripper")
    half = np.radians(30.0) / 2
    by_quat = tool_from_dict(_dict_of(base, mount={"position_m": [0, 0, 0.01],
                                                   "quaternion_wxyz": [np.cos(half), 0, 0, np.sin(half)]}), "q")
    np.testing.assert_allclose(by_quat.mount_rotation, base.mount_rotation, atol=1e-12)
    rng = np.random.default_rng(3)
    for _ in range(10):
        r, p, y = rng.uniform(-180, 180, 3)
        tool = tool_from_dict(_dict_of(base, mount={"position_m": [0, 0, 0], "rpy_deg": [r, p, y]}), "rpy")
        rx = np.array([[1, 0, 0], [0, np.cos(np.radians(r)), -np.sin(np.radians(r))],
                       [0, np.sin(np.radians(r)), np.cos(np.radians(r))]])
        ry = np.array([[np.cos(np.radians(p)), 0, np.sin(np.radians(p))], [0, 1, 0],
                       [-np.sin(np.radians(p)), 0, np.cos(np.radians(p))]])
        np.testing.assert_allclose(tool.mount_rotation, _rotation_z(y) @ ry @ rx, atol=1e-12)


def test_quaternion_is_normalised():
    """A non-unit quaternion is normalised: [2, 0, 0, 0] is the identity."""
    tool = tool_from_dict(_dict_of(load_tool("gripper"), mount={"position_m": [0, 0, 0],
                                                                "quaternion_wxyz": [2, 0, 0, 0]}), "q")
    np.testing.assert_allclose(tool.mount_rotation, np.eye(3), atol=1e-15)


def test_inertia_components_equal_matrix():
    """ixx..iyz keys give the same tensor as about_com_kgm2 (products default to 0)."""
    base = load_tool("gripper")
    I = base.inertia_com_kgm2
    components = {"ixx": I[0, 0], "iyy": I[1, 1], "izz": I[2, 2], "ixy": I[0, 1], "ixz": I[0, 2], "iyz": I[1, 2]}
    tool = tool_from_dict(_dict_of(base, inertia=components), "components")
    np.testing.assert_array_equal(tool.inertia_com_kgm2, I)
    diag = tool_from_dict(_dict_of(base, inertia={"ixx": 0.006, "iyy": 0.005, "izz": 0.003}), "diag")
    np.testing.assert_array_equal(diag.inertia_com_kgm2, np.diag([0.006, 0.005, 0.003]))


def test_box_and_cylinder_geometry():
    """Solid cylinder and box inertias follow the uniform-body formulas."""
    base = load_tool("gripper")
    data = _dict_of(base)
    del data["inertia"]
    cyl = tool_from_dict({**data, "geometry": {"shape": "cylinder", "radius_m": 0.03, "height_m": 0.1}}, "cyl")
    m = base.mass_kg
    np.testing.assert_allclose(np.diag(cyl.inertia_com_kgm2),
                               [m / 12 * (3 * 0.03**2 + 0.1**2)] * 2 + [m / 2 * 0.03**2], rtol=1e-14)
    box = tool_from_dict({**data, "geometry": {"shape": "box", "size_m": [0.1, 0.2, 0.3]}}, "box")
    np.testing.assert_allclose(np.diag(box.inertia_com_kgm2),
                               m / 12 * np.array([0.04 + 0.09, 0.01 + 0.09, 0.01 + 0.04]), rtol=1e-14)


def test_default_uncertainty():
    """Without [uncertainty]: 5 % of the mass, 2 mm per axis, 10 % of the largest sensor-origin moment."""
    tool = load_tool("gripper")
    data = _dict_of(tool)
    del data["uncertainty"]
    bare = tool_from_dict(data, "bare")
    c = bare.com_sensor_m
    I_origin = bare.inertia_com_sensor_kgm2 + bare.mass_kg * (c @ c * np.eye(3) - np.outer(c, c))
    assert bare.uncertainty.mass_kg == pytest.approx(0.05 * bare.mass_kg)
    np.testing.assert_array_equal(bare.uncertainty.com_m, [0.002] * 3)
    np.testing.assert_allclose(bare.uncertainty.inertia_kgm2, [0.1 * np.max(np.diag(I_origin))] * 6, rtol=1e-12)


def test_frozen_and_read_only():
    """Tool and ParameterUncertainty are frozen and every array, derived ones included, is read-only."""
    tool = load_tool("gripper")
    with pytest.raises(dataclasses.FrozenInstanceError):
        tool.mass_kg = 3.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        tool.uncertainty.mass_kg = 1.0
    arrays = [getattr(tool, f.name) for f in dataclasses.fields(tool) if isinstance(getattr(tool, f.name), np.ndarray)]
    arrays += [tool.uncertainty.com_m, tool.uncertainty.inertia_kgm2]
    assert len(arrays) == 14
    for arr in arrays:
        assert not arr.flags.writeable
        with pytest.raises(ValueError):
            arr[0] = 1.0


def test_constructor_copies_inputs():
    """A Tool built from caller arrays does not alias them."""
    base = load_tool("gripper")
    com = np.array([0.01, 0.02, 0.03])
    tool = dataclasses.replace(base, com_m=com)
    com[0] = 9.0
    assert tool.com_m[0] == 0.01
    np.testing.assert_allclose(tool.com_sensor_m, tool.mount_position_m + tool.mount_rotation @ [0.01, 0.02, 0.03])


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_file_rejected(tmp_path, case):
    """Each bad file raises a ConfigError naming the file, the dotted key and the fault, on one line."""
    text, key, problem = BAD[case]
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_tool(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: ")
    assert info.value.key == key
    if key:
        assert f"{path}: {key}: " in message
    assert problem in message


def test_missing_file_rejected(tmp_path):
    """A missing file raises a ConfigError naming it."""
    path = tmp_path / "nowhere.toml"
    with pytest.raises(ConfigError, match="nowhere.toml: no such file"):
        load_tool(path)


def test_bare_name_resolution():
    """A bare name resolves in TOOLS_DIR; an unknown one lists the available tools."""
    assert load_tool("gripper").source == str(TOOLS_DIR / "gripper.toml")
    with pytest.raises(ConfigError, match="available: .*gripper.*hollow_cylinder"):
        load_tool("no_such_tool")
    # a typo gets the near names first; the zoo's dozens are counted, not listed (the line ran to 1000 characters)
    zoo = sorted(p.stem for p in (TOOLS_DIR / "zoo").glob("*.toml"))
    with pytest.raises(ConfigError) as refused:
        load_tool("hollow_cylindr")
    line = str(refused.value)
    assert "did you mean 'hollow_cylinder'?" in line and f"{len(zoo)} in zoo/" in line and zoo[0] not in line
    with pytest.raises(ConfigError, match=f"did you mean 'zoo/{zoo[0]}'"):
        load_tool(f"zoo/{zoo[0][:-1]}")


def test_with_mass_scaled():
    """with_mass_scaled scales mass and inertia by the factor, keeps COM, frames and uncertainty."""
    tool = load_tool("gripper")
    heavy = with_mass_scaled(tool, 1.2)
    assert heavy.mass_kg == pytest.approx(1.2 * tool.mass_kg)
    np.testing.assert_allclose(heavy.inertia_com_kgm2, 1.2 * tool.inertia_com_kgm2, rtol=1e-15)
    np.testing.assert_allclose(heavy.inertia_com_sensor_kgm2, 1.2 * tool.inertia_com_sensor_kgm2, rtol=1e-12)
    np.testing.assert_array_equal(heavy.com_sensor_m, tool.com_sensor_m)
    np.testing.assert_array_equal(heavy.tcp_sensor_position_m, tool.tcp_sensor_position_m)
    assert heavy.uncertainty is tool.uncertainty
    assert tool.mass_kg == 2.0
    for factor in (0.0, -1.0, float("nan")):
        with pytest.raises(ConfigError, match="mass_scale"):
            with_mass_scaled(tool, factor)


def _dict_of(tool: Tool, **overrides) -> dict:
    """A TOML-like dict for `tool` (matrix inertia, mount turned 30 deg about z), with top-level overrides."""
    data = {
        "format": 1,
        "name": tool.name,
        "mass_kg": tool.mass_kg,
        "com_m": tool.com_m.tolist(),
        "inertia": {"about_com_kgm2": tool.inertia_com_kgm2.tolist()},
        "mount": {"position_m": tool.mount_position_m.tolist(), "rpy_deg": [0.0, 0.0, 30.0]},
        "tcp": {"position_m": tool.tcp_position_m.tolist()},
        "grasp": {"position_m": tool.grasp_position_m.tolist()},
        "uncertainty": {"mass_kg": tool.uncertainty.mass_kg},
    }
    data.update(overrides)
    return data


@pytest.mark.parametrize("mass", [0.01, 7.0])
def test_the_thinnest_tool_a_file_may_hold_builds_and_simulates(tmp_path, mass):
    """At the bound (every principal moment mass * (0.1 mm)^2, the lightest and the heaviest tool) the tool loads,
    Pinocchio builds its model and MuJoCo steps it without a warning."""
    import warnings

    from wtp.cell.sim import Cell, SimParams
    from wtp.model.robot import Kinematics
    from wtp.model.tool import GYRATION_MIN_M

    moment = 1.0000001 * mass * GYRATION_MIN_M ** 2
    text = BASE.replace("mass_kg = 1.0", f"mass_kg = {mass!r}").replace(
        INERTIA, f"[inertia]\nabout_com_kgm2 = [[{moment!r}, 0.0, 0.0], [0.0, {moment!r}, 0.0], [0.0, 0.0, {moment!r}]]\n")
    tool = load_tool(_write(tmp_path, text, "thin.toml"))
    Kinematics(tool)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cell = Cell(tool, SimParams())
        for _ in range(20):
            cell.step()
    assert np.all(np.isfinite(cell.q_measured))
