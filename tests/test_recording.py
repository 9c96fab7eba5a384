"""Tests of wtp.recording (channels, encoding, writer, recovery, reader): MCAP round trips, channel contract, file safety, number format."""

import json
import math
import struct

import numpy as np
import pytest
import zstandard
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import Writer

from wtp.errors import WtpError
from wtp.errors import RecordingError
from wtp.names import TF_FRAMES, WRENCH_NAMES
from wtp.recording.channels import SCHEMAS, TEACH_CHANNELS, RecordingParams, replay_channels
from wtp.recording.encoding import NUMBER_WORDS, NumberFormatter, RowLayout, format_timestamps, json_template
from wtp.recording.reader import fixed_width_numbers, read_recording, summarize
from wtp.recording.recovery import recover_recording
from wtp.recording.writer import Recorder

DT = 0.002
PRECISION = 5e-10  # 9 decimal places; plus 2e-16 |x| of floating point


def _strict_json(data: bytes):
    """json.loads that rejects NaN/Infinity tokens (JSON proper)."""
    def reject(token):
        raise ValueError(f"non-JSON constant {token}")
    return json.loads(data, parse_constant=reject)


def _ticks(n: int, seed: int = 0) -> dict:
    """Random per-tick data of realistic (and some unusual) magnitudes."""
    rng = np.random.default_rng(seed)
    quaternion = rng.normal(size=(n, 4))
    quaternion /= np.linalg.norm(quaternion, axis=1, keepdims=True)
    return {
        "q": rng.uniform(-3, 3, (n, 7)), "qd": rng.normal(scale=0.3, size=(n, 7)) * 10.0 ** rng.integers(-6, 1, (n, 7)),
        "tau": rng.normal(scale=40, size=(n, 7)), "position": rng.uniform(-1, 1, (n, 3)), "quaternion": quaternion,
        "wrenches": rng.normal(scale=[30, 30, 30, 2, 2, 2], size=(n, len(WRENCH_NAMES), 6)),
        "links": rng.uniform(-1, 1, (n, len(TF_FRAMES), 7)),
        "q_reference": rng.uniform(-3, 3, (n, 7)), "qd_reference": rng.normal(size=(n, 7)),
        "qdd_reference": rng.normal(scale=5, size=(n, 7)), "tcp_reference": rng.uniform(-1, 1, (n, 7)),
    }


def _record(recorder: Recorder, data: dict, k: int, *, replay: bool = False) -> None:
    extra = dict(q_reference=data["q_reference"][k], qd_reference=data["qd_reference"][k])  # teach's /joint_reference
    if replay:
        extra.update(qdd_reference=data["qdd_reference"][k], tcp_reference=data["tcp_reference"][k])
    recorder.record(k * DT, data["q"][k], data["qd"][k], data["tau"][k], (data["position"][k], data["quaternion"][k]),
                    {name: data["wrenches"][k, i] for i, name in enumerate(WRENCH_NAMES)},
                    data["links"][k] if recorder.tf_due else None, **extra)


def _write(path, n: int, data: dict | None = None, params: RecordingParams | None = None, **kwargs):
    data = data if data is not None else _ticks(n)
    with Recorder(path, params=params, **kwargs) as recorder:
        for k in range(n):
            _record(recorder, data, k)
    return data


def _assert_written(actual: np.ndarray, expected: np.ndarray) -> None:
    expected = np.where(np.isfinite(expected), expected, np.nan)
    assert actual.shape == expected.shape
    np.testing.assert_array_equal(np.isnan(actual), np.isnan(expected))
    finite = ~np.isnan(expected)
    error = np.abs(actual[finite] - expected[finite])
    assert np.all(error <= PRECISION + 2e-16 * np.abs(expected[finite])), error.max()


@pytest.mark.parametrize("background", [True, False])
def test_round_trip(tmp_path, background):
    """Per-tick arrays read back equal the recorded ones to 9 decimal places (|error| <= 5e-10), tf decimated."""
    n = 1234  # two full chunks and a partial one
    data = _write(tmp_path / "teach.mcap", n, params=RecordingParams(background_writes=background))
    rec = read_recording(tmp_path / "teach.mcap")
    assert rec.n_ticks == n
    np.testing.assert_allclose(rec.time_s, np.arange(n) * DT, rtol=0, atol=1e-12)
    _assert_written(rec.q, data["q"])
    _assert_written(rec.qd, data["qd"])
    _assert_written(rec.tau, data["tau"])
    _assert_written(rec.tcp_position, data["position"])
    _assert_written(rec.tcp_quaternion_xyzw, data["quaternion"])
    assert set(rec.wrenches) == set(WRENCH_NAMES)
    for i, name in enumerate(WRENCH_NAMES):
        _assert_written(rec.wrenches[name], data["wrenches"][:, i])
    assert rec.tf_frames == TF_FRAMES
    _assert_written(rec.tf_poses, data["links"][::10])
    np.testing.assert_allclose(rec.tf_time_s, np.arange(0, n, 10) * DT, rtol=0, atol=1e-12)
    _assert_written(rec.q_reference, data["q_reference"])  # /joint_reference: the same channel as replay's
    _assert_written(rec.qd_reference, data["qd_reference"])
    assert rec.qdd_reference is None and rec.tcp_reference_position is None  # teach: effort empty, no TCP reference
    assert rec.metadata["kind"] == "teach" and float(rec.metadata["tick_rate_hz"]) == 500.0


@pytest.mark.parametrize("tf_rate_hz, tf_every", [(50.0, 10), (25.0, 20), (500.0, 1)])
def test_channel_names_and_message_counts(tmp_path, tf_rate_hz, tf_every):
    """Every teach channel is present; per-tick channels have one message per tick, /tf one per tf_every ticks."""
    n = 777
    _write(tmp_path / "teach.mcap", n, params=RecordingParams(tf_rate_hz=tf_rate_hz))
    counts = summarize(tmp_path / "teach.mcap")
    assert list(counts) == [spec.topic for spec in TEACH_CHANNELS]
    assert set(counts) == {"/tf", "/tcp", "/joint_states", "/joint_reference", "/wrench/raw", "/wrench/noncontact", "/wrench/contact",
                           "/wrench/contact_unthresholded", "/wrench/operator_truth", "/keyframes", "/events", "/scene"}
    assert counts["/tf"] == math.ceil(n / tf_every)
    for topic in ("/tcp", "/joint_states", "/joint_reference", *(f"/wrench/{name}" for name in WRENCH_NAMES)):
        assert counts[topic] == n
    assert counts["/keyframes"] == counts["/events"] == counts["/scene"] == 0


def test_schemas_are_jsonschema_with_foxglove_names(tmp_path):
    """Schemas are JSON Schemas (encoding jsonschema) named as Foxglove expects; messages are JSON."""
    _write(tmp_path / "teach.mcap", 20)
    with open(tmp_path / "teach.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    schema_of = {ch.topic: summary.schemas[ch.schema_id] for ch in summary.channels.values()}
    assert schema_of["/tf"].name == "foxglove.FrameTransforms"
    assert schema_of["/tcp"].name == "foxglove.PoseInFrame"
    assert schema_of["/joint_states"].name == "wtp.JointState"
    assert schema_of["/wrench/raw"].name == "wtp.Wrench"
    assert schema_of["/keyframes"].name == "wtp.Keyframe" and schema_of["/events"].name == "wtp.Event"
    for schema in summary.schemas.values():
        assert schema.encoding == "jsonschema"
        assert json.loads(schema.data) == SCHEMAS[schema.name]
        assert json.loads(schema.data)["title"] == schema.name
    assert all(ch.message_encoding == "json" for ch in summary.channels.values())
    wrench = json.loads(schema_of["/wrench/raw"].data)["description"]
    assert "wrench the tool exerts on the sensor, at and in ft_sensor" in wrench
    assert "operator's wrench on the tool at ft_sensor" in wrench
    pose = json.loads(schema_of["/tcp"].data)["properties"]
    assert set(pose["pose"]["properties"]["orientation"]["properties"]) == set("xyzw")
    transform = json.loads(schema_of["/tf"].data)["properties"]["transforms"]["items"]["properties"]
    assert set(transform) == {"timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"}


def test_chunks_are_zstd_compressed(tmp_path):
    """Every chunk in the summary is zstd-compressed, one per flush interval (1 s of ticks)."""
    n = 1234
    _write(tmp_path / "teach.mcap", n)
    with open(tmp_path / "teach.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert len(summary.chunk_indexes) == math.ceil(n / 500)
    for index in summary.chunk_indexes:
        assert index.compression == "zstd"
        assert index.compressed_size < index.uncompressed_size / 2
    assert summary.statistics.chunk_count == len(summary.chunk_indexes)


@pytest.mark.parametrize("level", [-3, 1, 3])
def test_match_table_size_changes_only_the_compression(tmp_path, level):
    """compression_hash_log (a small zstd match table, the default) or the level's own table (None): the same
    chunks' contents (the same messages, byte for byte), each chunk's zstd frame decodable and checksummed."""
    n, data, contents = 1100, _ticks(1100, seed=3), {}
    for hash_log in (None, 11, 6):
        path = tmp_path / f"h{hash_log}" / "teach.mcap"
        _write(path, n, data, params=RecordingParams(compression_level=level, compression_hash_log=hash_log))
        with open(path, "rb") as f:
            raw = f.read()
            f.seek(0)
            summary = make_reader(f).get_summary()
        chunks = []
        for index in summary.chunk_indexes:
            (records_length,) = struct.unpack_from("<Q", raw, index.chunk_start_offset + 9 + 32 + 4)
            start = index.chunk_start_offset + 9 + 32 + 4 + 8
            frame = raw[start:start + records_length]
            assert zstandard.get_frame_parameters(frame).has_checksum
            chunks.append(zstandard.ZstdDecompressor().decompress(frame, max_output_size=index.uncompressed_size))
        contents[hash_log] = chunks
        assert read_recording(path).n_ticks == n
    assert contents[11] == contents[None] and contents[6] == contents[None]
    for bad in (5, 27, 11.0, "11", True):
        with pytest.raises(RecordingError, match="compression_hash_log"):
            RecordingParams(compression_hash_log=bad)


def test_file_is_valid_mcap_with_correct_indexes(tmp_path):
    """CRCs validate, every message is strict JSON, message indexes point at the right records, log = publish time."""
    n = 1100
    path = tmp_path / "teach.mcap"
    with Recorder(path) as recorder:
        recorder.event("info", "before the first tick")
        data = _ticks(n)
        for k in range(n):
            _record(recorder, data, k)
            if k in (3, 499, 500, 1000):
                recorder.event("mark", f"tick {k}", {"k": k})
    with open(path, "rb") as f:
        messages = list(NonSeekingReader(f, validate_crcs=True).iter_messages())
    assert len(messages) == sum(summarize(path).values())
    stamps = {}
    for _, channel, message in messages:
        body = _strict_json(message.data)
        assert message.log_time == message.publish_time
        stamp = body["timestamp"] if "timestamp" in body else body["transforms"][0]["timestamp"]
        assert stamp["sec"] * 10**9 + stamp["nsec"] == message.log_time
        stamps.setdefault(channel.topic, []).append(message.log_time)
    assert stamps["/joint_states"] == sorted(stamps["/joint_states"])
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        raw = f.seek(0) or f.read()
    for index in summary.chunk_indexes:
        (records_length,) = struct.unpack_from("<Q", raw, index.chunk_start_offset + 9 + 32 + 4)
        start = index.chunk_start_offset + 9 + 32 + 4 + 8  # after the compression "zstd" and records length
        chunk = zstandard.ZstdDecompressor().decompress(raw[start:start + records_length],
                                                        max_output_size=index.uncompressed_size)
        for channel_id, offset in index.message_index_offsets.items():
            opcode, _, indexed_channel, length = struct.unpack_from("<BQHI", raw, offset)
            assert opcode == 0x07 and indexed_channel == channel_id
            entries = np.frombuffer(raw, dtype="<u8", count=length // 8, offset=offset + 15).reshape(-1, 2)
            for log_time, position in entries:
                opcode, _, message_channel, _, message_time = struct.unpack_from("<BQHIQ", chunk, int(position))
                assert (opcode, message_channel, message_time) == (0x05, channel_id, log_time)
            assert index.message_start_time <= entries[:, 0].min() <= entries[:, 0].max() <= index.message_end_time


@pytest.mark.parametrize("interrupt", [RuntimeError, KeyboardInterrupt])
@pytest.mark.parametrize("background", [True, False])
def test_exception_mid_recording_leaves_a_complete_file(tmp_path, interrupt, background):
    """An exception (or Ctrl-C) inside the with block closes the file properly with every tick recorded so far."""
    path = tmp_path / "teach.mcap"
    data = _ticks(800)
    with pytest.raises(interrupt):
        with Recorder(path, params=RecordingParams(background_writes=background)) as recorder:
            for k in range(737):
                _record(recorder, data, k)
            recorder.event("fault", "about to fail")
            raise interrupt("operator stop")
    assert path.is_file() and not (tmp_path / "teach.mcap.part").exists()
    rec = read_recording(path)
    assert rec.n_ticks == 737
    assert rec.time_s[-1] == pytest.approx(736 * DT)
    _assert_written(rec.q, data["q"][:737])
    assert [e["kind"] for e in rec.events] == ["fault"]
    with open(path, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == sum(summarize(path).values())


def test_part_file_while_recording_final_name_after_close(tmp_path):
    """While recording only NAME.part exists (also after a flush); after close only NAME."""
    path = tmp_path / "out" / "teach.mcap"
    data = _ticks(600)
    recorder = Recorder(path)
    for k in range(600):  # one automatic flush at 500
        _record(recorder, data, k)
    recorder.flush()
    assert sorted(p.name for p in path.parent.iterdir()) == ["teach.mcap.part"]
    recorder.close()
    assert sorted(p.name for p in path.parent.iterdir()) == ["teach.mcap"]
    recorder.close()  # idempotent
    assert read_recording(path).n_ticks == 600
    with pytest.raises(RecordingError, match="after close"):
        _record(recorder, data, 0)


def test_nan_is_written_as_null_and_read_back_as_nan(tmp_path):
    """Non-finite numbers become JSON null (strict JSON), and read back as NaN."""
    n = 30
    data = _ticks(n)
    data["q"][3, 2] = np.nan
    data["wrenches"][5, 0, 1] = np.inf
    data["wrenches"][6, 2, :] = np.nan  # a whole wrench (a sensor fault)
    data["position"][7, 0] = -np.inf
    data["links"][10, 8, 6] = np.nan
    path = tmp_path / "teach.mcap"
    _write(path, n, data)
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=["/joint_states"]):
            if message.log_time == round(3 * DT * 1e9):
                body = _strict_json(message.data)
                assert body["position"][2] is None
                assert b"null" in message.data and b"NaN" not in message.data
    rec = read_recording(path)
    assert np.isnan(rec.q[3, 2]) and np.isnan(rec.wrenches["raw"][5, 1]) and np.isnan(rec.tcp_position[7, 0])
    assert np.isnan(rec.wrenches["contact"][6]).all()
    assert np.isnan(rec.tf_poses[1, 8, 6])
    assert np.isnan(rec.q).sum() == 1 and np.isnan(rec.wrenches["raw"]).sum() == 1


def test_events_and_keyframes_round_trip(tmp_path):
    """Events (kind, message, data with numpy and NaN) and keyframes (index, kind, label, q, tcp) read back."""
    path = tmp_path / "teach.mcap"
    data = _ticks(520)
    q_key = np.linspace(-1, 1, 7)
    with Recorder(path) as recorder:
        recorder.event("tare", "initial tare, tool on, at rest", {"offset": np.array([1.5, -2.0]), "bad": np.nan})
        for k in range(520):
            _record(recorder, data, k)
            if k == 250:
                recorder.keyframe(0, "stop", q_key, (np.array([0.5, 0.1, 0.4]), np.array([0, 0, 0, 1.0])), "start")
                recorder.event("limit", "joint 4 near its limit", {"joint": 4, "margin_rad": np.float64(0.05)})
        recorder.keyframe(1, "mark", q_key + 0.1, np.array([0.6, 0.2, 0.3, 0, 1.0, 0, 0]), "pick", t=1.0)
        with pytest.raises(RecordingError, match="kind"):
            recorder.keyframe(2, "bogus", q_key, np.zeros(7))
        with pytest.raises(RecordingError, match="kind"):
            recorder.event("", "no kind")
    rec = read_recording(path)
    assert [(e["kind"], e["time_s"]) for e in rec.events] == [("tare", 0.0), ("limit", pytest.approx(0.5))]
    assert rec.events[0]["data"] == {"offset": [1.5, -2.0], "bad": None}
    assert rec.events[1]["data"] == {"joint": 4, "margin_rad": 0.05}
    assert rec.events[1]["message"] == "joint 4 near its limit"
    first, second = rec.keyframes
    assert (first["index"], first["kind"], first["label"], first["time_s"]) == (0, "stop", "start", pytest.approx(0.5))
    np.testing.assert_array_equal(first["q"], q_key)
    np.testing.assert_array_equal(first["tcp_position"], [0.5, 0.1, 0.4])
    np.testing.assert_array_equal(first["tcp_quaternion_xyzw"], [0, 0, 0, 1])
    assert (second["index"], second["kind"], second["label"], second["time_s"]) == (1, "mark", "pick", 1.0)
    np.testing.assert_array_equal(second["tcp_quaternion_xyzw"], [0, 1, 0, 0])


def test_replay_channels_round_trip(tmp_path):
    """The replay set adds /tcp_reference and /joint_reference (effort = qdd_ref, or empty)."""
    n = 600
    data = _ticks(n)
    for acceleration in (True, False):
        path = tmp_path / f"replay{int(acceleration)}.mcap"
        with Recorder(path, replay_channels(reference_acceleration=acceleration)) as recorder:
            for k in range(n):
                _record(recorder, data, k, replay=True)
            with pytest.raises(RecordingError, match="tcp_reference"):
                recorder.record(n * DT, data["q"][0], data["qd"][0], data["tau"][0], data["tcp_reference"][0],
                                data["wrenches"][0], q_reference=data["q"][0], qd_reference=data["q"][0],
                                qdd_reference=data["q"][0])
        counts = summarize(path)
        assert counts["/tcp_reference"] == counts["/joint_reference"] == n
        rec = read_recording(path)
        _assert_written(rec.q_reference, data["q_reference"])
        _assert_written(rec.qd_reference, data["qd_reference"])
        _assert_written(rec.tcp_reference_position, data["tcp_reference"][:, :3])
        _assert_written(rec.tcp_reference_quaternion_xyzw, data["tcp_reference"][:, 3:])
        if acceleration:
            _assert_written(rec.qdd_reference, data["qdd_reference"])
        else:
            assert rec.qdd_reference is None


def test_record_forms_and_modes_write_identical_files(tmp_path):
    """record (dict / array forms) and record_row, foreground or background writes, give the same bytes."""
    n = 700
    data = _ticks(n)
    paths = []
    for form, background in [("dict", True), ("array", False), ("row", True), ("dict", False)]:
        path = tmp_path / f"{form}{int(background)}" / "teach.mcap"
        with Recorder(path, params=RecordingParams(background_writes=background)) as recorder:
            recorder.event("info", "start")
            for k in range(n):
                links = data["links"][k] if recorder.tf_due else None
                if form == "dict":
                    _record(recorder, data, k)
                elif form == "array":
                    recorder.record(k * DT, data["q"][k], data["qd"][k], data["tau"][k],
                                    np.concatenate([data["position"][k], data["quaternion"][k]]),
                                    data["wrenches"][k], links, q_reference=data["q_reference"][k],
                                    qd_reference=data["qd_reference"][k])
                else:
                    row = recorder.new_row()
                    layout = recorder.row_layout
                    row[layout["q"]], row[layout["qd"]], row[layout["tau"]] = data["q"][k], data["qd"][k], data["tau"][k]
                    row[layout["tcp_position"]] = data["position"][k]
                    row[layout["tcp_quaternion_xyzw"]] = data["quaternion"][k]
                    row[layout["q_reference"]], row[layout["qd_reference"]] = data["q_reference"][k], data["qd_reference"][k]
                    for i, name in enumerate(recorder.wrench_names):
                        row[layout[f"wrench.{name}"]] = data["wrenches"][k, i]
                    recorder.record_row(k * DT, row, links)
        paths.append(path)
    contents = [p.read_bytes() for p in paths]
    assert all(c == contents[0] for c in contents[1:])


def test_bad_inputs_raise_clear_errors(tmp_path):
    """Wrong shapes, a missing wrench, a negative time: a RecordingError (a WtpError) saying what is expected."""
    data = _ticks(3)
    with Recorder(tmp_path / "teach.mcap") as recorder:
        args = (data["q"][0], data["qd"][0], data["tau"][0], (data["position"][0], data["quaternion"][0]))
        wrenches = {name: np.zeros(6) for name in WRENCH_NAMES}
        with pytest.raises(RecordingError, match="expected q"):
            recorder.record(0.0, np.zeros(6), *args[1:], wrenches)
        with pytest.raises(RecordingError, match="operator_truth"):
            recorder.record(0.0, *args, {name: np.zeros(6) for name in WRENCH_NAMES[:-1]})
        with pytest.raises(RecordingError, match=">= 0"):
            recorder.record(-0.002, *args, wrenches)
        with pytest.raises(RecordingError, match=">= 0"):
            recorder.record(float("nan"), *args, wrenches)
        with pytest.raises(RecordingError, match="q_reference is needed"):  # /joint_reference
            recorder.record(0.0, *args, wrenches)
        assert recorder.ticks_recorded == 0
        recorder.record(0.0, *args, wrenches, q_reference=data["q"][0], qd_reference=data["qd"][0])
        assert recorder.ticks_recorded == 1
    assert read_recording(tmp_path / "teach.mcap").n_ticks == 1
    with pytest.raises(RecordingError):
        RecordingParams(tf_rate_hz=0.0)


def test_missing_or_corrupt_file_gives_wtp_error_naming_it(tmp_path):
    """Missing, not MCAP, truncated, or lacking /joint_states: a WtpError whose message names the file."""
    missing = tmp_path / "nothing.mcap"
    with pytest.raises(WtpError, match="nothing.mcap"):
        read_recording(missing)
    with pytest.raises(WtpError, match="nothing.mcap"):
        summarize(missing)
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"this is not an mcap file at all" * 10)
    with pytest.raises(RecordingError, match="garbage.mcap"):
        read_recording(garbage)
    good = tmp_path / "teach.mcap"
    _write(good, 600)
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(good.read_bytes()[:-200])
    with pytest.raises(RecordingError, match="truncated.mcap"):
        read_recording(truncated)
    flipped = bytearray(good.read_bytes())
    chunk = make_reader(open(good, "rb")).get_summary().chunk_indexes[0]
    flipped[chunk.chunk_start_offset + 200] ^= 0xFF  # inside the compressed data
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(bytes(flipped))
    with pytest.raises(RecordingError, match="corrupt.mcap"):
        read_recording(corrupt)
    other = tmp_path / "other.mcap"
    with open(other, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("x", "jsonschema", b"{}")
        channel = writer.register_channel("/tcp", "json", schema)
        writer.add_message(channel, 0, b"{}", 0)
        writer.finish()
    with pytest.raises(RecordingError, match=r"other.mcap: lacks channel /joint_states"):
        read_recording(other)


def test_number_format_is_fixed_point_json():
    """Numbers are strict JSON with 9 decimals (rounded), no -0, null for non-finite, %.9f beyond 1000."""
    values = np.array([[0.0, -0.0, 1e-10, -1e-10, -6e-10, 0.9999999996, -0.9999999996, 9.81, -123.456789012,
                        999.9999999994, 999.9999999996, -1500.25, 123456.75, np.nan, np.inf, -np.inf]])
    text = NumberFormatter(1, values.shape[1]).format(values)
    fields = [bytes(text[0, j].view(np.uint8)).decode() for j in range(values.shape[1])]
    parsed = [_strict_json(f.encode()) for f in fields]
    assert [f.strip() for f in fields[:5]] == ["0.000000000"] * 4 + ["-0.000000001"]
    assert fields[5].strip() == "1.000000000" and fields[6].strip() == "-1.000000000"
    assert fields[7].strip() == "9.810000000" and fields[8].strip() == "-123.456789012"
    assert parsed[9] == 999.999999999 and parsed[10] == 1000.0 and parsed[11] == -1500.25 and parsed[12] == 123456.75
    assert parsed[13:] == [None, None, None]
    assert len({len(f) for f in fields}) == 1 and len(fields[0]) % 4 == 0


@pytest.mark.parametrize("seed", range(4))
def test_compiled_number_rendering_equals_the_formatter(seed):
    """RowLayout.render_values writes the same bytes as NumberFormatter.format + render, over random
    numbers of every magnitude below 1000, roundings that carry, -0 and near-zero negatives; a block with
    a value of the slow path (non-finite, |x| >= 1000) is left to the formatter."""
    rng = np.random.default_rng(seed)
    n, k = 200, 21
    values = rng.normal(size=(n, k)) * 10.0 ** rng.uniform(-12, 3, size=(n, k))
    values[rng.random((n, k)) < 0.05] = -0.0
    edges = [0.0, -0.0, 1e-10, -1e-10, -5e-10, -6e-10, 0.9999999995, -0.9999999996, 5e-10, 999.9999999994,
             -999.9999999994, 0.1234567895, 2.5e-9, 1.0000000005, -7.9999999999999995]
    values[0, :len(edges)] = edges
    values = np.clip(values, -999.99999999, 999.99999999)
    time_ns = np.arange(n, dtype=np.int64) * 2_000_000
    timestamps = format_timestamps(time_ns)
    parts = [(1, json_template(TEACH_CHANNELS[2], RecordingParams())), (2, '{"x":[' + ",".join(["\x02"] * 6) + "]}")]
    reference = RowLayout(parts, timestamps.shape[1], NUMBER_WORDS, n)
    expected = reference.render(time_ns, timestamps, NumberFormatter(n, k + 6).format(
        np.column_stack([values, values[:, :6]]))).copy()
    compiled = RowLayout(parts, timestamps.shape[1], NUMBER_WORDS, n)
    rows = compiled.render_values(time_ns, timestamps, np.column_stack([values, values[:, :6]]))
    assert rows is not None and bytes(rows) == bytes(expected)
    for slow in (np.nan, np.inf, 1000.0, -1234.5):
        block = np.column_stack([values, values[:, :6]])
        block[n // 2, 3] = slow
        assert compiled.render_values(time_ns, timestamps, block) is None


def test_recover_an_unfinished_recording(tmp_path):
    """A .part left by a killed process becomes a valid file with every complete chunk; a torn tail is dropped."""
    data = _ticks(1100)
    recorder = Recorder(tmp_path / "live" / "teach.mcap", params=RecordingParams(background_writes=False))
    recorder.event("info", "start")
    for k in range(1100):  # chunks at 500 and 1000 ticks are in the file, 100 ticks only in memory
        _record(recorder, data, k)
    part = recorder.part_path.read_bytes()
    size = len(part)
    chunk_starts = []
    position = 8
    while position < size:
        opcode, length = struct.unpack_from("<BQ", part, position)
        if opcode == 0x06:
            chunk_starts.append(position)
        position += 9 + length
    assert len(chunk_starts) == 2
    cuts = {"whole": (size, 1000), "torn index": (size - 10, 500), "mid chunk": (chunk_starts[1] + 100, 500),
            "no index yet": (chunk_starts[1] + 9 + struct.unpack_from("<Q", part, chunk_starts[1] + 1)[0], 500)}
    for name, (cut, ticks) in cuts.items():
        path = tmp_path / name.replace(" ", "_") / "teach.mcap.part"
        path.parent.mkdir()
        path.write_bytes(part[:cut])
        final = recover_recording(path)
        assert final == path.with_name("teach.mcap") and not path.exists()
        rec = read_recording(final)
        assert rec.n_ticks == ticks, name
        _assert_written(rec.q, data["q"][:ticks])
        assert [e["kind"] for e in rec.events] == ["info"]
        with open(final, "rb") as f:
            assert len(list(NonSeekingReader(f, validate_crcs=True).iter_messages())) == sum(summarize(final).values())
    with pytest.raises(RecordingError, match="unfinished"):
        recover_recording(tmp_path / "whole" / "teach.mcap")
    recorder.close()


def _foxglove_readable(schema: dict, where: str) -> None:
    """The rules of Foxglove's JSON Schema reader: objects with properties, one type per field."""
    assert schema.get("type") == "object" and isinstance(schema.get("properties"), dict), where
    for name, field in schema["properties"].items():
        kind = field.get("type")
        if kind is None and all("const" in choice for choice in field.get("oneOf", [{}])):
            continue  # an enumeration, as Foxglove's own published schemas (foxglove.SceneUpdate) write them
        assert kind in ("boolean", "string", "number", "integer", "object", "array"), f"{where}.{name}: {kind}"
        if kind == "object":
            _foxglove_readable(field, f"{where}.{name}")
        if kind == "array":
            item = field["items"]
            assert item.get("type") in ("boolean", "string", "number", "integer", "object"), f"{where}.{name}[]"
            if item["type"] == "object":
                _foxglove_readable(item, f"{where}.{name}[]")


def test_schemas_are_readable_by_foxglove():
    """Every schema follows the rules of Foxglove's JSON Schema reader (single types, objects with properties)."""
    for name, schema in SCHEMAS.items():
        _foxglove_readable(schema, name)


def test_vectorised_reading_equals_json_decoding(tmp_path):
    """The fixed-width fast path of read_recording gives exactly what json.loads gives, null and large values included."""
    n = 1100
    data = _ticks(n)
    data["q"][3, 2] = np.nan
    data["tau"][600:620, 1] = [1234.5678901234, -98765.4321, 3.2e7, -5e15, 1e300] * 4  # slow-path numbers
    data["wrenches"][700, 0, :] = np.inf
    data["qd"][800, :] = -0.0
    path = tmp_path / "teach.mcap"
    _write(path, n, data, params=RecordingParams(flush_every_s=0.3))
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        messages = {}
        for _, channel, message in make_reader(f).iter_messages():
            messages.setdefault(channel.topic, []).append(message.data)
    fast_paths_used = 0
    for topic, payloads in messages.items():
        decoded = [_strict_json(p) for p in payloads]
        fast = fixed_width_numbers(payloads)
        if topic in ("/keyframes", "/events"):
            continue
        if fast is None:
            continue  # e.g. a chunk whose numbers need an exponent: json.loads is used, still correct
        fast_paths_used += 1
        leaves, values = fast
        for j, leaf in enumerate(leaves):
            expected = []
            for m in decoded:
                for key in leaf:
                    m = m[key]
                expected.append(np.nan if m is None else float(m))
            np.testing.assert_array_equal(values[:, j], np.array(expected), err_msg=f"{topic} {leaf}")
    assert fast_paths_used >= 7
    assert summary.statistics.chunk_count == math.ceil(n / 150)
    rec = read_recording(path)
    _assert_written(rec.tau, data["tau"])
    _assert_written(rec.qd, data["qd"])


def test_other_json_renderings_are_read_too(tmp_path):
    """Messages written by another tool (json.dumps, other whitespace) decode through json.loads to the same arrays."""
    n = 40
    data = _ticks(n)
    reference = tmp_path / "teach.mcap"
    _write(reference, n, data)
    foreign = tmp_path / "foreign.mcap"
    with open(reference, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        with open(foreign, "wb") as out:
            writer = Writer(out)
            writer.start()
            ids = {}
            for channel in summary.channels.values():
                schema = summary.schemas[channel.schema_id]
                ids[channel.id] = writer.register_channel(
                    channel.topic, "json", writer.register_schema(schema.name, schema.encoding, schema.data))
            for _, channel, message in reader.iter_messages():
                body = json.loads(message.data)
                writer.add_message(ids[channel.id], message.log_time, json.dumps(body, indent=1).encode(),
                                   message.publish_time)
            writer.finish()
    a, b = read_recording(reference), read_recording(foreign)
    for name in ("time_s", "q", "qd", "tau", "tcp_position", "tcp_quaternion_xyzw", "tf_poses"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in WRENCH_NAMES:
        np.testing.assert_array_equal(a.wrenches[name], b.wrenches[name])
