"""The generated URDF: Pinocchio loads it, and its kinematics and dynamics are the MJCF model's."""

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from typer.testing import CliRunner

from wtp.cli.app import app
from wtp.model.robot import JointLimits, compile_cell
from wtp.names import FRAME_NAMES, JOINT_NAMES, TF_FRAMES
from wtp.model.tool import ParameterUncertainty, Tool, load_tool
from wtp.model.urdf import ROOT_LINK, cell_urdf, rpy_from_matrix

TOLERANCE = 1e-9


def _rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _random_tool(rng, index: int) -> Tool:
    """A rigid body of up to 7 kg with an off-axis centre of mass, a full inertia tensor and turned frames."""
    mass = rng.uniform(0.2, 7.0)
    size = rng.uniform(0.03, 0.3, 3)
    R_principal = _rotation(rng)
    inertia = R_principal @ np.diag(mass / 12 * (size @ size - size**2)) @ R_principal.T
    mount_R = _rotation(rng)
    if index == 0:  # a mount at URDF's gimbal lock (pitch 90 deg)
        mount_R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    return Tool(name=f"random{index}", source="random", mass_kg=mass, com_m=rng.uniform(-0.08, 0.08, 3) + [0, 0, 0.1],
                inertia_com_kgm2=inertia, mount_position_m=rng.uniform(-0.02, 0.02, 3), mount_rotation=mount_R,
                tcp_position_m=rng.uniform(-0.1, 0.1, 3) + [0, 0, 0.2], tcp_rotation=_rotation(rng),
                grasp_position_m=rng.uniform(-0.05, 0.05, 3) + [0, 0, 0.1],
                uncertainty=ParameterUncertainty(0.0, np.zeros(3), np.zeros(6)))


def _tools():
    rng = np.random.default_rng(2024)
    return [None, load_tool("hollow_cylinder"), load_tool("gripper"), *(_random_tool(rng, i) for i in range(4))]


def _mass_matrix(model, data, q):
    M = pin.crba(model, data, q)
    return np.triu(M) + np.triu(M, 1).T


@pytest.mark.parametrize("tool", _tools(), ids=lambda t: "bare" if t is None else t.name)
def test_urdf_matches_mjcf_model(tool):
    """Pinocchio's model of the URDF: every body and frame pose, the rigid-body mass matrix (MuJoCo's minus the
    armature URDF cannot hold) and the gravity torques equal MuJoCo's at random configurations, within 1e-9."""
    mj_model = compile_cell(tool)
    urdf_model = pin.buildModelFromXML(cell_urdf(tool, mj_model))
    assert [urdf_model.names[i] for i in range(1, urdf_model.njoints)] == list(JOINT_NAMES)
    data, mj_data = urdf_model.createData(), mujoco.MjData(mj_model)
    limits = JointLimits.from_model(mj_model)
    np.testing.assert_array_equal(urdf_model.lowerPositionLimit, limits.position_lower)
    np.testing.assert_array_equal(urdf_model.upperPositionLimit, limits.position_upper)
    np.testing.assert_array_equal(urdf_model.velocityLimit, limits.velocity)
    np.testing.assert_array_equal(urdf_model.effortLimit, limits.torque)
    M_mujoco = np.zeros((mj_model.nv, mj_model.nv))
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.uniform(limits.position_lower, limits.position_upper)
        mj_data.qpos[:] = q
        mj_data.qvel[:] = 0.0
        mujoco.mj_forward(mj_model, mj_data)
        pin.framesForwardKinematics(urdf_model, data, q)
        poses = [(name, mj_data.xpos[i], mj_data.xmat[i]) for i, name in
                 ((i, mj_model.body(i).name) for i in range(1, mj_model.nbody))]
        poses += [(name, mj_data.site(name).xpos, mj_data.site(name).xmat) for name in FRAME_NAMES]
        for name, p, R in poses:
            placement = data.oMf[urdf_model.getFrameId(name)]
            np.testing.assert_allclose(placement.translation, p, rtol=0, atol=TOLERANCE, err_msg=name)
            np.testing.assert_allclose(placement.rotation, R.reshape(3, 3), rtol=0, atol=TOLERANCE, err_msg=name)
        mujoco.mj_fullM(mj_model, mj_data, M_mujoco)
        np.testing.assert_allclose(_mass_matrix(urdf_model, data, q), M_mujoco - np.diag(mj_model.dof_armature),
                                   rtol=0, atol=TOLERANCE)
        np.testing.assert_allclose(pin.computeGeneralizedGravity(urdf_model, data, q), mj_data.qfrc_bias,
                                   rtol=0, atol=TOLERANCE)


def test_link_names_cover_the_tf_frames_under_world():
    """The /tf child frames of the recordings are links of the URDF, all below its root `world`."""
    root = ET.fromstring(cell_urdf(load_tool("gripper")))
    links = {link.get("name") for link in root.iter("link")}
    assert set(TF_FRAMES) | {"flange", "ft_sensor", "tcp", ROOT_LINK} <= links
    parents = {joint.find("child").get("link"): joint.find("parent").get("link") for joint in root.iter("joint")}
    for frame in TF_FRAMES:
        chain = [frame]
        while chain[-1] in parents:
            chain.append(parents[chain[-1]])
        assert chain[-1] == ROOT_LINK, chain
    for name in ("flange", "ft_sensor", "tcp"):
        joint = next(j for j in root.iter("joint") if j.find("child").get("link") == name)
        assert joint.get("type") == "fixed"
    assert root.find("link[@name='world']/visual") is not None  # the table
    assert len(root.findall("link[@name='tool']/collision")) >= 1


def test_rpy_round_trip_on_random_rotations():
    """rpy_from_matrix inverts URDF's R = Rz(yaw) Ry(pitch) Rx(roll), gimbal lock included."""
    rng = np.random.default_rng(3)
    rotations = [_rotation(rng) for _ in range(200)]
    rotations += [pin.rpy.rpyToMatrix(r, s * np.pi / 2, y) for r, s, y in rng.uniform(-3, 3, (20, 3)) * [1, 0, 1] + [0, 1, 0]]
    rotations += [pin.rpy.rpyToMatrix(r, -np.pi / 2, y) for r, y in rng.uniform(-3, 3, (20, 2))]
    for R in rotations:
        np.testing.assert_allclose(pin.rpy.rpyToMatrix(*rpy_from_matrix(R)), R, rtol=0, atol=1e-12)


def test_cli_writes_the_file_and_refuses_bad_input(tmp_path):
    """`wtp urdf --out FILE` writes a loadable URDF; an unknown tool or a folder as --out: one line, exit 2."""
    runner = CliRunner()
    out = tmp_path / "sub" / "cell.urdf"
    result = runner.invoke(app, ["urdf", "--tool", "gripper", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert pin.buildModelFromUrdf(str(out)).nq == 7
    for args in (["--tool", "no_such_tool", "--out", str(tmp_path / "x.urdf")], ["--out", str(tmp_path)]):
        result = runner.invoke(app, ["urdf", *args])
        assert result.exit_code == 2
        assert len(result.output.strip().splitlines()) == 1, result.output
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["cell.urdf", "sub"]
