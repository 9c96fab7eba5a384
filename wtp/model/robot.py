"""The robot model: the LWR 4+ MJCF with sensor and tool, its limits, and the same model in Pinocchio.

One source: `robots/lwr4plus/lwr4plus.xml`. MuJoCo compiles it (with the tool attached at run
time from its TOML), and the Pinocchio model is built from that compiled MuJoCo model, body by
body, so that kinematics and dynamics cannot drift apart. Quaternions here are MuJoCo's w-x-y-z.

Frames (all also MuJoCo sites): `flange` (the LWR's mounting flange), `ft_sensor` (the sensor's
measuring frame, on its tool-side face, axes parallel to the flange), `tcp`, `grasp`, `tool_com`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Sequence

import mujoco
import numpy as np
import pinocchio as pin

from wtp.config import frozen_array
from wtp.jit import prepare, quaternion_xyzw
from wtp.names import FRAME_NAMES, JOINT_NAMES
from wtp.paths import LWR_DIR
from wtp.model.tool import Tool

SCENE_XML = LWR_DIR / "scene.xml"
TOOL_BODY = "tool"
FT_MEASURE_SITE = "ft_measure"  # on the tool body, at the ft_sensor frame: MuJoCo's force sensor site


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits of joint1..joint7: [rad], [rad/s], [rad/s^2], [rad/s^3], [N m]."""

    position_lower: np.ndarray
    position_upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    torque: np.ndarray

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> JointLimits:
        """Read the limits from the compiled MJCF (ranges, actuator force ranges, custom numerics)."""
        joint_ids = [model.joint(name).id for name in JOINT_NAMES]

        def numeric(name: str) -> np.ndarray:
            return model.numeric(name).data.copy()

        return cls(
            position_lower=frozen_array(model.jnt_range[joint_ids, 0]),
            position_upper=frozen_array(model.jnt_range[joint_ids, 1]),
            velocity=frozen_array(numeric("velocity_limit")),
            acceleration=frozen_array(numeric("acceleration_limit")),
            jerk=frozen_array(numeric("jerk_limit")),
            torque=frozen_array(model.jnt_actfrcrange[joint_ids, 1]),
        )


def cell_spec(tool: Tool | None) -> mujoco.MjSpec:
    """The scene with the tool rigidly attached at `ft_sensor` and the wrist sensors added.

    The tool body's frame is the ft_sensor frame, so its mass, centre of mass and inertia are
    written in sensor coordinates exactly as the tool file gives them (after its mount transform).
    MuJoCo sensors, in this order in `sensordata`: force, torque (that the sensor body exerts on the
    tool, at and in ft_sensor), accelerometer, gyro (ft_sensor axes), frameangacc (world axes).
    """
    spec = mujoco.MjSpec.from_file(str(SCENE_XML))
    sensor_site = spec.site("ft_sensor")
    body = spec.body("ft_sensor_body").add_body(name=TOOL_BODY, pos=sensor_site.pos, quat=sensor_site.quat)
    body.add_site(name=FT_MEASURE_SITE, size=[0.003, 0, 0], group=4)
    if tool is None:
        # A negligible placeholder so that the sensors exist and the model compiles without a tool.
        body.mass = 1e-9
        body.ipos = [0, 0, 0]
        body.fullinertia = [1e-12, 1e-12, 1e-12, 0, 0, 0]
        body.explicitinertial = True
        for name in ("tcp", "grasp", "tool_com"):
            body.add_site(name=name, size=[0.004, 0, 0], group=3)
    else:
        I = tool.inertia_com_sensor_kgm2
        body.mass = tool.mass_kg
        body.ipos = tool.com_sensor_m
        body.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
        body.explicitinertial = True
        tcp_quat = np.zeros(4)
        mujoco.mju_mat2Quat(tcp_quat, np.ascontiguousarray(tool.tcp_sensor_rotation).ravel())
        body.add_site(name="tcp", pos=tool.tcp_sensor_position_m, quat=tcp_quat, size=[0.004, 0, 0], group=3)
        body.add_site(name="grasp", pos=tool.grasp_sensor_position_m, size=[0.004, 0, 0], group=3)
        body.add_site(name="tool_com", pos=tool.com_sensor_m, size=[0.004, 0, 0], group=3)
        _add_tool_visuals(body, tool)
    _add_brakes(spec)
    for sensor_type in (mujoco.mjtSensor.mjSENS_FORCE, mujoco.mjtSensor.mjSENS_TORQUE,
                        mujoco.mjtSensor.mjSENS_ACCELEROMETER, mujoco.mjtSensor.mjSENS_GYRO,
                        mujoco.mjtSensor.mjSENS_FRAMEANGACC):
        spec.add_sensor(type=sensor_type, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=FT_MEASURE_SITE)
    return spec


BRAKE_PREFIX = "brake_"
"""The holding brakes: one joint equality per joint, named BRAKE_PREFIX + joint name, inactive until
`wtp.cell.sim.Cell.brake` fixes each joint where it is (inactive, they change nothing in the physics)."""


def _add_brakes(spec: mujoco.MjSpec) -> None:
    """The holding brakes, stiff (solref 2 ms, the shortest two 1 ms physics steps allow): 300 N and 50 N m at
    the tool move a braked arm by less than 0.01 deg."""
    for name in JOINT_NAMES:
        spec.add_equality(name=BRAKE_PREFIX + name, type=mujoco.mjtEq.mjEQ_JOINT, objtype=mujoco.mjtObj.mjOBJ_JOINT,
                          name1=name, active=False, solref=[0.002, 1.0], solimp=[0.99, 0.999, 0.001, 0.5, 2.0])


def _add_tool_visuals(body: mujoco.MjsBody, tool: Tool) -> None:
    """A rod from the sensor face to the TCP and a sphere at the centre of mass (no contacts)."""
    rgba = [0.55, 0.57, 0.6, 1]
    common = dict(contype=0, conaffinity=0, group=2, rgba=rgba)
    tcp = np.asarray(tool.tcp_sensor_position_m)
    if np.linalg.norm(tcp) > 1e-3:
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, *tcp], size=[0.012, 0, 0], **common)
    radius = float(np.clip((tool.mass_kg / 7850 * 3 / (4 * np.pi)) ** (1 / 3), 0.015, 0.05))
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=tool.com_sensor_m, size=[radius, 0, 0], **common)


def compile_cell(tool: Tool | None) -> mujoco.MjModel:
    """The compiled MuJoCo model of robot + sensor + tool."""
    return cell_spec(tool).compile()


def home_configuration(model: mujoco.MjModel) -> np.ndarray:
    """The `home` keyframe's joint positions [rad]."""
    return model.key("home").qpos[: len(JOINT_NAMES)].copy()


def _se3(pos, quat_wxyz) -> pin.SE3:
    w, x, y, z = quat_wxyz
    return pin.SE3(pin.Quaternion(w, x, y, z).normalized().matrix(), np.asarray(pos, dtype=float))


def pinocchio_from_mujoco(mj_model: mujoco.MjModel) -> pin.Model:
    """The same kinematic tree and inertias in Pinocchio, read from a compiled MuJoCo model.

    Every hinge becomes a revolute joint about its axis; bodies without a joint are fused into
    their parent joint's body; every site becomes an operational frame of the same name.
    Joint armature is copied, so that inverse dynamics matches MuJoCo's.
    """
    model = pin.Model()
    model.name = "lwr4plus"
    # For each MuJoCo body: (Pinocchio joint it moves with, its placement in that joint's frame).
    attach: dict[int, tuple[int, pin.SE3]] = {0: (0, pin.SE3.Identity())}
    for body_id in range(1, mj_model.nbody):
        parent_joint, parent_placement = attach[int(mj_model.body_parentid[body_id])]
        placement = parent_placement * _se3(mj_model.body_pos[body_id], mj_model.body_quat[body_id])
        n_joints = int(mj_model.body_jntnum[body_id])
        if n_joints == 0:
            joint_id = parent_joint
        else:
            j = int(mj_model.body_jntadr[body_id])
            if n_joints != 1 or mj_model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE or np.any(mj_model.jnt_pos[j]):
                raise ValueError(f"body {mj_model.body(body_id).name}: only one hinge at the body origin is supported")
            joint_id = model.addJoint(
                parent_joint, pin.JointModelRevoluteUnaligned(mj_model.jnt_axis[j].copy()), placement,
                mj_model.joint(j).name,
                np.full(1, 1e3), np.full(1, 1e3),  # effort and velocity: wtp keeps its limits in JointLimits
                mj_model.jnt_range[j, :1].copy(), mj_model.jnt_range[j, 1:].copy(),
            )
            model.armature[model.joints[joint_id].idx_v] = mj_model.dof_armature[mj_model.jnt_dofadr[j]]
            placement = pin.SE3.Identity()
        attach[body_id] = (joint_id, placement)
        inertia_frame = _se3(mj_model.body_ipos[body_id], mj_model.body_iquat[body_id])
        R = inertia_frame.rotation
        inertia = pin.Inertia(float(mj_model.body_mass[body_id]), inertia_frame.translation.copy(),
                              R @ np.diag(mj_model.body_inertia[body_id]) @ R.T)
        model.appendBodyToJoint(joint_id, inertia, placement)
        model.addFrame(pin.Frame(mj_model.body(body_id).name, joint_id, placement, pin.FrameType.BODY))
    for site_id in range(mj_model.nsite):
        joint_id, body_placement = attach[int(mj_model.site_bodyid[site_id])]
        placement = body_placement * _se3(mj_model.site_pos[site_id], mj_model.site_quat[site_id])
        model.addFrame(pin.Frame(mj_model.site(site_id).name, joint_id, placement, pin.FrameType.OP_FRAME))
    model.gravity = pin.Motion(np.concatenate([mj_model.opt.gravity, np.zeros(3)]))
    return model


class Kinematics:
    """Pinocchio kinematics of the cell: forward kinematics, frame Jacobians, gravity torques.

    Built for the tool the controller believes in (the tool file), which is what a real controller
    knows. Frame poses are copied out, since Pinocchio's `oMf` entries alias internal memory.
    """

    def __init__(self, tool: Tool | None):
        self.mj_model = compile_cell(tool)
        self.model = pinocchio_from_mujoco(self.mj_model)
        self.data = self.model.createData()
        self.limits = JointLimits.from_model(self.mj_model)
        self.home = home_configuration(self.mj_model)
        self.frame_ids = {name: self.model.getFrameId(name) for name in FRAME_NAMES}

    @cached_property
    def nq(self) -> int:
        return self.model.nq

    def update(self, q: np.ndarray) -> None:
        """Forward kinematics of every frame at q [rad]; poses are then read with `pose`."""
        pin.framesForwardKinematics(self.model, self.data, q)

    def pose(self, frame: str) -> tuple[np.ndarray, np.ndarray]:
        """(R_world_frame (3,3), p_world_frame (3,) [m]) of a frame after `update`, as copies."""
        oMf = self.data.oMf[self.frame_ids[frame]]
        return oMf.rotation.copy(), oMf.translation.copy()

    def fill_poses(self, frame_ids: Sequence[int], out: np.ndarray) -> np.ndarray:
        """out[row] = (x, y, z, qx, qy, qz, qw) of each frame after `update` [m]; returns out (rows, 7)."""
        for row, frame_id in enumerate(frame_ids):
            placement = self.data.oMf[frame_id]
            out[row, :3] = placement.translation
            quaternion_xyzw(placement.rotation, out[row, 3:])
        return out

    def prepare_fill_poses(self, out: np.ndarray) -> None:
        """Load the kernel of `fill_poses` for `out` now, not at its first call (wtp.jit.prepare)."""
        prepare(quaternion_xyzw, self.data.oMf[0].rotation, out[0, 3:])

    def frame_pose(self, q: np.ndarray, frame: str) -> tuple[np.ndarray, np.ndarray]:
        """`update(q)` then `pose(frame)`."""
        self.update(q)
        return self.pose(frame)

    def frame_position(self, q: np.ndarray, frame: str) -> np.ndarray:
        """p_world_frame (3,) [m] at q, a copy: the numbers of `frame_pose`, in a third of its time (the joints'
        kinematics and this one frame's; the other frames' poses are left as they were)."""
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.frame_ids[frame]).translation.copy()

    def jacobian(self, q: np.ndarray, frame: str, world_aligned: bool = True) -> np.ndarray:
        """6x7 frame Jacobian [linear; angular]: world-aligned axes at the frame origin, or local axes."""
        ref = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED if world_aligned else pin.ReferenceFrame.LOCAL
        return pin.computeFrameJacobian(self.model, self.data, q, self.frame_ids[frame], ref)

    def reach_bounds_m(self, frame: str) -> np.ndarray:
        """(nq,) for each joint, an upper bound of its distance to `frame`'s origin in any configuration [m]: the
        fixed distances along the chain from the joint's origin (on its axis) to the next joints' and to the frame's.
        A joint turning by dq moves the frame's origin by at most bound * |dq|, so that for any q, q':
        |p(q') - p(q)| <= sum_j bound_j |q'_j - q_j|. 0 for a joint that does not move the frame."""
        model = self.model
        placed = model.frames[self.frame_ids[frame]]
        bounds, reach, joint = np.zeros(model.nq), float(np.linalg.norm(placed.placement.translation)), placed.parentJoint
        while joint > 0:
            bounds[model.joints[joint].idx_q] = reach
            reach += float(np.linalg.norm(model.jointPlacements[joint].translation))
            joint = model.parents[joint]
        return bounds

    def gravity_torques(self, q: np.ndarray) -> np.ndarray:
        """Joint torques [N m] that hold the arm with its sensor and tool against gravity at q."""
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()
