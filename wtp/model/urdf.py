"""A URDF of the cell, generated from the same compiled MuJoCo model as the simulation and the controller.

`cell_urdf(tool)` walks the compiled MJCF (`wtp.model.robot.compile_cell`) body by body, like
`pinocchio_from_mujoco`, so the URDF cannot drift from the model wtp simulates:

- every MuJoCo body becomes a link of the same name (`base`, `link1`..`link7`, the sensor's body
  `ft_sensor_body`, the `tool`), under a root link `world`; a hinge becomes a revolute joint
  (`joint1`..`joint7`, axis, position limits, the torque limit as `effort`, the velocity limit), a
  body without a joint a fixed joint;
- every frame of `FRAME_NAMES` (`flange`, `ft_sensor`, `tcp`, `grasp`, `tool_com`), a MuJoCo site,
  becomes a massless link on a fixed joint, so the link names include the recordings' /tf frames
  (`link1`..`link7`, `ft_sensor`, `tcp`, children of `world`);
- inertials: mass, centre of mass and the full inertia tensor in the body's axes;
- visual and collision elements from the body's geoms: boxes, cylinders and spheres as they are;
  a capsule (which URDF lacks) as a cylinder and two end spheres; planes (the floor) left out.

What URDF cannot hold is said in a comment at the top of the file: MuJoCo's rotor armature
(add it to the diagonal of the joint-space mass matrix) and the acceleration and jerk limits.
Numbers are written with `repr` (shortest exact round trip), angles in rad, lengths in m.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np

from wtp.files import write_text_atomic
from wtp.model.robot import JointLimits, compile_cell
from wtp.names import FRAME_NAMES, JOINT_NAMES
from wtp.model.tool import Tool

__all__ = ["ROOT_LINK", "cell_urdf", "write_cell_urdf"]

ROOT_LINK = "world"


def _number(x: float) -> str:
    return repr(float(x)) if x != 0 else "0"


def _numbers(values) -> str:
    return " ".join(_number(v) for v in values)


def _matrix(quat_wxyz) -> np.ndarray:
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat_wxyz, dtype=float))
    return R.reshape(3, 3)


def rpy_from_matrix(R: np.ndarray) -> np.ndarray:
    """URDF roll, pitch, yaw [rad] of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    if np.hypot(R[0, 0], R[1, 0]) < 1e-12:  # gimbal lock: put the whole turn in yaw
        return np.array([0.0, pitch, np.arctan2(-R[0, 1], R[1, 1])])
    return np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])


def _origin(parent: ET.Element, pos, R: np.ndarray | None = None) -> None:
    attributes = {"xyz": _numbers(pos)}
    attributes["rpy"] = _numbers(rpy_from_matrix(R) if R is not None else np.zeros(3))
    ET.SubElement(parent, "origin", attributes)


def _geom_shapes(model: mujoco.MjModel, g: int) -> list[tuple[np.ndarray, np.ndarray, str, dict]]:
    """(pos, R, URDF shape tag, attributes) in the body's frame for geom g; [] for what URDF cannot draw."""
    kind = mujoco.mjtGeom(int(model.geom_type[g]))
    size = model.geom_size[g]
    pos, R = model.geom_pos[g].copy(), _matrix(model.geom_quat[g])
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return [(pos, R, "box", {"size": _numbers(2 * size)})]
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return [(pos, R, "sphere", {"radius": _number(size[0])})]
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return [(pos, R, "cylinder", {"radius": _number(size[0]), "length": _number(2 * size[1])})]
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        radius, half = size[0], size[1]
        ends = [(pos + sign * half * R[:, 2], R, "sphere", {"radius": _number(radius)}) for sign in (-1, 1)]
        return [(pos, R, "cylinder", {"radius": _number(radius), "length": _number(2 * half)}), *ends]
    return []


def _geom_rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    material = model.geom_matid[g]
    return model.mat_rgba[material] if material >= 0 else model.geom_rgba[g]


def _add_geoms(link: ET.Element, model: mujoco.MjModel, body_id: int, skipped: list[str]) -> None:
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != body_id:
            continue
        name = model.geom(g).name or f"geom{g}"
        shapes = _geom_shapes(model, g)
        if not shapes:
            skipped.append(f"{name} ({mujoco.mjtGeom(model.geom_type[g]).name.removeprefix('mjGEOM_').lower()})")
        rgba = " ".join(f"{c:.4g}" for c in _geom_rgba(model, g))  # float32 in MuJoCo
        for part, (pos, R, tag, attributes) in enumerate(shapes):
            for element in ("visual", "collision"):
                node = ET.SubElement(link, element, {"name": f"{name}_{part}" if len(shapes) > 1 else name})
                _origin(node, pos, R)
                ET.SubElement(ET.SubElement(node, "geometry"), tag, attributes)
                if element == "visual":
                    material = ET.SubElement(node, "material", {"name": "rgba " + rgba})
                    ET.SubElement(material, "color", {"rgba": rgba})


def _add_inertial(link: ET.Element, model: mujoco.MjModel, body_id: int) -> None:
    mass = float(model.body_mass[body_id])
    if mass <= 0:
        return
    R = _matrix(model.body_iquat[body_id])
    I = R @ np.diag(model.body_inertia[body_id]) @ R.T  # about the centre of mass, body axes
    inertial = ET.SubElement(link, "inertial")
    _origin(inertial, model.body_ipos[body_id])
    ET.SubElement(inertial, "mass", {"value": _number(mass)})
    ET.SubElement(inertial, "inertia", {"ixx": _number(I[0, 0]), "ixy": _number(I[0, 1]), "ixz": _number(I[0, 2]),
                                        "iyy": _number(I[1, 1]), "iyz": _number(I[1, 2]), "izz": _number(I[2, 2])})


def _joint(robot: ET.Element, name: str, kind: str, parent: str, child: str, pos, R) -> ET.Element:
    joint = ET.SubElement(robot, "joint", {"name": name, "type": kind})
    _origin(joint, pos, R)
    ET.SubElement(joint, "parent", {"link": parent})
    ET.SubElement(joint, "child", {"link": child})
    return joint


def cell_urdf(tool: Tool | None, model: mujoco.MjModel | None = None) -> str:
    """The URDF text of arm + sensor + tool (None: the bare sensor face), from the compiled MJCF."""
    model = compile_cell(tool) if model is None else model
    limits = JointLimits.from_model(model)
    robot = ET.Element("robot", {"name": "lwr4plus" + (f"_{tool.name}" if tool is not None else "")})
    skipped: list[str] = []
    world = ET.SubElement(robot, "link", {"name": ROOT_LINK})
    _add_geoms(world, model, 0, skipped)
    names = {0: ROOT_LINK}
    for body_id in range(1, model.nbody):
        name = model.body(body_id).name
        if name in names.values() or name in FRAME_NAMES:
            raise ValueError(f"body {name!r}: its name is taken by another link of the URDF")
        names[body_id] = name
        link = ET.SubElement(robot, "link", {"name": name})
        _add_inertial(link, model, body_id)
        _add_geoms(link, model, body_id, skipped)
        parent = names[int(model.body_parentid[body_id])]
        pos, R = model.body_pos[body_id], _matrix(model.body_quat[body_id])
        n_joints = int(model.body_jntnum[body_id])
        if n_joints == 0:
            _joint(robot, f"{parent}_to_{name}", "fixed", parent, name, pos, R)
            continue
        j = int(model.body_jntadr[body_id])
        if n_joints != 1 or model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE or np.any(model.jnt_pos[j]):
            raise ValueError(f"body {name}: only one hinge at the body origin is supported")
        joint_name = model.joint(j).name
        joint = _joint(robot, joint_name, "revolute", parent, name, pos, R)
        ET.SubElement(joint, "axis", {"xyz": _numbers(model.jnt_axis[j])})
        i = JOINT_NAMES.index(joint_name)
        ET.SubElement(joint, "limit", {"lower": _number(limits.position_lower[i]),
                                       "upper": _number(limits.position_upper[i]),
                                       "effort": _number(limits.torque[i]), "velocity": _number(limits.velocity[i])})
    for frame in FRAME_NAMES:
        site = model.site(frame)
        ET.SubElement(robot, "link", {"name": frame})
        _joint(robot, f"{frame}_frame", "fixed", names[int(site.bodyid[0])], frame, site.pos, _matrix(site.quat))
    ET.indent(robot)
    armature = [float(model.dof_armature[model.joint(n).dofadr[0]]) for n in JOINT_NAMES]
    notes = [
        "Generated by `wtp urdf` from the compiled MuJoCo model of wtp (robots/lwr4plus + the tool file"
        + (f" {tool.source}" if tool is not None else ": none, the sensor face bare") + ").",
        "Units: m, kg, kg m^2, rad, N m, rad/s. Link names are the MuJoCo bodies and frames, so that",
        "link1..link7, ft_sensor and tcp match the /tf frames of wtp's recordings.",
        f"Not expressible in URDF: rotor armature [kg m^2] per joint {_numbers(armature)} (add it to the",
        "diagonal of the joint-space mass matrix, as MuJoCo does); acceleration limits [rad/s^2] "
        f"{_numbers(limits.acceleration)}; jerk limits [rad/s^3] {_numbers(limits.jerk)}.",
    ]
    if skipped:
        notes.append("Left out (no URDF primitive): " + ", ".join(skipped) + ".")
    comment = "\n".join("  " + line for line in notes).replace("--", "- -")  # "--" may not appear in a comment
    return f'<?xml version="1.0"?>\n<!--\n{comment}\n-->\n' + ET.tostring(robot, encoding="unicode") + "\n"


def write_cell_urdf(path: Path, tool: Tool | None) -> None:
    """Write the URDF to path atomically (the folder must exist)."""
    write_text_atomic(path, cell_urdf(tool))
