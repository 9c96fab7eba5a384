"""MCAP recording of every control tick: the teach session writes OUT/teach.mcap, the replay OUT/replay.mcap.

Modules, in the order of the data:
- channels: channel names, JSON Schemas, `ChannelSpec`, `TEACH_CHANNELS`, `replay_channels()`, `RecordingParams`;
- encoding: a whole chunk of numbers to fixed-width JSON at once (vectorised), message templates;
- writer: the `Recorder` (per tick into buffers, one chunk per flush, a writer thread compresses and writes);
- framing: MCAP records the recorder writes itself (chunk head, summary section, footer);
- recovery: `recover_recording(NAME.part)` finishes a recording whose process died;
- reader: `read_recording` decodes a file back into numpy arrays; `summarize` counts the messages per channel.
- scene: the /scene channel's foxglove.SceneUpdate messages (the cell's geoms, the program's path and poses);
- live: `LiveView`, the same channels served to the Foxglove app while teaching (`wtp teach --live`);
- layout: the Foxglove layout shipped beside it (foxglove_layout.json).

Channels (topic, schema, rate, content). Teach uses `TEACH_CHANNELS`, replay `replay_channels()`:

==============================  ========================  ==========  =====================================================
topic                           schema                    rate        content
==============================  ========================  ==========  =====================================================
/tf                             foxglove.FrameTransforms  tf_rate_hz  world -> link1..link7, ft_sensor, tcp (for viewing; 50 Hz)
/tcp                            foxglove.PoseInFrame      every tick  TCP pose in `world` [m], quaternion x, y, z, w
/joint_states                   wtp.JointState            every tick  position = measured q [rad], velocity = estimated qd
                                                                      [rad/s], effort = servo torque [N m]
/joint_reference                wtp.JointState            every tick  the reference the servo tracked for the tick's instant
                                                                      (sent the tick before; the first: the start, at rest):
                                                                      position q_ref [rad], velocity qd_ref [rad/s], effort
                                                                      empty in teach, qdd_ref [rad/s^2] in replay
/wrench/raw                     wtp.Wrench                every tick  sensor reading: wrench the tool exerts on the sensor
/wrench/noncontact              wtp.Wrench                every tick  estimated non-contact wrench V phi (same convention)
/wrench/contact                 wtp.Wrench                every tick  operator's wrench on the tool, after the threshold
/wrench/contact_unthresholded   wtp.Wrench                every tick  operator's wrench on the tool, before the threshold
/wrench/operator_truth          wtp.Wrench                every tick  the simulator's true operator wrench on the tool
/keyframes                      wtp.Keyframe              event       significant pose: index, kind stop|via|mark, label, q, tcp
/events                         wtp.Event                 event       kind (stop, tare, fault, limit, info, ...), message, data
/scene                          foxglove.SceneUpdate      start, end  the cell from the model's geoms, frame-locked to /tf frames
                                                                      (start); the taught path and the labelled stops and
                                                                      vias (teach: at the end; replay: at the start)
/tcp_reference (replay)         foxglove.PoseInFrame      every tick  TCP reference pose in `world`
==============================  ========================  ==========  =====================================================

Every wrench is [fx, fy, fz, tx, ty, tz] in [N, N m] at the ft_sensor origin in ft_sensor axes
(`frame_id` "ft_sensor"). Sign conventions (see wtp.cell.sensor): raw and noncontact are the wrench the
tool exerts on the sensor; contact, contact_unthresholded and operator_truth are the operator's
wrench on the tool, so that contact - operator_truth is the estimation error.

Conventions of the file:
- MCAP, zstd chunk compression (one chunk per flush), JSON messages (`message_encoding` "json") with
  JSON Schemas (schema encoding "jsonschema"); Foxglove's schemas where one exists, so the file
  opens in Foxglove. Log time = publish time = message timestamp = simulation time [ns] (a session
  starts at t = 0).
- Numbers: every float is written in fixed point with 9 decimal places, right-aligned in a field
  of 16 characters (wider in a chunk that holds |x| >= 1e5; JSON allows the spaces), so a value
  read back differs from the recorded one by at most 5e-10 + 2e-16 |x| (SI units: 0.5 nm,
  0.5 nrad, 0.5 nN). |x| < 1000 is formatted vectorised, larger values by Python's "%.9f".
  JSON has no NaN or infinity: non-finite numbers are written as `null` and read back as NaN.
- File safety: the recorder writes `NAME.part` beside the final name and renames it atomically on
  `close()`; used as a context manager it also closes (flushes, writes the MCAP summary, renames)
  when the block raises, KeyboardInterrupt included. A crash that kills the process leaves
  `NAME.part` without summary, missing at most the last one or two flush intervals;
  `recover_recording(NAME.part)` keeps its complete chunks and finishes it as NAME.

Use (from wtp.recording.writer import Recorder; the rest from channels and reader; teach passes q_reference=, qd_reference= to record (the session fills its rows with `record_row`), replay also qdd_reference=, tcp_reference=)::

    with Recorder(out / "teach.mcap", TEACH_CHANNELS, RecordingParams(tick_rate_hz=500)) as recorder:
        recorder.event("tare", "initial tare, tool on, at rest")
        while teaching:
            links = kinematics_rows() if recorder.tf_due else None  # (9, 7) x y z qx qy qz qw
            recorder.record(t, q, qd, tau, (tcp_p, tcp_q_xyzw), wrenches, links, q_reference=q_ref, qd_reference=qd_ref)
    recording = read_recording(out / "teach.mcap")
"""