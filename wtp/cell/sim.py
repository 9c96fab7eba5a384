"""The simulated cell: MuJoCo physics of arm + sensor + tool, the joint position servo, the operator's hand.

Per control tick (`step`): the servo follows (q_ref, qd_ref) for `control_dt` with MuJoCo
physics at `physics_dt`; then the state is brought up to date (`mj_forward`) so that the
measurements (encoders, F/T sensor) and the truth all describe the same instant, the tick's end.

The servo stands for the industrial controller (the paper ran the LWR in its embedded joint
position mode): a decoupled PD with the arm's own model, tau = M(q) (kp (q_r - q) - kv qd)
+ c(q, qd) + g(q), clipped at the torque limits, so that every joint follows its reference as a
critically damped second-order system of natural frequency `servo_hz` (lag 2 / omega_n: 6 ms
at 50 Hz). It has no velocity or acceleration feed-forward, like a position-controlled arm of
finite bandwidth: the feed-forward version followed every tick-to-tick step of the admittance's
acceleration, which put the tool's inertia straight back into the next sensor sample and made
hand-guiding a heavy tool unstable unless compensated perfectly and without delay. The servo
does not know the operator's wrench, which deflects the arm slightly. Like an industrial
interpolator, it joins the reference samples (q, qd) of consecutive ticks by a cubic Hermite
curve.

MuJoCo integrates with explicit (semi-implicit) Euler and no joint damping, so the accelerations
that it reports, and that its force sensors are computed from, are exactly the ones it integrates.

The operator's hand acts at the tool's `grasp` site with a force and torque in world axes.

When the physics blows up (NaN or huge accelerations), MuJoCo resets its state to the model's
defaults (time back to 0) and carries on: `step` checks after every tick that time advanced by
exactly one tick and that no bad-state warning was counted, and raises `SimulationDiverged`
otherwise. MuJoCo's warnings go to `last_mujoco_warning()` instead of stderr (a diverging model
prints one per physics step).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from wtp.errors import SimulationDiverged
from wtp.jit import kernel, matvec, prepare, rmatvec
from wtp.model.robot import BRAKE_PREFIX, FT_MEASURE_SITE, TOOL_BODY, JointLimits, compile_cell, home_configuration
from wtp.names import JOINT_NAMES
from wtp.cell.physics import c_functions, call2, call3, call_skip, skip_collisions_if_none_possible
from wtp.cell.plant import JointReference, Measurement
from wtp.cell.sensor import EncoderParams, Encoders, FTSensor, FTSensorParams
from wtp.model.tool import Tool

GRAVITY_WORLD = np.array([0.0, 0.0, -9.81])
BAD_STATE_WARNINGS = tuple(int(w) for w in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                                             mujoco.mjtWarning.mjWARN_BADQACC))
_FROM_VELOCITY_STAGE = int(mujoco.mjtStage.mjSTAGE_VEL)
_mujoco_warnings: list[str] = []


def _keep_mujoco_warning(message: str) -> None:
    """MuJoCo's warning handler: keep the latest message (and a count) rather than print it."""
    if _mujoco_warnings:
        _mujoco_warnings[0] = message
    else:
        _mujoco_warnings.append(message)


def last_mujoco_warning() -> str | None:
    """The latest warning MuJoCo raised in this process (None if none)."""
    return _mujoco_warnings[0] if _mujoco_warnings else None


@dataclass(frozen=True)
class SimParams:
    """Simulation settings: physics and control periods [s], sensor and encoder models, seed."""

    physics_dt: float = 0.001
    control_dt: float = 0.002
    servo_hz: float = 50.0
    sensor: FTSensorParams = field(default_factory=FTSensorParams)
    encoder: EncoderParams = field(default_factory=EncoderParams)
    seed: int = 0

    def __post_init__(self):
        from wtp.errors import ConfigError

        ratio = self.control_dt / self.physics_dt
        if not (self.physics_dt > 0 and self.control_dt > 0 and abs(ratio - round(ratio)) < 1e-9):
            raise ConfigError("sim", "control_dt", "must be a positive whole multiple of physics_dt")
        if not 0 < self.servo_hz * self.physics_dt < 0.1:
            raise ConfigError("sim", "servo_hz", "must be positive and well below the physics rate / 10")


class Truth:
    """What the simulator knows and a real cell does not, at the tick's instant (buffers, refreshed each tick).

    All sensor-frame vectors are in ft_sensor axes: a_S [m/s^2] (true linear acceleration of the
    sensor origin, gravity not included), alpha_S [rad/s^2], omega_S [rad/s], g_S (gravity)
    [m/s^2]; wrench_S (the noiseless reading, in the sensor sign convention); operator_S (the
    operator's wrench on the tool moved to the sensor origin) [N, N m].
    """

    def __init__(self):
        self.q = np.zeros(7)
        self.qd = np.zeros(7)
        self.a_S = np.zeros(3)
        self.alpha_S = np.zeros(3)
        self.omega_S = np.zeros(3)
        self.g_S = np.zeros(3)
        self.wrench_S = np.zeros(6)
        self.operator_S = np.zeros(6)
        self.R_world_sensor = np.eye(3)
        self.p_world_sensor = np.zeros(3)


class Cell:
    """Robot + F/T sensor + tool in MuJoCo, with a joint position servo and an operator's hand.

    A `wtp.cell.plant.Plant`: `read` (the encoders and the sensor at the tick), `write` (the
    servo's reference), `advance` (one control tick of physics), `reset`. The operator's hand
    (`set_operator_wrench`) and the truth stay outside that interface.

    Args:
        tool: the TRUE tool that is physically mounted (the controller may believe another file).
        params: simulation settings.
    """

    def __init__(self, tool: Tool, params: SimParams | None = None):
        self.tool = tool
        self.params = params or SimParams()
        mujoco.set_mju_user_warning(_keep_mujoco_warning)
        self.model = compile_cell(tool)
        self.model.opt.timestep = self.params.physics_dt
        self.collisions = not skip_collisions_if_none_possible(self.model)  # (wtp's robot and tools: none possible)
        self.data = mujoco.MjData(self.model)
        self.limits = JointLimits.from_model(self.model)
        self.home = home_configuration(self.model)
        self.n_substeps = int(round(self.params.control_dt / self.params.physics_dt))
        self._tick_s = self.n_substeps * self.params.physics_dt  # = n_substeps * model.opt.timestep
        self._half_physics_dt = 0.5 * self.params.physics_dt
        rng = np.random.default_rng(self.params.seed)
        self.sensor = FTSensor(self.params.sensor, np.random.default_rng(rng.integers(2**63)))
        self.encoders = Encoders(self.params.encoder, len(JOINT_NAMES), np.random.default_rng(rng.integers(2**63)))
        self.truth = Truth()

        m = self.model
        self._qadr = np.array([m.jnt_qposadr[m.joint(n).id] for n in JOINT_NAMES])
        self._vadr = np.array([m.jnt_dofadr[m.joint(n).id] for n in JOINT_NAMES])
        omega = 2 * np.pi * self.params.servo_hz
        self._kp, self._kv = omega * omega, 2 * omega
        self._torque_limit = self.limits.torque
        self._M = np.zeros((m.nv, m.nv))
        self._brake_ids = np.array([m.equality(BRAKE_PREFIX + n).id for n in JOINT_NAMES])
        self._tool_body = m.body(TOOL_BODY).id
        self._ft_site = m.site(FT_MEASURE_SITE).id
        self._grasp_site = m.site("grasp").id
        sensor_adr = {int(m.sensor_type[i]): int(m.sensor_adr[i]) for i in range(m.nsensor)}
        self._adr_force = sensor_adr[int(mujoco.mjtSensor.mjSENS_FORCE)]
        self._adr_torque = sensor_adr[int(mujoco.mjtSensor.mjSENS_TORQUE)]
        self._adr_acc = sensor_adr[int(mujoco.mjtSensor.mjSENS_ACCELEROMETER)]
        self._adr_gyro = sensor_adr[int(mujoco.mjtSensor.mjSENS_GYRO)]
        self._adr_angacc = sensor_adr[int(mujoco.mjtSensor.mjSENS_FRAMEANGACC)]
        self._bind_views()
        self._warning_counts = self.data.warning.number  # a view: MuJoCo's counters per warning kind
        # The tick's Hermite knots: reference (q, qd) at its start and at its end (= q_ref, qd_ref).
        self._reference_knots = np.zeros((4, 7))
        self._q_start, self._qd_start, self.q_ref, self.qd_ref = self._reference_knots
        self._hermite_weights = self._servo_weights()
        self._operator_force_W = np.zeros(3)
        self._operator_torque_W = np.zeros(3)
        # the plant's measurement: the encoders' and the sensor's own buffers, the scalars refreshed by `read`
        self._measurement = Measurement(q=self.encoders.q, wrench=self.sensor.wrench)
        # the tick's physics and truth in one kernel calling MuJoCo's C functions: its arguments, all buffers
        functions, v, t = c_functions(), self._v, self.truth
        self._c_tick = None if functions is None else (
            *functions, self.model._address, self.data._address, self._hermite_weights, self._reference_knots,
            v["qpos"], v["qvel"], self._kp, self._kv, self._M, v["qfrc_bias"], self._torque_limit, v["ctrl"],
            v["p_grasp"], v["tool_com"], self._operator_force_W, self._operator_torque_W, v["xfrc_tool"],
            _FROM_VELOCITY_STAGE, *self._truth_sources(), *self._truth_buffers())
        if self._c_tick is not None:
            prepare(_physics_tick, *self._c_tick)
        self.reset()

    def _bind_views(self) -> None:
        """Views into MjData, resolved once (each attribute access of MjData builds a new array object)."""
        d = self.data
        if not (np.array_equal(self._qadr, np.arange(7)) and np.array_equal(self._vadr, np.arange(7))):
            raise ValueError("the arm's joints must come first in the model")
        sd = d.sensordata
        self._v = {
            "qpos": d.qpos[:7], "qvel": d.qvel[:7], "ctrl": d.ctrl, "qfrc_bias": d.qfrc_bias,
            "qfrc_actuator": d.qfrc_actuator[:7],
            "force": sd[self._adr_force:self._adr_force + 3], "torque": sd[self._adr_torque:self._adr_torque + 3],
            "acc": sd[self._adr_acc:self._adr_acc + 3], "gyro": sd[self._adr_gyro:self._adr_gyro + 3],
            "angacc": sd[self._adr_angacc:self._adr_angacc + 3],
            "R_sensor": d.site_xmat[self._ft_site].reshape(3, 3), "p_sensor": d.site_xpos[self._ft_site],
            "p_grasp": d.site_xpos[self._grasp_site], "tool_com": d.xipos[self._tool_body],
            "xfrc_tool": d.xfrc_applied[self._tool_body],
        }

    def _servo_weights(self) -> np.ndarray:
        """Per substep, the weights w such that w @ [q0, v0, q1, v1] = kp q_r.

        q_r: the cubic Hermite curve through (q0, v0) at the tick's start and (q1, v1)
        at its end, evaluated at the substep's start s = k / n (k = n: the tick's end).
        """
        T, kp = self.params.control_dt, self._kp
        weights = np.zeros((self.n_substeps + 1, 4))
        for k in range(self.n_substeps + 1):
            s = k / self.n_substeps
            position = [2 * s**3 - 3 * s**2 + 1, T * (s**3 - 2 * s**2 + s), 3 * s**2 - 2 * s**3, T * (s**3 - s**2)]
            weights[k] = np.multiply(kp, position)
        weights.setflags(write=False)
        return weights

    @property
    def time(self) -> float:
        """Simulation time [s]."""
        return float(self.data.time)

    @property
    def control_dt(self) -> float:
        """The control period [s]."""
        return self.params.control_dt

    def read(self) -> Measurement:
        """The encoders and the F/T sensor at the tick's end (`Plant.read`; buffers valid until `advance`)."""
        m, sensor = self._measurement, self.sensor
        m.time_s = float(self.data.time)
        m.wrench_time_s = sensor.time_s
        m.wrench_fresh = sensor.fresh
        m.saturated = sensor.saturated
        return m

    def write(self, reference: JointReference) -> None:
        """`Plant.write`: the servo's reference (q [rad], qd [rad/s]) for the end of the next tick."""
        self.q_ref[:] = reference.q
        self.qd_ref[:] = reference.qd

    def advance(self) -> None:
        """`Plant.advance`: one control tick (`step`)."""
        self.step()

    def brake(self) -> None:
        """`Plant.brake`: the holding brakes fix every joint where it is now (the model's joint equalities,
        `wtp.model.robot.BRAKE_PREFIX`), until `reset`; the servo goes on tracking its reference."""
        m, d = self.model, self.data
        ids = self._brake_ids
        m.eq_data[ids, 0] = d.qpos[self._qadr] - m.qpos0[self._qadr]  # joint - its reference value = data[0]
        d.eq_active[ids] = 1

    @property
    def braked(self) -> bool:
        """The brakes hold the arm (since `brake`)."""
        return bool(np.all(self.data.eq_active[self._brake_ids]))

    def reset(self, q: np.ndarray | None = None) -> None:
        """Put the arm at rest at q [rad] (default `home`), reference = q, no operator, and sample."""
        mujoco.mj_resetData(self.model, self.data)
        self.sensor.reset()
        q = self.home if q is None else np.asarray(q, dtype=float)
        self.data.qpos[self._qadr] = q
        self.q_ref[:] = q
        self.qd_ref[:] = 0.0
        self._q_start[:] = q
        self._qd_start[:] = 0.0
        self.set_operator_wrench(np.zeros(3), np.zeros(3))
        self._forward_with_servo()

    def set_reference(self, q_ref: np.ndarray, qd_ref: np.ndarray | None = None) -> None:
        """The servo's reference for the END of the next tick: positions [rad] and velocities [rad/s]."""
        self.q_ref[:] = q_ref
        if qd_ref is None:
            self.qd_ref[:] = 0.0
        else:
            self.qd_ref[:] = qd_ref

    def set_operator_wrench(self, force_W: np.ndarray, torque_W: np.ndarray | None = None) -> None:
        """The operator's hand: force [N] at the grasp point and torque [N m], world axes, held until changed."""
        self._operator_force_W[:] = force_W
        if torque_W is None:
            self._operator_torque_W[:] = 0.0
        else:
            self._operator_torque_W[:] = torque_W

    def step(self) -> None:
        """Advance one control tick; afterwards the measurements and `truth` describe the tick's end."""
        m, d = self.model, self.data
        t_end = d.time + self._tick_s
        # The first substep starts from the state that the last tick's end evaluated, with the
        # same servo torque (the Hermite curve is continuous): only the operator may have changed.
        if self._c_tick is not None:  # the same calls as below, and the truth, from one kernel
            _physics_tick(*self._c_tick)
            self._sample()
        else:
            self._apply_operator()
            mujoco.mj_step2(m, d)
            for k in range(1, self.n_substeps):
                mujoco.mj_step1(m, d)
                self._apply_servo(k)
                mujoco.mj_step2(m, d)
            self._forward_with_servo(operator_changed=False)
        knots = self._reference_knots
        knots[:2] = knots[2:]  # the next tick starts at this one's reference (q_ref, qd_ref)
        counts, (bad_q, bad_qd, bad_qdd) = self._warning_counts, BAD_STATE_WARNINGS
        if abs(d.time - t_end) > self._half_physics_dt or counts[bad_q] or counts[bad_qd] or counts[bad_qdd]:
            raise SimulationDiverged(f"the simulation diverged in the tick ending at t = {t_end:.3f} s "
                                     f"(MuJoCo: {(last_mujoco_warning() or 'its state was reset').strip()})")

    def _forward_with_servo(self, operator_changed: bool = True) -> None:
        """Position and velocity stages, the servo's torque at the tick's end, then accelerations and sensors.

        The operator's wrench is moved to the tool's centre of mass once per tick (the lever
        barely turns within 2 ms).
        """
        m, d = self.model, self.data
        mujoco.mj_step1(m, d)  # position and velocity stages with their sensors; does not integrate
        self._apply_servo(self.n_substeps)
        if operator_changed:
            self._apply_operator()
        mujoco.mj_forwardSkip(m, d, _FROM_VELOCITY_STAGE, 0)
        self._measure()

    def _apply_servo(self, substep: int) -> None:
        """Computed-torque control towards the Hermite reference at substep k of the tick (k = n: its end).

        Needs M and the bias forces of the current state (after mj_step1).
        """
        v = self._v
        mujoco.mj_fullM(self.model, self.data, self._M)
        _servo_torque(self._hermite_weights[substep], self._reference_knots, v["qpos"], v["qvel"], self._kp,
                      self._kv, self._M, v["qfrc_bias"], self._torque_limit, v["ctrl"])

    def _apply_operator(self) -> None:
        """xfrc_applied acts at the body's centre of mass: move the grasp force there."""
        v = self._v
        _operator_at_com(v["p_grasp"], v["tool_com"], self._operator_force_W, self._operator_torque_W, v["xfrc_tool"])

    def _truth_sources(self) -> tuple:
        v = self._v
        return (v["qpos"], v["qvel"], v["R_sensor"], v["p_sensor"], v["p_grasp"], v["force"], v["torque"], v["acc"],
                v["gyro"], v["angacc"], GRAVITY_WORLD, self._operator_force_W, self._operator_torque_W)

    def _truth_buffers(self) -> tuple:
        t = self.truth
        return t.q, t.qd, t.R_world_sensor, t.p_world_sensor, t.g_S, t.wrench_S, t.a_S, t.omega_S, t.alpha_S, t.operator_S

    def _measure(self) -> None:
        _fill_truth(*self._truth_sources(), *self._truth_buffers())
        self._sample()

    def _sample(self) -> None:
        """The sensor and the encoders read the truth at the tick's end."""
        t = self.truth
        self.sensor.sample(self.time, t.wrench_S)
        self.encoders.read(t.q)

    @property
    def q_measured(self) -> np.ndarray:
        """The encoders' joint positions at the tick [rad] (a buffer, refreshed each tick)."""
        return self.encoders.q

    @property
    def ft_reading(self) -> np.ndarray:
        """The F/T sensor's latest sample [N, N m] in the sensor sign convention (a buffer)."""
        return self.sensor.wrench

    def actuator_torques(self) -> np.ndarray:
        """Joint torques the servo applies [N m]: a view into the simulator, refreshed by each step."""
        return self._v["qfrc_actuator"]

    def warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised so far, by name (empty when clean)."""
        return {mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(self.data.warning) if w.number}


@kernel
def _operator_at_com(p_grasp, com, force, torque, frc):
    """frc = [f; torque + (p_grasp - com) x f]: the grasp's force and torque moved to the centre of mass."""
    l0, l1, l2 = p_grasp[0] - com[0], p_grasp[1] - com[1], p_grasp[2] - com[2]
    for i in range(3):
        frc[i] = force[i]
    frc[3] = torque[0] + (l1 * force[2] - l2 * force[1])
    frc[4] = torque[1] + (l2 * force[0] - l0 * force[2])
    frc[5] = torque[2] + (l0 * force[1] - l1 * force[0])


@kernel
def _physics_tick(step1, step2, full_m, forward_skip, model, data, weights, knots, qpos, qvel, kp, kv, M, bias,
                  torque_limit, ctrl, p_grasp, com, force, torque, frc, skip_stage, *truth):
    """Cell.step's physics and truth (the sensor and encoder models excepted): the operator's wrench at
    the COM, then per substep mj_step2 and, before the next, mj_step1 with the servo's torque; at the
    tick's end the accelerations and sensors (mj_forwardSkip), then `_fill_truth(*truth)`. MuJoCo's C
    functions at the model's and data's addresses."""
    n = weights.shape[0] - 1
    _operator_at_com(p_grasp, com, force, torque, frc)
    call2(step2, model, data)
    for k in range(1, n + 1):
        call2(step1, model, data)
        call3(full_m, model, data, M.ctypes.data)
        _servo_torque(weights[k], knots, qpos, qvel, kp, kv, M, bias, torque_limit, ctrl)
        if k < n:
            call2(step2, model, data)
    call_skip(forward_skip, model, data, skip_stage, 0)
    _fill_truth(*truth)


@kernel
def _servo_torque(weights, knots, q, qd, kp, kv, M, bias, torque_limit, ctrl):
    """ctrl = M (w . knots - kp q - kv qd) + bias, clipped at the torque limits [N m]."""
    n = q.shape[0]
    acc = rmatvec(knots, weights, np.empty(n))
    for i in range(n):
        acc[i] -= kp * q[i] + kv * qd[i]
    torque = matvec(M, acc, np.empty(n))
    for i in range(n):
        ctrl[i] = min(max(torque[i] + bias[i], -torque_limit[i]), torque_limit[i])


@kernel
def _fill_truth(qpos, qvel, R_sensor, p_sensor, p_grasp, force, torque, acc, gyro, angacc, gravity_W,
                operator_force_W, operator_torque_W, q, qd, R, p, g_S, wrench_S, a_S, omega_S, alpha_S,
                operator_S):
    """The truth at the tick's end from MuJoCo's state and sensors (sensor-frame vectors in its axes)."""
    for i in range(q.shape[0]):
        q[i] = qpos[i]
        qd[i] = qvel[i]
    for i in range(3):
        p[i] = p_sensor[i]
        for j in range(3):
            R[i, j] = R_sensor[i, j]
    rmatvec(R, gravity_W, g_S)  # R^T g
    for i in range(3):
        # MuJoCo gives what the sensor body exerts on the tool; the tool's load on the sensor is its negative.
        wrench_S[i] = -force[i]
        wrench_S[3 + i] = -torque[i]
        a_S[i] = acc[i] + g_S[i]  # the accelerometer reads a - g (proper acceleration)
        omega_S[i] = gyro[i]
    rmatvec(R, angacc, alpha_S)
    # the operator's wrench moved from the grasp point to the sensor origin
    f = operator_force_W
    l0, l1, l2 = p_grasp[0] - p[0], p_grasp[1] - p[1], p_grasp[2] - p[2]
    moment = np.empty(3)
    moment[0] = operator_torque_W[0] + l1 * f[2] - l2 * f[1]
    moment[1] = operator_torque_W[1] + l2 * f[0] - l0 * f[2]
    moment[2] = operator_torque_W[2] + l0 * f[1] - l1 * f[0]
    for i in range(3):  # R^T f, R^T moment
        operator_S[i] = R[0, i] * f[0] + R[1, i] * f[1] + R[2, i] * f[2]
        operator_S[3 + i] = R[0, i] * moment[0] + R[1, i] * moment[1] + R[2, i] * moment[2]
