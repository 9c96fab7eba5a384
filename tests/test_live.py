"""`wtp teach --live`: a WebSocket client on loopback receives the session's channels and the scene; no client or a
client that never reads cannot hold the session."""

import json
import os
import socket
import time

import pytest
from typer.testing import CliRunner
from wtp.bench.live import FoxgloveClient
from wtp.cli.app import app
from wtp.recording.live import HOST, LiveView, live_view
from wtp.teach.scenario import load_scenario
from wtp.teach.session import TeachSession

PROGRAM = """format = 1
name = "live_fixture"
tool = "hollow_cylinder"
seed = 4

[[steps]]
action = "move"
offset_m = [0.05, 0.0, -0.03]
duration_s = 1.5

[[steps]]
action = "release"
duration_s = 1.0
"""


def _session(tmp_path):
    path = tmp_path / "live_fixture.toml"
    path.write_text(PROGRAM)
    return TeachSession(load_scenario(path))


def test_client_receives_tf_scene_and_contact_during_a_session(tmp_path):
    """Subscribed before the loop starts, a loopback client gets /tf, /scene (the cell on /tf frames) and
    /wrench/contact messages in the recordings' layouts."""
    session = _session(tmp_path)
    live = live_view(session.cell.model, port=0)
    client = FoxgloveClient(live.url)
    try:
        assert client.subscribed.wait(10)
        time.sleep(0.3)  # the server handles the subscription
        session.live = live
        session.run(tmp_path / "run")
        time.sleep(0.5)
    finally:
        client.close()
        live.close()
    for topic in ("/tf", "/scene", "/wrench/contact"):
        assert client.counts.get(topic, 0) >= 1, client.counts
    frames = {t["child_frame_id"] for t in client.first["/tf"]["transforms"]}
    assert {e["frame_id"] for e in client.first["/scene"]["entities"]} <= frames | {"world"}
    assert set(client.first["/wrench/contact"]["force"]) == {"x", "y", "z"}
    assert live.published >= 2
    # at most ~50 per second of wall time, however fast the simulation ran
    assert client.counts["/tf"] <= 50 * session_wall_s(tmp_path / "run") + 5


def session_wall_s(folder) -> float:
    summary = json.loads((folder / "teach.json").read_text())
    return summary["duration_s"] / summary["realtime_factor"] + summary.get("compile_s", 0.0)


def test_no_client_and_a_client_that_never_reads_do_not_hold_the_session(tmp_path):
    """A session with --live and nobody connected, then one whose only client stopped reading, both finish."""
    for read in (None, False):
        session = _session(tmp_path)
        live = live_view(session.cell.model, port=0)
        client = FoxgloveClient(live.url, read=False) if read is not None else None
        try:
            if client is not None:
                assert client.subscribed.wait(10)
            session.live = live
            start = time.perf_counter()
            result = session.run(tmp_path / f"run_{read}")
            assert time.perf_counter() - start < 60
            assert result.ended_by == "script"
        finally:
            if client is not None:
                client.close()
            live.close()


def test_busy_port_is_one_line_and_exit_2(tmp_path):
    """`wtp teach --live --port N` with N taken: one line naming the port, exit 2, nothing taught."""
    blocker = socket.socket()
    blocker.bind((HOST, 0))
    blocker.listen()
    port = blocker.getsockname()[1]
    try:
        path = tmp_path / "live_fixture.toml"
        path.write_text(PROGRAM)
        result = CliRunner().invoke(app, ["teach", str(path), "--out", str(tmp_path / "run"), "--live",
                                          "--port", str(port)])
    finally:
        blocker.close()
    assert result.exit_code == 2, result.output
    assert len(result.output.strip().splitlines()) == 1 and str(port) in result.output
    assert not (tmp_path / "run" / "program.json").exists()


def _listening_addresses(port: int) -> set[str]:
    """Local addresses (hex, as /proc/net/tcp and tcp6 write them) of the sockets listening on `port`."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = open(table).read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:
                found.add(address)
    return found


@pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="needs Linux's /proc/net/tcp")
def test_server_listens_on_loopback_only():
    """The live server's only listening socket is 127.0.0.1 (0100007F in /proc/net/tcp), never 0.0.0.0 or ::."""
    live = LiveView(0, [], {}, (), (), (), ())
    try:
        assert live.url.startswith("ws://127.0.0.1:")
        assert _listening_addresses(live.port) == {"0100007F"}
    finally:
        live.close()


def test_published_messages_follow_the_recordings_schemas_and_write_null_for_nan():
    """Each live message validates against the JSON Schema of its channel; a non-finite number arrives as null."""
    import jsonschema
    import numpy as np

    from wtp.model.robot import compile_cell
    from wtp.recording.channels import SCHEMAS, TEACH_CHANNELS

    live = live_view(compile_cell(None), port=0)
    client = FoxgloveClient(live.url)
    try:
        assert client.subscribed.wait(10)
        time.sleep(0.3)
        rng = np.random.default_rng(0)
        q = rng.normal(size=7)
        poses = rng.normal(size=(9, 7))
        for k in range(3):
            if k == 2:
                q[2] = np.nan  # the last tick: a non-finite joint position
            live.publish(1.5 + k, q, rng.normal(size=7), rng.normal(size=7), rng.normal(size=3), [0, 0, 0, 1.0],
                         rng.normal(size=(5, 6)), poses)
        deadline = time.time() + 10
        while time.time() < deadline and client.counts.get("/joint_states", 0) < 3:
            time.sleep(0.1)
    finally:
        client.close()
        live.close()
    schema_of = {spec.topic: SCHEMAS[spec.schema] for spec in TEACH_CHANNELS}
    for topic, message in client.first.items():
        if topic != "/scene":
            jsonschema.validate(message, schema_of[topic])
    assert client.last["/joint_states"]["position"][2] is None
    assert client.last["/joint_states"]["position"][1] == q[1]
    assert client.first["/tf"]["transforms"][4]["translation"]["y"] == poses[4, 1]
    assert client.first["/tf"]["transforms"][0]["timestamp"] == {"sec": 1, "nsec": 500_000_000}
