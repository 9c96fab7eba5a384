"""The /scene channel: the cell in 3D as `foxglove.SceneUpdate` messages, drawn from the MuJoCo model's own geoms.

`robot_entities(model)` turns every visible geom (groups 0-2) of the compiled cell into Foxglove
primitives, grouped in one entity per frame they ride on and frame-locked to it, so the
recordings' /tf moves them: the arm's links (frames `link1`..`link7`), the sensor (`ft_sensor`),
the tool (`tcp`), the base and the table (`world`): a geom rides on its body's frame if that is a
/tf frame, else on a /tf frame of the same body, else on one moved by the same joint. Boxes, spheres
and cylinders are drawn as they are, a capsule as a cylinder and two spheres; the floor plane is
left out (Foxglove draws its own grid).

`program_entities(path, poses)` draws what was taught, in `world`: the TCP path as a line strip
(entity `program/path`), the stops (`program/stops`: red spheres of 30 mm) and the vias
(`program/vias`: blue spheres of 15 mm), each with a text label "P<index> stop|via [label]".

A SceneUpdate written with `scene_update(entities, time_ns)` holds its entities until replaced
(lifetime 0 = forever). Quaternions are x-y-z-w (Foxglove's), lengths in m. The JSON Schema
written into the files is Foxglove's published one (`SCENE_UPDATE_SCHEMA`, from
@foxglove/schemas 2.1.0).
"""

from __future__ import annotations

import mujoco
import numpy as np

from wtp.jit import quaternion_xyzw
from wtp.names import TF_FRAMES
from wtp.recording.channels import SCENE_UPDATE_SCHEMA

__all__ = ["SCENE_TOPIC", "SCENE_UPDATE_SCHEMA", "cell_scene", "program_entities", "program_scene", "robot_entities",
           "scene_update"]

SCENE_TOPIC = "/scene"
WORLD = "world"
VISIBLE_GROUPS = (0, 1, 2)
PATH_POINTS_MAX = 2000
"""The path line keeps at most this many points (evenly decimated, the last one kept)."""
STOP_COLOR, VIA_COLOR, PATH_COLOR, TEXT_COLOR = (0.85, 0.1, 0.1, 1.0), (0.1, 0.35, 0.9, 1.0), (0.1, 0.7, 0.3, 1.0), \
    (1.0, 1.0, 1.0, 1.0)


def _time(time_ns: int) -> dict:
    return {"sec": int(time_ns) // 1_000_000_000, "nsec": int(time_ns) % 1_000_000_000}


def _pose(position, quaternion=(0.0, 0.0, 0.0, 1.0)) -> dict:
    x, y, z = (float(v) for v in position)
    qx, qy, qz, qw = (float(v) for v in quaternion)
    return {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}


def _color(rgba) -> dict:
    r, g, b, a = (float(v) for v in rgba)
    return {"r": r, "g": g, "b": b, "a": a}


def _vector(x, y, z) -> dict:
    return {"x": float(x), "y": float(y), "z": float(z)}


def entity(entity_id: str, frame_id: str, time_ns: int = 0, metadata: dict | None = None, **primitives) -> dict:
    """A frame-locked foxglove.SceneEntity that never expires; primitives by kind (cubes=[...], ...)."""
    kinds = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")
    unknown = set(primitives) - set(kinds)
    if unknown:
        raise ValueError(f"unknown primitive kinds {sorted(unknown)}; known: {kinds}")
    return {"timestamp": _time(time_ns), "frame_id": frame_id, "id": entity_id, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": True,
            "metadata": [{"key": str(k), "value": str(v)} for k, v in (metadata or {}).items()],
            **{kind: list(primitives.get(kind, ())) for kind in kinds}}


def scene_update(entities: list[dict], time_ns: int = 0) -> dict:
    """A foxglove.SceneUpdate that adds (or replaces, by id) the entities; their timestamps set to time_ns."""
    stamped = [{**e, "timestamp": _time(time_ns)} for e in entities]
    return {"deletions": [], "entities": stamped}


def _mat(quat_wxyz) -> np.ndarray:
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat_wxyz, dtype=float))
    return R.reshape(3, 3)


def _rigid_root(model: mujoco.MjModel, body: int) -> int:
    """The body whose joint moves `body` (itself, or the nearest ancestor with a joint; 0 = world)."""
    while body != 0 and model.body_jntnum[body] == 0:
        body = int(model.body_parentid[body])
    return body


def _frame_poses(model: mujoco.MjModel, data: mujoco.MjData, frames) -> dict[str, tuple[int, np.ndarray, np.ndarray]]:
    """Per frame name (a body or a site of the model, or world): (rigid root, R_world_frame, p_world_frame)."""
    poses = {WORLD: (0, np.eye(3), np.zeros(3))}
    for name in frames:
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if body >= 0:
            poses[name] = (_rigid_root(model, body), data.xmat[body].reshape(3, 3).copy(), data.xpos[body].copy())
            continue
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
        if site < 0:
            raise ValueError(f"frame {name!r} is neither a body nor a site of the model")
        poses[name] = (_rigid_root(model, int(model.site_bodyid[site])), data.site_xmat[site].reshape(3, 3).copy(),
                       data.site_xpos[site].copy())
    return poses


def _frame_of(model: mujoco.MjModel, body: int, poses: dict) -> str | None:
    """The frame a geom of `body` rides on: the body's own, a frame on the same body, else one moved by the same joint."""
    name = model.body(body).name if body else WORLD
    if name in poses:
        return name
    root = _rigid_root(model, body)
    same_root = [frame for frame, (frame_root, _, _) in poses.items() if frame_root == root]
    for frame in same_root:  # a site on this very body
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, frame)
        if site >= 0 and model.site_bodyid[site] == body:
            return frame
    return same_root[0] if same_root else None


def _primitives(model: mujoco.MjModel, g: int, R: np.ndarray, p: np.ndarray) -> dict[str, list[dict]]:
    """Foxglove primitives of geom g at pose (R, p) in its frame."""
    size, rgba = model.geom_size[g], model.geom_rgba[g]
    if model.geom_matid[g] >= 0:
        rgba = model.mat_rgba[model.geom_matid[g]]
    color = _color(rgba)
    quat = quaternion_xyzw(np.ascontiguousarray(R), np.empty(4))
    kind = mujoco.mjtGeom(int(model.geom_type[g]))
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return {"cubes": [{"pose": _pose(p, quat), "size": _vector(*(2 * size)), "color": color}]}
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        d = 2 * size[0]
        return {"spheres": [{"pose": _pose(p, quat), "size": _vector(d, d, d), "color": color}]}
    if kind in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE):
        d, h = 2 * size[0], 2 * size[1]
        out = {"cylinders": [{"pose": _pose(p, quat), "size": _vector(d, d, h), "bottom_scale": 1.0, "top_scale": 1.0,
                              "color": color}]}
        if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            out["spheres"] = [{"pose": _pose(p + s * size[1] * R[:, 2], quat), "size": _vector(d, d, d),
                               "color": color} for s in (-1, 1)]
        return out
    return {}


def robot_entities(model: mujoco.MjModel, frames, q: np.ndarray | None = None) -> list[dict]:
    """One entity per frame (of `frames`, plus world) with the visible geoms that ride on it.

    Args:
        model: the compiled cell (wtp.model.robot.compile_cell).
        frames: the /tf child frames (bodies or sites of the model), e.g. TF_FRAMES.
        q: joint positions at which the offsets are taken [rad] (any: they are rigid); default home.
    """
    data = mujoco.MjData(model)
    if q is not None:
        data.qpos[: len(q)] = q
    elif model.nkey:
        data.qpos[:] = model.key_qpos[0]
    mujoco.mj_kinematics(model, data)
    poses = _frame_poses(model, data, frames)
    grouped: dict[str, dict[str, list]] = {}
    for g in range(model.ngeom):
        if model.geom_group[g] not in VISIBLE_GROUPS or model.geom_rgba[g][3] == 0:
            continue
        frame = _frame_of(model, int(model.geom_bodyid[g]), poses)
        if frame is None:
            continue
        _, R_frame, p_frame = poses[frame]
        R_geom, p_geom = data.geom_xmat[g].reshape(3, 3), data.geom_xpos[g]
        primitives = _primitives(model, g, R_frame.T @ R_geom, R_frame.T @ (p_geom - p_frame))
        for kind, items in primitives.items():
            grouped.setdefault(frame, {}).setdefault(kind, []).extend(items)
    return [entity(f"cell/{frame}", frame, metadata={"source": "MuJoCo model geoms"}, **prims)
            for frame, prims in grouped.items()]


def _decimated(path: np.ndarray) -> np.ndarray:
    path = np.asarray(path, dtype=float).reshape(-1, 3)
    path = path[np.all(np.isfinite(path), axis=1)]
    if len(path) <= PATH_POINTS_MAX:
        return path
    keep = np.unique(np.append(np.linspace(0, len(path) - 1, PATH_POINTS_MAX - 1).round().astype(int), len(path) - 1))
    return path[keep]


def program_entities(path_world: np.ndarray, poses, path_description: str = "TCP path") -> list[dict]:
    """The taught path (N, 3) [m] in world as a line strip, and the poses (objects with index, kind, label,
    tcp_position_m) as labelled spheres, stops and vias apart."""
    points = [_vector(*point) for point in _decimated(path_world)]
    line = {"type": 0, "pose": _pose((0, 0, 0)), "thickness": 0.004, "scale_invariant": False, "points": points,
            "color": _color(PATH_COLOR), "colors": [], "indices": []}
    entities = [entity("program/path", WORLD, metadata={"what": path_description, "points": len(points)},
                       lines=[line] if len(points) >= 2 else [])]
    for kind, color, diameter in (("stop", STOP_COLOR, 0.03), ("via", VIA_COLOR, 0.015)):
        chosen = [pose for pose in poses if pose.kind == kind]
        spheres, texts = [], []
        for pose in chosen:
            position = np.asarray(pose.tcp_position_m, dtype=float)
            spheres.append({"pose": _pose(position), "size": _vector(diameter, diameter, diameter),
                            "color": _color(color)})
            text = f"P{pose.index} {kind}" + (f" {pose.label}" if pose.label else "")
            texts.append({"pose": _pose(position + [0, 0, diameter]), "billboard": True, "font_size": 14.0,
                          "scale_invariant": True, "color": _color(TEXT_COLOR), "text": text})
        entities.append(entity(f"program/{kind}s", WORLD, metadata={"count": len(chosen)}, spheres=spheres,
                               texts=texts))
    return entities


def cell_scene(model: mujoco.MjModel) -> dict:
    """The SceneUpdate of the cell's geoms on the recordings' /tf frames (written at a recording's start)."""
    return scene_update(robot_entities(model, TF_FRAMES))


def program_scene(path_world: np.ndarray, poses, path_description: str = "TCP path", time_s: float = 0.0) -> dict:
    """The SceneUpdate of the program, stamped at time_s [s]: path line strip and labelled stops and vias, in world."""
    return scene_update(program_entities(path_world, poses, path_description), round(time_s * 1e9))
