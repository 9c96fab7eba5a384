"""The report's offline re-run estimates the motion as the session did (wtp.control.offline.session_motion): teach.mcap
records the reference the servo tracked each tick (/joint_reference), the command-based and the reference estimates
are re-run on it, and a recording without it falls back to the Kalman estimate, saying so (compensation.offline_motion).

Random tools and scripts (seeded), short sessions; the controller's own estimates, tapped tick by tick, are the oracle."""

import numpy as np
import pytest
import tomli_w

from randomized import random_tool_toml
from wtp.control.offline import session_motion
from wtp.control.servo_model import load_servo_model
from wtp.recording.channels import TEACH_CHANNELS
from wtp.recording.reader import read_recording
from wtp.report.build import build_report
from wtp.teach.scenario import scenario_from_dict
from wtp.teach.session import TeachSession

ROUNDING = 5e-10
"""The recording's number format: 9 decimals (|error| <= 5e-10 + 2e-16 |x|)."""


def _random_program(tmp_path, rng, index: int, motion: str) -> dict:
    """A random tool (0.2-7 kg) moved, pushed and let go: ~1.5 s with the settling."""
    tool = tmp_path / f"tool{index}.toml"
    tool.write_text(random_tool_toml(rng, f"random{index}"))
    push = rng.uniform(-1.0, 1.0, 3)
    return {"format": 1, "name": f"offline{index}", "tool": str(tool), "seed": int(rng.integers(1000)),
            "teach": {"motion": motion},
            "encoder": {"noise_std_rad": float(rng.choice([0.0, rng.uniform(1e-7, 1e-6)]))},
            "steps": [{"action": "move", "offset_m": rng.uniform(-0.05, 0.05, 3).tolist(), "duration_s": 0.6},
                      {"action": "push", "force_N": (rng.uniform(3.0, 8.0) * push / np.linalg.norm(push)).tolist(),
                       "at": "tcp", "duration_s": 0.3},
                      {"action": "release", "duration_s": 0.3}]}


class _Tap:
    """Wraps a session's Controller.step: per tick the reference in effect (the inversion's q, qd before the step),
    the measured joints, and the sensor-frame motion the step's compensation used (a, alpha, omega, g)."""

    def __init__(self, controller):
        self.controller, self.step = controller, controller.step
        self.q_ref, self.qd_ref, self.q, self.motion = [], [], [], []
        controller.step = self

    def __call__(self, measurement):
        ik = self.controller.ik
        self.q_ref.append(ik.q.copy())
        self.qd_ref.append(ik.qd.copy())
        self.q.append(np.array(measurement.q, dtype=float))
        command = self.step(measurement)
        source = self.controller.motion_source
        self.motion.append(np.concatenate([source.a_S, source.alpha_S, source.omega_S, source.g_S]))
        return command

    def arrays(self):
        return tuple(np.array(x) for x in (self.q_ref, self.qd_ref, self.q, self.motion))


def _stacked(out: dict) -> np.ndarray:
    return np.concatenate([out["a"], out["alpha"], out["omega"], out["g"]], axis=1)


def _teach(tmp_path, program: dict):
    """The program taught into tmp_path/NAME (its file written: the report reads the encoder model from it)."""
    path = tmp_path / f"{program['name']}.toml"
    path.write_text(tomli_w.dumps(program))
    session = TeachSession(scenario_from_dict(program, path))
    tap = _Tap(session.controller)
    folder = tmp_path / program["name"]
    result = session.run(folder)
    assert result.ended_by == "script"
    return session, folder, tap.arrays()


@pytest.mark.parametrize("seed", [21, 22])
def test_the_offline_motion_is_the_sessions_and_its_report_reproduces_the_session(tmp_path, seed):
    """Random tools, scripts, encoder noise; motion command, reference and kalman. Fed the session's exact inputs,
    session_motion gives the controller's motion bit for bit (command, reference; kalman, Pinocchio instead of the
    kernels, to 1e-9). teach.mcap's /joint_reference holds the reference the controller tracked each tick (its first
    row the start, at rest), to the recording's rounding; the report's offline re-run uses the session's source
    and reproduces the recorded estimate: the only difference left is the rounding of the recorded inputs, which
    the servo model's omega_n^2 amplifies for `command` (bounded below with that gain)."""
    rng = np.random.default_rng(seed)
    omega = load_servo_model().omega
    for index, motion in enumerate(("command", "reference", "kalman")):
        program = _random_program(tmp_path, rng, 10 * seed + index, motion)
        session, folder, (q_ref, qd_ref, q, tapped) = _teach(tmp_path, program)
        encoder = session.scenario.encoder
        source, exact = session_motion(session.kin_meas, session.dt, motion, q, q_ref, qd_ref, encoder)
        assert source == motion
        if motion == "kalman":
            np.testing.assert_allclose(_stacked(exact), tapped, rtol=0, atol=1e-9)
        else:
            np.testing.assert_array_equal(_stacked(exact), tapped)

        recording = read_recording(folder / "teach.mcap")
        assert recording.n_ticks == q.shape[0] and recording.qdd_reference is None
        for recorded, sent in ((recording.q_reference, q_ref), (recording.qd_reference, qd_ref)):
            assert np.all(np.abs(recorded - sent) <= ROUNDING + 2e-16 * np.abs(sent))
        np.testing.assert_array_equal(q_ref[0], session.start_q)
        np.testing.assert_array_equal(qd_ref[0], np.zeros(7))
        assert np.max(np.abs(q_ref[1:] - q_ref[0])) > 1e-3  # it moved: the reference is not the start held

        _, offline = session_motion(session.kin_meas, session.dt, motion, recording.q, recording.q_reference,
                                    recording.qd_reference, encoder)
        error = np.abs(_stacked(offline) - tapped)
        # the recorded reference is off by up to ROUNDING: command's acceleration (a, alpha) sees omega_n^2 times it
        gain = {"command": omega ** 2, "reference": 1.0 / session.dt ** 2, "kalman": 0.0}[motion]
        assert error.max() <= 20 * gain * ROUNDING + 1e-8, (motion, error.max(axis=0))

        report = build_report(folder).figures
        assert all(note.startswith("no replay yet") for note in report["notes"])  # the program read, no fallback
        compensation = report["compensation"]
        assert compensation["motion"] == compensation["offline_motion"] == motion
        bound = {"command": 1e-3, "reference": 1e-4, "kalman": 1e-8}[motion]
        assert compensation["offline_reproduces_recorded_max"] < bound, (motion, compensation)
        print(f"seed {seed} {motion}: offline motion vs session {error.max():.2e}, "
              f"reproduces {compensation['offline_reproduces_recorded_max']:.2e} N")


def test_a_recording_without_the_joint_reference_falls_back_to_kalman(tmp_path, monkeypatch):
    """teach.mcap as recorded before /joint_reference (the channel left out): a command session's report re-runs
    the Kalman estimate, says so (offline_motion "kalman", a note), and does not pretend to reproduce the session
    (the estimators differ by far more than the rounding); its offline figures are all there."""
    monkeypatch.setattr("wtp.teach.session.TEACH_CHANNELS",
                        tuple(spec for spec in TEACH_CHANNELS if spec.topic != "/joint_reference"))
    program = _random_program(tmp_path, np.random.default_rng(5), 1, "command")
    _, folder, _ = _teach(tmp_path, program)
    recording = read_recording(folder / "teach.mcap")
    assert recording.q_reference is None and "/joint_reference" not in recording.message_counts
    report = build_report(folder).figures
    compensation = report["compensation"]
    assert compensation["motion"] == "command" and compensation["offline_motion"] == "kalman"
    assert any("/joint_reference" in note and "Kalman" in note for note in report["notes"])
    assert compensation["offline_reproduces_recorded_max"] > 1e-3
    for mode in ("tare", "static", "full"):
        assert np.isfinite(compensation["offline"][mode]["force_error_rms_N"])


def test_unusable_references_fall_back_to_the_kalman_estimate():
    """References missing, of another shape than the joints, or not finite: session_motion runs the Kalman estimate
    (the same figures as asked for it), never a command estimate of NaN."""
    from wtp.model.robot import Kinematics
    from wtp.model.tool import load_tool

    kinematics = Kinematics(load_tool("hollow_cylinder"))
    rng = np.random.default_rng(3)
    q = kinematics.home + np.cumsum(rng.normal(scale=1e-4, size=(60, 7)), axis=0)
    _, kalman = session_motion(kinematics, 0.002, "kalman", q)
    broken = q.copy()
    broken[30, 2] = np.nan
    for motion in ("command", "reference"):
        for q_ref, qd_ref in ((None, None), (q[:, :6], q[:, :6]), (q[:-1], q[:-1]), (broken, np.zeros_like(q)),
                              (q, broken)):
            source, out = session_motion(kinematics, 0.002, motion, q, q_ref, qd_ref)
            assert source == "kalman"
            np.testing.assert_array_equal(_stacked(out), _stacked(kalman))
        assert session_motion(kinematics, 0.002, motion, q, q, np.zeros_like(q))[0] == motion


def test_the_report_uses_the_servo_model_the_session_ran_with(tmp_path, monkeypatch):
    """teach.mcap's metadata names the servo model of the command estimate; the report re-runs that one, not the
    shipped servo.toml of the day (here a session taught with a model 20 % faster, as if servo.toml were
    re-identified since): it still reproduces the session, where the shipped model would be off by far more."""
    from wtp.control.servo_model import ServoModel

    shipped = load_servo_model()
    taught_with = ServoModel(shipped.natural_hz * 1.2, shipped.damping_ratio * 0.9)
    with monkeypatch.context() as patch:
        patch.setattr("wtp.control.controller.load_servo_model", lambda: taught_with)
        session, folder, (q_ref, qd_ref, q, tapped) = _teach(
            tmp_path, _random_program(tmp_path, np.random.default_rng(8), 2, "command"))
    recording = read_recording(folder / "teach.mcap")
    assert float(recording.metadata["servo_natural_hz"]) == taught_with.natural_hz
    assert float(recording.metadata["servo_damping_ratio"]) == taught_with.damping_ratio
    compensation = build_report(folder).figures["compensation"]
    assert compensation["offline_motion"] == "command"
    assert compensation["offline_reproduces_recorded_max"] < 1e-3
    _, shipped_motion = session_motion(session.kin_meas, session.dt, "command", q, q_ref, qd_ref,
                                       session.scenario.encoder, shipped)
    assert np.abs(_stacked(shipped_motion) - tapped).max() > 1e-2
