"""The /scene entities: valid foxglove.SceneUpdate JSON, on the /tf frames, and where MuJoCo draws the geoms."""

import json
from pathlib import Path

import jsonschema
import mujoco
import numpy as np
import pytest

from wtp.model.robot import compile_cell
from wtp.model.tool import load_tool
from wtp.names import TF_FRAMES
from wtp.recording.scene import SCENE_UPDATE_SCHEMA, program_entities, robot_entities, scene_update

PUBLISHED_SCHEMA = json.loads((Path(__file__).parent / "schemas" / "foxglove.SceneUpdate.json").read_text())


def _strict(schema):
    """The schema with unknown keys forbidden at every object that lists its properties (catches typos)."""
    if isinstance(schema, dict):
        out = {k: _strict(v) for k, v in schema.items()}
        if schema.get("type") == "object" and "properties" in schema:
            out["additionalProperties"] = False
        return out
    if isinstance(schema, list):
        return [_strict(v) for v in schema]
    return schema


STRICT_SCHEMA = _strict(PUBLISHED_SCHEMA)


def validate_scene_update(message: dict) -> None:
    """Raise unless the message is a foxglove.SceneUpdate by Foxglove's published schema, with no unknown keys."""
    jsonschema.validate(message, PUBLISHED_SCHEMA)
    jsonschema.validate(message, STRICT_SCHEMA)


class _Pose:
    def __init__(self, index, kind, label, position):
        self.index, self.kind, self.label, self.tcp_position_m = index, kind, label, np.asarray(position)


def test_written_schema_is_the_published_one():
    """The schema wtp writes into its files is Foxglove's, unchanged."""
    assert SCENE_UPDATE_SCHEMA == PUBLISHED_SCHEMA


@pytest.mark.parametrize("tool", ["hollow_cylinder", "gripper"])
def test_scene_validates_and_sits_on_tf_frames(tool):
    """Robot and program entities validate against the schema; every frame_id is a /tf frame or world."""
    model = compile_cell(load_tool(tool))
    rng = np.random.default_rng(0)
    poses = [_Pose(i, kind, label, rng.uniform(-1, 1, 3)) for i, (kind, label) in
             enumerate([("stop", None), ("via", None), ("stop", "pick [m] \"x\"\n"), ("stop", None)])]
    update = scene_update(robot_entities(model, TF_FRAMES) + program_entities(rng.uniform(-1, 1, (5000, 3)), poses),
                          time_ns=1_234_567_890_123)
    validate_scene_update(update)
    json.dumps(update, allow_nan=False)
    assert {e["frame_id"] for e in update["entities"]} <= set(TF_FRAMES) | {"world"}
    assert len({e["id"] for e in update["entities"]}) == len(update["entities"])
    by_id = {e["id"]: e for e in update["entities"]}
    assert len(by_id["program/stops"]["spheres"]) == 3 and len(by_id["program/vias"]["spheres"]) == 1
    assert by_id["program/stops"]["spheres"][0]["size"] != by_id["program/vias"]["spheres"][0]["size"]
    assert [t["text"] for t in by_id["program/stops"]["texts"]][1] == "P2 stop pick [m] \"x\"\n"
    assert len(by_id["program/path"]["lines"][0]["points"]) <= 2000
    assert {f"cell/link{i}" for i in range(1, 8)} | {"cell/world", "cell/ft_sensor"} <= set(by_id)


def _frame_pose(model, data, name):
    if name == "world":
        return np.eye(3), np.zeros(3)
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    if body >= 0:
        return data.xmat[body].reshape(3, 3), data.xpos[body]
    site = model.site(name).id
    return data.site_xmat[site].reshape(3, 3), data.site_xpos[site]


def _quat_matrix(q):
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.array([q["w"], q["x"], q["y"], q["z"]]))
    return R.reshape(3, 3)


def test_primitives_follow_the_geoms_at_random_configurations():
    """Each primitive placed by its frame's pose at random q lies where MuJoCo puts a geom of that size (1e-9 m)."""
    model = compile_cell(load_tool("gripper"))
    entities = robot_entities(model, TF_FRAMES)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(11)
    visible = [g for g in range(model.ngeom) if model.geom_group[g] <= 2]
    for _ in range(5):
        data.qpos[:7] = rng.uniform(-2, 2, 7)
        mujoco.mj_kinematics(model, data)
        centres = {}
        for e in entities:
            R_f, p_f = _frame_pose(model, data, e["frame_id"])
            for kind in ("cubes", "cylinders", "spheres"):
                for prim in e[kind]:
                    pos = prim["pose"]["position"]
                    centre = R_f @ [pos["x"], pos["y"], pos["z"]] + p_f
                    axis = R_f @ _quat_matrix(prim["pose"]["orientation"])[:, 2]
                    centres.setdefault(kind, []).append((centre, axis, prim["size"]))
        for g in visible:
            kind = mujoco.mjtGeom(int(model.geom_type[g]))
            if kind == mujoco.mjtGeom.mjGEOM_PLANE:
                continue
            name = {mujoco.mjtGeom.mjGEOM_BOX: "cubes", mujoco.mjtGeom.mjGEOM_SPHERE: "spheres"}.get(kind, "cylinders")
            z = data.geom_xmat[g].reshape(3, 3)[:, 2]
            matches = [c for c, axis, _ in centres[name]
                       if np.linalg.norm(c - data.geom_xpos[g]) < 1e-9 and (name == "spheres" or
                                                                            np.linalg.norm(axis - z) < 1e-9)]
            assert matches, (model.geom(g).name, kind)


SHORT_PROGRAM = """format = 1
name = "scene_fixture"
tool = "gripper"
seed = 2

[[steps]]
action = "move"
offset_m = [0.04, -0.05, -0.03]
duration_s = 1.0

[[steps]]
action = "hold"
duration_s = 0.5

[[steps]]
action = "mark"
label = "pick"

[[steps]]
action = "move"
offset_m = [-0.04, 0.05, 0.03]
duration_s = 1.0
"""


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A short session taught and replayed: the folder with teach.mcap and replay.mcap."""
    from wtp.replay.session import run_replay
    from wtp.teach.scenario import load_scenario
    from wtp.teach.session import TeachSession

    root = tmp_path_factory.mktemp("scene")
    (root / "scene_fixture.toml").write_text(SHORT_PROGRAM)
    TeachSession(load_scenario(root / "scene_fixture.toml")).run(root / "run")
    run_replay(root / "run")
    return root / "run"


def _messages(path, topic):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        return [(message.log_time, json.loads(message.data), schema)
                for schema, _, message in reader.iter_messages(topics=[topic])]


@pytest.mark.parametrize("name", ["teach.mcap", "replay.mcap"])
def test_recorded_scene_validates_and_sits_on_the_recorded_tf_frames(recorded, name):
    """Every /scene message of the file validates against Foxglove's published schema; every entity's frame is a
    /tf frame of the same file (or world, /tf's parent); the robot comes first at t = 0, the program is there too."""
    scenes = _messages(recorded / name, "/scene")
    tf_frames = {"world"}
    for _, message, _ in _messages(recorded / name, "/tf")[:1]:
        tf_frames |= {t["child_frame_id"] for t in message["transforms"]}
    assert tf_frames == set(TF_FRAMES) | {"world"}
    assert scenes and scenes[0][0] == 0
    for _, message, schema in scenes:
        assert schema.name == "foxglove.SceneUpdate" and schema.encoding == "jsonschema"
        assert json.loads(schema.data) == PUBLISHED_SCHEMA
        validate_scene_update(message)
        assert {e["frame_id"] for e in message["entities"]} <= tf_frames
    ids = [e["id"] for _, message, _ in scenes for e in message["entities"]]
    assert {"cell/link1", "cell/link7", "cell/world", "program/path", "program/stops", "program/vias"} <= set(ids)
    program = json.loads((recorded / "program.json").read_text())
    stops = next(e for _, m, _ in scenes for e in m["entities"] if e["id"] == "program/stops")
    assert len(stops["spheres"]) == sum(p["kind"] == "stop" for p in program["poses"])
    assert any("pick" in text["text"] for text in stops["texts"])
    if name == "teach.mcap":  # the path is known at the end only: its SceneUpdate is the last, at the last tick
        last_time = max(t for t, _, _ in _messages(recorded / name, "/tcp"))
        assert scenes[-1][0] == last_time and "program/path" in {e["id"] for e in scenes[-1][1]["entities"]}
