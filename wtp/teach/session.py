"""A teach session: the operator walks the arm through a program; every tick is recorded.

The session wires a plant (the simulated cell, wtp.cell.sim.Cell), the operator's hand, the
controller (wtp.control.controller.Controller: one `step` per 500 Hz tick) and the recorder:

  plant.read() -> controller.step(measurement) -> plant.write(command) -> the operator's hand
  feels the tool (the simulator's truth) and acts on it -> record the tick -> plant.advance().

Before the script the arm rests `settle_s` hands off and the controller tares the sensor with the
tool on (eq. 8-10; in mode `none` it was zeroed before the tool was mounted). On a fault (a sensor's,
or the arm overpowered: wtp.control.ik) the arm stops and holds on its brakes (`Plant.brake`), and
the session ends after `HOLD_AFTER_FAULT_S`, keeping what was taught before the fault.
On Ctrl-C the session also ends cleanly: the recording is closed and program.json written. If the
simulation diverges (wtp.cell.sim), the session stops at that tick and keeps what was recorded
before it (ended_by "diverged", a "diverged" fault event).
"""

from __future__ import annotations

import gc
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import mujoco
import numpy as np
import pinocchio as pin

from wtp.control.compensation import CompensationMode
from wtp.control.controller import REST_SPEED_M_S, TARE_WINDOW_S, Command, Controller, ControllerParams, Event
from wtp.files import FolderLock, new_run_id, output_folder, write_json_atomic
from wtp.jit import compile_seconds, prepare
from wtp.teach.keyframes import PathBounds, extract_significant_poses
from wtp.teach.program import TaughtProgram, write_program
from wtp.teach.tick_log import RECORDED_FIELDS, SessionLog, fill_tick, recorded_offsets
from wtp.operators.hand import HandCommand
from wtp.operators.scripted import ScriptedOperator
from wtp.teach.script_targets import script_figures
from wtp.teach.vibration import band_motion_m, hands_off_at_rest, peak_tcp_motion, vibration_rms_um
from wtp.recording.channels import TEACH_CHANNELS, RecordingParams
from wtp.recording.writer import Recorder
from wtp.model.robot import Kinematics
from wtp.names import JOINT_NAMES, TF_FRAMES, WRENCH_NAMES
from wtp.recording.scene import cell_scene, program_scene
from wtp.errors import SimulationDiverged
from wtp.teach.outputs import claim_teach_folder
from wtp.teach.scenario import Scenario, check_setup, load_program_tools
from wtp.teach.start_pose import start_pose
from wtp.teach.threshold import dead_band_warning, threshold_figures
from wtp.signals import deferred_interrupts
from wtp.cell.sim import Cell, SimParams

__all__ = ["HOLD_AFTER_FAULT_S", "REST_SPEED_M_S", "TARE_WINDOW_S", "SessionLog", "TeachResult", "TeachSession"]

HOLD_AFTER_FAULT_S = 0.5
REST_SPAN_S = 0.02
"""The TCP rests after a release when it moved under REST_SPEED_M_S (the controller's) over this span [s]."""
STOP_MAX_S = 0.6
"""Longest stop [s] after a release at speed (0.5 m/s at the joints' acceleration limits: ~0.3 s)."""
_SITE = int(mujoco.mjtObj.mjOBJ_SITE)
PROGRESS_EVERY_TICKS = 25  # progress callbacks (a terminal display) every 50 ms of simulation
LOG_ROWS_AT_START = 60 * 500  # the in-memory log starts with a minute of ticks and doubles as needed


@dataclass
class TeachResult:
    """What a session produced and measured."""

    out_dir: Path
    program_path: Path | None
    mcap_path: Path | None
    summary: dict
    ended_by: str  # "script", "fault", "interrupt", "operator", "diverged"
    signum: int | None = None  # the signal that ended an interrupted session
    run_id: str | None = None  # the identity written into every output
    diverged: str | None = None  # what the simulator said when it diverged


class TeachSession:
    """Builds the cell, the controller and the operator for a program; `run` teaches and records.

    Args:
        scenario: the teach program.
        compensation, motion, seed: override the program's settings when given.
        operator_factory: builds the operator from the session (default: the program's script).
    """

    def __init__(self, scenario: Scenario, compensation: str | None = None, motion: str | None = None,
                 seed: int | None = None, operator_factory: Callable | None = None):
        self.scenario = scenario
        self.mode = CompensationMode(compensation or scenario.teach.compensation)
        self.motion = motion or scenario.teach.motion
        self.seed = scenario.seed if seed is None else seed
        self.tool, self.true_tool = load_program_tools(scenario)
        self.params = SimParams(sensor=scenario.sensor, encoder=scenario.encoder, seed=self.seed)
        self.dt = self.params.control_dt
        self.cell = Cell(self.true_tool, self.params)  # the plant (wtp.cell.plant.Plant)
        self.kin_meas = Kinematics(self.tool)  # at the measured joints (recording)
        start_q, chosen = start_pose(scenario.teach.start_q, scenario.safety, self.kin_meas)
        self.start_q = np.array(start_q, dtype=float)
        self.warnings = check_setup(scenario, self.kin_meas, self.start_q)  # for the operator, before the session
        if chosen is not None:
            self.warnings.insert(0, f"{scenario.source}: {chosen}")
        dead_band = dead_band_warning(self.tool, self.kin_meas, self.start_q, self.mode.value,
                                      scenario.teach.adaptive_threshold, scenario.teach.f_min)
        if dead_band is not None:
            self.warnings.append(dead_band)
        self.cell.reset(self.start_q)
        teach = scenario.teach
        self.controller = Controller(self.tool, ControllerParams(
            dt_s=self.dt, compensation=self.mode, motion=self.motion, f_min=teach.f_min,
            adaptive_threshold=teach.adaptive_threshold, settle_s=teach.settle_s, admittance=scenario.admittance,
            safety=scenario.safety, encoder=scenario.encoder,
            sensor_bias=self.cell.sensor.bias_at(0.0)),  # mode none: zeroed before the tool was mounted
            self.start_q)
        tool = self.tool
        self.tcp_to_grasp = tool.tcp_sensor_rotation.T @ (tool.grasp_sensor_position_m - tool.tcp_sensor_position_m)
        self.settle_s = teach.settle_s
        self.operator = (operator_factory or self._scripted_operator)(self)
        data, model = self.cell.data, self.cell.model
        tcp_site, self._grasp_site = model.site("tcp").id, model.site("grasp").id
        # views into MjData (the simulator's truth: the hand feels the real tool)
        self._hand_views = (data.site_xmat[tcp_site].reshape(3, 3), data.site_xpos[tcp_site],
                            data.site_xpos[self._grasp_site])
        velocity = np.zeros(6)  # [angular; linear], world axes
        self._grasp_velocity = (velocity, velocity[3:], velocity[:3])  # and its linear and angular views
        self._command: Command = self.controller.command
        self.recorder: Recorder | None = None
        self.diverged: str | None = None
        self.live = None  # a wtp.recording.live.LiveView, set by `wtp teach --live`
        self._wrenches = np.zeros((len(WRENCH_NAMES), 6))
        self._link_poses = np.zeros((len(TF_FRAMES), 7))
        self._tf_frame_ids = [self.kin_meas.model.getFrameId(name) for name in TF_FRAMES]
        self._tcp_frame_id = self.kin_meas.frame_ids["tcp"]
        self._recorder_row = np.zeros(0)  # the tick's row of teach.mcap (`fill_tick`), sized when recording
        # the joint reference for the coming tick's instant (/joint_reference): where the controller starts
        self._reference = np.stack([self._command.q, self._command.qd])
        self._recorded_offsets = np.zeros(len(RECORDED_FIELDS), dtype=np.int64)

    @property
    def stability(self):
        """The controller's predicted loop margin (wtp.control.stability.LoopMargin, or None)."""
        return self.controller.stability

    @property
    def compensator(self):
        """The controller's compensator (its F_c, F_th buffers)."""
        return self.controller.compensator

    @staticmethod
    def _scripted_operator(session: TeachSession) -> ScriptedOperator:
        return ScriptedOperator(session.scenario.steps, session.scenario.hand, session.tcp_to_grasp, start_time_s=session.settle_s)

    def expected_duration_s(self) -> float:
        return self.settle_s + self.scenario.script_duration_s

    def run(self, out_dir: Path | None = None, on_tick: Callable[[float], None] | None = None,
            max_duration_s: float | None = None, replace: bool = False) -> TeachResult:
        """Teach until the script ends (or a fault, Ctrl-C, SIGTERM, SIGHUP); write OUT/program.json and the recording.

        OUT is locked for the session; if it holds an earlier session, `replace` says whether to
        remove it first or refuse (wtp.teach.outputs).
        """
        duration = max_duration_s or self.expected_duration_s() + 1.0
        log = SessionLog(min(int(duration / self.dt) + 2, LOG_ROWS_AT_START))
        self.log = log  # kept for inspection after the run (tests, studies)
        marks: list[tuple[float, str | None]] = []
        events: list[dict] = []
        mcap_path = None
        lock = None
        self.run_id = new_run_id()
        self._signum = None
        with deferred_interrupts() as interrupts:  # a signal ends the session at a tick's end, never inside one
            try:
                if out_dir is not None:
                    lock = FolderLock(output_folder(out_dir), "teach")
                    claim_teach_folder(out_dir, replace)
                    mcap_path = out_dir / "teach.mcap"
                    self.recorder = Recorder(mcap_path, TEACH_CHANNELS, RecordingParams(tick_rate_hz=1.0 / self.dt),
                                             metadata=self._metadata())
                    self.recorder.scene(cell_scene(self.cell.model), t=0.0)
                    self._recorder_row, self._recorded_offsets = self._recorder_row_layout(self.recorder)
                self._bind_tick_sources()
                self._prepare_kernels(log)
                gc.collect()
                gc.freeze()  # the set-up's objects leave the collector's generations: shorter pauses in the loop
                wall_start = time.perf_counter()
                self._compile_seconds_at_start = compile_seconds()
                return self._teach(out_dir, mcap_path, log, marks, events, duration, wall_start, on_tick,
                                   interrupts)
            except BaseException:  # a session that fails keeps its recording as teach.mcap.part, for `wtp recover`
                if self.recorder is not None:  # (never a teach.mcap without its program.json)
                    self.recorder.path = self.recorder.part_path
                raise
            finally:
                gc.unfreeze()
                try:
                    if self.recorder is not None:
                        self.recorder.close()
                        self.recorder = None
                finally:
                    if lock is not None:
                        lock.release()

    def _teach(self, out_dir, mcap_path, log, marks, events, duration, wall_start, on_tick,
               interrupts: list) -> TeachResult:
        """The tick loop, then the outputs (the caller closes the recording, whatever happens).

        `interrupts` fills when SIGINT arrives; the loop checks it at each tick's end, so the
        log, the recording and the marks always end on the same whole tick (one at least).
        """
        ended_by = "script"
        plant, controller = self.cell, self.controller
        braked = False
        try:
            while True:
                measurement = plant.read()
                t = measurement.time_s
                if t >= duration:
                    break
                tick_start = time.perf_counter_ns()
                command = controller.step(measurement)
                tick_us = (time.perf_counter_ns() - tick_start) / 1e3
                plant.write(command)
                if command.brake and not braked:  # a fault: stop and hold, on the brakes
                    plant.brake()
                    braked = True
                hand = self._operate(t)
                self._record(log, t, hand, tick_us, controlling=command.controlling)
                if command.events:
                    self._events(events, command.events)
                if hand.mark is not None:
                    marks.append((t, hand.mark or None))
                    self._event(events, t, "mark", f"pose marked {hand.mark!r}")
                    if self.recorder is not None:
                        R, p = self.kin_meas.pose("tcp")
                        self.recorder.keyframe(len(marks) - 1, "mark", measurement.q,
                                               (p, pin.Quaternion(R).coeffs()), label=hand.mark, t=t)
                controller.request_hold(hand.taring)
                if hand.tare:
                    self._events(events, controller.request_retare())
                try:
                    plant.advance()
                except SimulationDiverged as diverged:
                    self._event(events, t, "fault", str(diverged), "diverged")
                    ended_by, self.diverged = "diverged", str(diverged)
                    break
                if on_tick is not None and log.n % PROGRESS_EVERY_TICKS == 0:
                    on_tick(plant.time)
                if hand.done:
                    ended_by = self.operator.end_reason
                    break
                if controller.fault_time_s is not None and t - controller.fault_time_s >= HOLD_AFTER_FAULT_S:
                    ended_by = "fault"
                    break
                if interrupts:
                    ended_by = "interrupt"
                    self._signum = interrupts[0]
                    break
        except KeyboardInterrupt:  # only where SIGINT could not be deferred (a session outside the main thread)
            ended_by = "interrupt"
        finally:
            close = getattr(self.operator, "close", None)
            if close is not None:
                close()
        return self._finish(out_dir, mcap_path, log, marks, events, wall_start, ended_by)

    def _finish(self, out_dir, mcap_path, log, marks, events, wall_start, ended_by) -> TeachResult:
        """Summary, significant poses, program.json and teach.json, keyframes into the recording."""
        # the limit episodes still open; an episode is reported when it ends, at its start
        self._events(events, self.controller.finish(float(log.time_s[log.n - 1]) if log.n else 0.0))
        events.sort(key=lambda e: e["time_s"])
        compiling = compile_seconds() - self._compile_seconds_at_start  # a first run after an install
        wall = time.perf_counter() - wall_start - compiling
        summary = self._summary(log, events, marks, wall, ended_by)
        summary["compile_s"] = compiling
        program_path = None
        if out_dir is not None:
            program_path = out_dir / "program.json"
            program = self._taught_program(log, marks, summary)
            summary["poses"] = len(program.poses)
            for pose in program.poses:
                self.recorder.keyframe(pose.index, pose.kind, pose.q, (pose.tcp_position_m, pose.tcp_quaternion_xyzw),
                                       label=pose.label or "", t=pose.time_s)
            # the path is known only now: a second SceneUpdate, at the session's end
            end_s = float(log.view("time_s")[-1])
            taught = program_scene(log.view("tcp_position"), program.poses, "taught TCP path", end_s)
            self.recorder.scene(taught, t=end_s)
            if self.live is not None:
                self.live.add_scene_entities(taught["entities"])
            write_program(program_path, program)
            write_json_atomic(out_dir / "teach.json", {"run_id": self.run_id, **summary})
        return TeachResult(out_dir=out_dir, program_path=program_path, mcap_path=mcap_path, ended_by=ended_by,
                           summary=summary, signum=self._signum, run_id=self.run_id, diverged=self.diverged)

    def _taught_program(self, log: SessionLog, marks, summary: dict) -> TaughtProgram:
        """The significant poses of what was taught: from the end of the settling time on, up to a fault (what the
        arm did after it, stopping on its brakes or pushed by a hand it could not hold, was not taught)."""
        times = log.view("time_s")
        start = int(np.searchsorted(times, self.settle_s - 1e-9))
        start = min(start, max(log.n - 1, 0))
        fault_s = self.controller.fault_time_s
        end = log.n if fault_s is None else max(int(np.searchsorted(times, fault_s, side="right")), start + 1)
        fk = lambda q: self.kin_meas.frame_pose(q, "tcp")[1]  # noqa: E731
        t = times[start:end]
        marks = [(time_s, label) for time_s, label in marks if t[0] <= time_s <= t[-1]]
        sc = self.scenario
        limits = self.kin_meas.limits
        poses, extraction = extract_significant_poses(
            t, log.view("q")[start:end], log.view("tcp_position")[start:end],
            log.view("tcp_quaternion_xyzw")[start:end], marks, fk=fk,
            bounds=PathBounds.of(sc.safety, limits.position_lower, limits.position_upper))
        return TaughtProgram(
            poses=tuple(poses), joint_names=JOINT_NAMES, teach_duration_s=float(t[-1] - t[0]),
            tool={"name": self.tool.name, "file": self._tool_file, "mass_kg": self.tool.mass_kg,
                  "true_mass_kg": self.true_tool.mass_kg, **({"toml": self.tool.text} if self.tool.text else {})},
            settings={"program": str(Path(sc.source).resolve()), "program_as_given": sc.source,
                      "program_name": sc.name, "compensation": self.mode.value,
                      "motion": self.motion, "seed": self.seed, "control_dt_s": self.dt,
                      "start_q": self.start_q.tolist(),
                      "admittance": {"mass": sc.admittance.mass.tolist(), "damping": sc.admittance.damping.tolist(),
                                     "input_filter_hz": sc.admittance.input_filter_hz.tolist()},
                      "ended_by": summary["ended_by"]},
            extraction=extraction, run_id=self.run_id)

    def _event(self, events: list[dict], t: float, kind: str, message: str, code: str | None = None,
               data: dict | None = None) -> None:
        """Keep an event for the summary and write it to /events (data: a limit episode's duration, peak...)."""
        event = {"time_s": t, "kind": kind, "message": message}
        if code is not None:
            event["code"] = code
        if data:
            event.update(data)
        events.append(event)
        if self.recorder is not None:
            self.recorder.event(kind, message, {"code": code, **(data or {})} if code else None, t=t)

    def _events(self, events: list[dict], new: tuple[Event, ...] | list[Event]) -> None:
        """The controller's events (`Event`) into the summary's list and /events."""
        for event in new:
            self._event(events, event.time_s, event.kind, event.message, event.code, event.data)

    def _operate(self, t: float) -> HandCommand:
        """The operator's hand feels the real tool (simulator truth) and acts on it."""
        cell, (velocity, linear, angular) = self.cell, self._grasp_velocity
        mujoco.mj_objectVelocity(cell.model, cell.data, _SITE, self._grasp_site, velocity, 0)
        R_tcp, p_tcp, p_grasp = self._hand_views
        hand = self.operator.update(t, R_tcp, p_tcp, p_grasp, linear, angular)
        self.cell.set_operator_wrench(hand.force_W, hand.torque_W)
        return hand

    def _record(self, log: SessionLog, t: float, hand: HandCommand, tick_us: float, controlling: bool) -> None:
        """The tick into the log and teach.mcap (the kinematics are at the measured joints)."""
        i = log.next_row()
        kin, q_measured = self.kin_meas, self._q_measured
        pin.framesForwardKinematics(kin.model, kin.data, q_measured)  # kin.update: /tf reads it too
        tcp = kin.data.oMf[self._tcp_frame_id]
        fill_tick(i, *log.columns, t, tick_us, hand.hands_on, controlling, self._command.min_singular_value,
                  q_measured, tcp.rotation, tcp.translation, *self._tick_sources)
        log.n += 1
        rec = self.recorder
        if rec is not None:
            link_poses = kin.fill_poses(self._tf_frame_ids, self._link_poses) if rec.tf_due else None
            rec.record_row(t, self._recorder_row, link_poses)
        if self.live is not None and self.live.due():
            self._publish_live(t, log.tcp_position[i], log.tcp_quaternion_xyzw[i])

    def _bind_tick_sources(self) -> None:
        """The buffers `_record` reads every tick (the plant's, the controller's, the truth, the recorder's row)."""
        cell, command, truth = self.cell, self._command, self.cell.truth
        self._q_measured = cell.q_measured
        self._tick_sources = (command.qd_estimate, cell.actuator_torques(), cell.ft_reading, command.F_nc, command.F_c,
                              command.F_c_unthresholded, self.compensator.F_th, truth.operator_S, truth.q, truth.qd,
                              self._hand_views[1], self._reference, command.q, command.qd, self._recorder_row,
                              self._recorded_offsets)

    def _prepare_kernels(self, log: SessionLog) -> None:
        """Load the kernels of `_operate` and `_record` before the first tick, as the controller and the cell
        load theirs when they are made (wtp.jit.prepare)."""
        tcp = self.kin_meas.data.oMf[self._tcp_frame_id]
        prepare(fill_tick, 0, *log.columns, 0.0, 0.0, False, False, 1.0, self._q_measured, tcp.rotation,
                tcp.translation, *self._tick_sources)
        self.kin_meas.prepare_fill_poses(self._link_poses)
        prepare_operator = getattr(self.operator, "prepare", None)
        if prepare_operator is not None:
            _, linear, angular = self._grasp_velocity
            prepare_operator(*self._hand_views, linear, angular)

    @staticmethod
    def _recorder_row_layout(recorder: Recorder) -> tuple[np.ndarray, np.ndarray]:
        """A row buffer for `recorder.record_row` and where `fill_tick` puts each recorded field in it."""
        unknown = set(recorder.row_layout) - set(RECORDED_FIELDS)
        if unknown:
            raise ValueError(f"the teach recording has fields the session does not fill: {sorted(unknown)}")
        return recorder.new_row(), recorded_offsets(recorder.row_layout)

    def _fill_wrenches(self) -> np.ndarray:
        """The tick's wrenches in WRENCH_NAMES order (raw, noncontact, contact, unthresholded, truth), a buffer."""
        w, command = self._wrenches, self._command
        w[0] = self.cell.ft_reading
        w[1] = command.F_nc
        w[2] = command.F_c
        w[3] = command.F_c_unthresholded
        w[4] = self.cell.truth.operator_S
        return w

    def _publish_live(self, t: float, p_tcp: np.ndarray, quaternion_xyzw: np.ndarray) -> None:
        """One tick to the live view (`wtp teach --live`; the kinematics are at the measured joints)."""
        link_poses = self.kin_meas.fill_poses(self._tf_frame_ids, self._link_poses)
        self.live.publish(t, self.cell.q_measured, self._command.qd_estimate, self.cell.actuator_torques(), p_tcp,
                          quaternion_xyzw, self._fill_wrenches(), link_poses)

    @property
    def _tool_file(self) -> str:
        """The tool file as an absolute path: replay, report and recover find it from any working folder."""
        return str(Path(self.tool.source).resolve())

    def _metadata(self) -> dict:
        sc = self.scenario
        metadata = {"run_id": self.run_id, "program": str(Path(sc.source).resolve()), "name": sc.name,
                    "tool": self._tool_file, "compensation": self.mode.value, "motion": self.motion,
                    "seed": str(self.seed), "control_dt_s": str(self.dt),
                    "start_q": json.dumps(self.start_q.tolist())}  # where the arm started [rad]: recover keeps it
        commanded = self.controller.commanded
        if commanded is not None:  # the servo model the motion estimate ran with: the report's offline re-run uses it
            metadata.update(servo_natural_hz=repr(commanded.servo.natural_hz),
                            servo_damping_ratio=repr(commanded.servo.damping_ratio))
        return metadata

    def hold_drift_mm(self, log: SessionLog) -> tuple[float | None, float | None]:
        """(drift, stop) [mm] over the program's hands-off (`release`) steps of 1 s or more, the largest of each.

        The stop: how far the TCP went from where the hands let go until it came to rest (its speed
        under REST_SPEED_M_S, 2 mm/s, over REST_SPAN_S; let go while moving, the arm stops at its joints'
        acceleration limits, tens of mm at brisk speeds). The drift: the largest distance from where
        it came to rest, until the step's end. The rest is looked for from 0.1 s after the release and
        at most STOP_MAX_S after it: an arm not at rest by then is drifting (a tool left uncompensated
        falls), and its drift is measured from 0.1 s after the release, as a stop of that first 0.1 s.
        (None, None) when the program has no such step.
        """
        if not isinstance(self.operator, ScriptedOperator):
            return None, None
        t, p = log.view("time_s"), log.view("tcp_position")
        start, drifts, stops = self.settle_s, [], []
        span = max(1, int(round(REST_SPAN_S / self.dt)))
        for step in self.scenario.steps:
            duration = step.duration_s if step.action in ("move", "hold", "release", "push", "tare") else 0.0
            if step.action == "release" and duration >= 1.0:
                window = np.flatnonzero((t >= start) & (t <= start + duration))
                if window.size > span + 1:
                    path = p[window]
                    speed = np.full(window.size, np.inf)
                    speed[span:] = np.linalg.norm(path[span:] - path[:-span], axis=1) / (span * self.dt)
                    since = t[window] - start
                    resting = np.flatnonzero((since >= 0.1) & (speed < REST_SPEED_M_S) & (since <= STOP_MAX_S))
                    rest = int(resting[0]) if resting.size else int(np.searchsorted(since, 0.1))
                    stops.append(1e3 * float(np.max(np.linalg.norm(path[:rest + 1] - path[0], axis=1))))
                    drifts.append(1e3 * float(np.max(np.linalg.norm(path[rest:] - path[rest], axis=1))))
            start += duration
        return (max(drifts), max(stops)) if drifts else (None, None)

    def _summary(self, log: SessionLog, events, marks, wall_s: float, ended_by: str) -> dict:
        n = log.n
        moving = log.view("hands_on") & log.view("controlling")
        err = log.view("contact_error")[moving]
        drift, stop = self.hold_drift_mm(log)
        sim_s = n * self.dt
        ticks = log.view("tick_us")
        speed, acceleration = peak_tcp_motion(log.view("time_s"), log.view("tcp_position"))
        limits, q_true = self.cell.limits, log.view("q_true")
        limit_distance = np.minimum(limits.position_upper - q_true, q_true - limits.position_lower)
        controlling = log.view("controlling")
        t_run, p_run = log.view("time_s")[controlling], log.view("tcp_position")[controlling]
        band = band_motion_m(t_run, p_run)
        hands_on = log.view("hands_on")[controlling]
        return {
            "ended_by": ended_by,
            "duration_s": sim_s,
            "marks": len(marks),
            "events": events,
            "compensation": self.mode.value,
            "motion": self.motion,
            # None when the operator never acted (a hands-off program): not a perfect score
            "force_error_rms_N": float(np.sqrt(np.mean(np.sum(err[:, :3] ** 2, axis=1)))) if err.size else None,
            "torque_error_rms_Nm": float(np.sqrt(np.mean(np.sum(err[:, 3:] ** 2, axis=1)))) if err.size else None,
            "hold_drift_mm": drift,
            "release_stop_mm": stop,
            "vibration_guided_um": vibration_rms_um(band, hands_on),
            "vibration_hands_off_um": vibration_rms_um(band, hands_off_at_rest(t_run, p_run, hands_on)),
            "stability": None if self.stability is None else self.stability.as_dict(),
            **threshold_figures(log.view("threshold"), controlling),
            "script": (script_figures(self.operator.move_ends, events, self.scenario.teach.script_tolerance_mm,
                                      self.scenario.teach.script_tolerance_deg)
                       if isinstance(self.operator, ScriptedOperator) else None),
            "peak_tcp_speed_m_s": speed,
            "peak_tcp_acceleration_m_s2": acceleration,
            "min_singular_value": float(np.min(log.view("min_singular_value"))) if n else None,
            "max_joint_speed_ratio": float(np.max(np.abs(log.view("qd_true")) / limits.velocity)) if n else None,
            "joint_limit_distance_min_deg": float(np.degrees(np.min(limit_distance))) if n else None,
            "workspace_margin_min_mm": _box_margin_min_mm(log.view("tcp_true"), self.scenario.safety),
            # limit counts are episodes (a limit biting again within EPISODE_GAP_S is one); limit_bites counts
            # every separate bite (what limit_events counted before episodes)
            "limit_events": sum(1 for e in events if e["kind"] == "limit"),
            "limit_bites": sum(e.get("bites", 1) for e in events if e["kind"] == "limit"),
            "joint_margin_stops": sum(1 for e in events if e.get("code") == "joints"),
            "speed_cap_events": sum(1 for e in events if e.get("code") == "speed"),
            "fault_events": sum(1 for e in events if e["kind"] == "fault"),
            "tare_events": sum(1 for e in events if e["kind"] == "tare"),
            "ended_by_fault": int(ended_by == "fault"),
            "motion_after_fault_mm": _motion_after_first_fault_mm(log, events),
            "realtime_factor": sim_s / wall_s if wall_s > 0 else None,  # loop wall time, a first run's compile_s left out
            "tick_median_us": float(np.median(ticks)) if n else None,
            "tick_p99_us": float(np.percentile(ticks, 99)) if n else None,
        }


def _box_margin_min_mm(p_tcp_true: np.ndarray, safety) -> float | None:
    """The true TCP's closest approach to the workspace box's walls [mm] (negative: that far outside)."""
    return 1e3 * float(np.min(safety.box_margin_m(p_tcp_true))) if p_tcp_true.shape[0] else None


def _motion_after_first_fault_mm(log: SessionLog, events: list[dict]) -> float | None:
    """How far the TCP moved [mm] from where it was at the first fault (None without a fault)."""
    faults = [e["time_s"] for e in events if e["kind"] == "fault"]
    if not faults:
        return None
    t, p = log.view("time_s"), log.view("tcp_position")
    after = p[t >= faults[0]]
    return 1e3 * float(np.max(np.linalg.norm(after - after[0], axis=1))) if after.shape[0] else 0.0

