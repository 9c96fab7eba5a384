"""The tool zoo (tools/zoo/): every tool loads, and together they span what issue 12 asks."""

import numpy as np
import pytest

from wtp.control.safety import SafetyParams
from wtp.model.robot import Kinematics
from wtp.model.tool import load_tool
from wtp.paths import TOOLS_DIR

ZOO = sorted(p.stem for p in (TOOLS_DIR / "zoo").glob("*.toml"))


def _inertia_about_sensor(tool):
    c = tool.com_sensor_m
    return tool.inertia_com_sensor_kgm2 + tool.mass_kg * (c @ c * np.eye(3) - np.outer(c, c))


def test_zoo_spans_masses_reaches_and_shapes():
    """At least eight tools: 0.2-7 kg, centre of mass 0-150 mm from the sensor on and off axis,
    a long bar, turned mounts."""
    tools = [load_tool(f"zoo/{name}") for name in ZOO]
    assert len(tools) >= 8
    masses = np.array([t.mass_kg for t in tools])
    reach = np.array([np.linalg.norm(t.com_sensor_m) for t in tools])
    off_axis = np.array([np.hypot(*t.com_sensor_m[:2]) for t in tools])
    assert masses.min() <= 0.25 and masses.max() == pytest.approx(7.0) and np.all(masses <= 7.0)
    assert reach.min() <= 0.010 and 0.145 <= reach.max() <= 0.1505
    assert np.sum(off_axis < 1e-3) >= 3 and np.sum(off_axis >= 0.04) >= 3
    lengths = np.array([np.linalg.norm(t.tcp_sensor_position_m) for t in tools])
    assert lengths.max() >= 0.6, "a long bar (a 0.6 m torch) is missing"
    turned = [t.name for t in tools if not np.allclose(t.mount_rotation, np.eye(3))]
    assert len(turned) >= len(tools) - 1
    assert any(abs(t.mount_rotation[2, 2]) < 0.9 for t in tools), "no mount tilted off the sensor axis"
    products = [t.name for t in tools if np.max(np.abs(_inertia_about_sensor(t) - np.diag(np.diag(_inertia_about_sensor(t))))) > 1e-4]
    assert len(products) >= 3, "too few tools with a full inertia tensor"


@pytest.mark.parametrize("name", ZOO)
def test_zoo_tool_is_described_realistically(name):
    """Each tool: its file's name, a one-line description, CAD-like uncertainty bounds, a grasp on
    the tool, and its TCP above the table at the home keyframe."""
    tool = load_tool(f"zoo/{name}")
    assert tool.name == name
    assert tool.description and "\n" not in tool.description and len(tool.description) <= 160
    u = tool.uncertainty
    assert 0.02 * tool.mass_kg <= u.mass_kg <= 0.10 * tool.mass_kg
    assert np.all(u.com_m >= 0.0005) and np.all(u.com_m <= 0.005)
    diag = np.diag(_inertia_about_sensor(tool))
    bound_diag = u.inertia_kgm2[[0, 3, 5]]
    assert np.all(bound_diag >= 0.02 * diag) and np.all(bound_diag <= 0.2 * np.max(diag))
    assert np.linalg.norm(tool.grasp_sensor_position_m - tool.com_sensor_m) <= 0.25
    kinematics = Kinematics(tool)
    _, p_tcp = kinematics.frame_pose(kinematics.home, "tcp")
    assert p_tcp[2] >= SafetyParams().workspace_min_m[2] + 0.03
    torques = np.abs(kinematics.gravity_torques(kinematics.home))
    assert np.all(torques <= 0.8 * kinematics.limits.torque), "the arm cannot hold this tool at home"


def test_zoo_names_resolve_and_unknown_lists_them():
    """`zoo/NAME` resolves under tools/; a wrong name lists the zoo's names too."""
    assert load_tool("zoo/spindle").source == str(TOOLS_DIR / "zoo" / "spindle.toml")
    from wtp.errors import ConfigError
    with pytest.raises(ConfigError, match="zoo/spindle"):
        load_tool("zoo/no_such_tool")
    with pytest.raises(ConfigError):
        load_tool("../tools/gripper")
