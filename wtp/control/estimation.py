"""Motion estimation of the F/T sensor frame: a, alpha, omega and g in sensor axes, each tick.

The tool compensation (paper eq. 3-10) needs the motion of the `ft_sensor` frame:

- `a_S` (3,) [m/s^2]: classical linear acceleration of the sensor origin, gravity NOT included;
- `alpha_S` (3,) [rad/s^2]: angular acceleration;
- `omega_S` (3,) [rad/s]: angular velocity;
- `g_S` (3,) [m/s^2]: gravity ((0, 0, -9.81) in world);

all in ft_sensor axes, as in wtp.cell.sim.Truth and wtp.control.compensation. Two sources fill the same
buffers (the `MotionSource` protocol):

- `KalmanMotionEstimator`: from the measured joint positions only, as the paper suggests (it
  cites Kubus et al. 2008: a Kalman filter on the measured pose). A steady-state (fixed-gain)
  Kalman filter per joint estimates q and its derivatives, then Pinocchio's forward kinematics
  maps (q, qd, qdd) to the sensor frame. The default model is a white-snap chain of four
  integrators (state q, qd, qdd, qddd): its acceleration estimate has no lag below ~5 Hz,
  where the white-jerk (constant-acceleration) model's estimate lags ~2 ms, which triples the torque
  error of full compensation on brisk motions. Design, tuning sweep and lag: wtp/control/estimation.md.
- `CommandedMotionEstimator` (the default in teach): the known command through an identified
  model of the joint servo (`wtp.control.servo_model`) gives the commanded part of the motion
  without noise and with a response of 1 in amplitude and phase over the admittance's band;
  the same Kalman filter estimates only what the model misses (the servo's deflection under
  the operator's wrench, model error). The order-4 filter alone overshoots above ~5 Hz
  (+33 % at 20 Hz), which makes a heavy tool look like a negative mass to the admittance.
- `ReferenceMotion`: the same kinematics from the commanded (q_ref, qd_ref, qdd_ref), the
  paper's x = x_ref assumption.

Joint quantities are in [rad], [rad/s], [rad/s^2], joints ordered joint1..joint7. `update`
fills preallocated buffers in compiled kernels: nothing is allocated per tick.
"""

from __future__ import annotations

import math
from typing import Callable, Protocol, runtime_checkable

import numpy as np
import pinocchio as pin
from scipy.linalg import solve_discrete_are

from wtp.errors import EstimationError
from wtp.jit import checked, kernel, prepare
from wtp.model.chain import ChainKinematics, frame_motion
from wtp.model.robot import Kinematics
from wtp.cell.sensor import EncoderParams
from wtp.control.servo_model import ServoModel

__all__ = [
    "CommandedMotionEstimator",
    "DEFAULT_ORDER",
    "DEFAULT_PROCESS_PSD",
    "MIN_MEASUREMENT_VARIANCE",
    "EstimationError",
    "KalmanMotionEstimator",
    "MotionSource",
    "ReferenceMotion",
    "SensorFrameKinematics",
    "encoder_measurement_variance",
    "steady_state_filter",
]

SENSOR_FRAME = "ft_sensor"

DEFAULT_ORDER = 4
"""States per joint of the default filter: q, qd, qdd, qddd (a white-snap model)."""

DEFAULT_PROCESS_PSD = 3e4
"""PSD of the default model's white joint snap [rad^2/s^7], for the default order 4.

Chosen with `python -m wtp.bench estimation` (wtp/control/estimation.md): with the 1e-6 rad encoders
it is within 6 % of the best order-4 PSD on brisk and gentle sinusoids and on jerk-limited
moves (contact-wrench error of full compensation), the force error within 4 % of the sensor's
noise floor."""

RESIDUAL_PROCESS_PSD = 3e2
"""PSD [rad^2/s^7] of the residual filter of `CommandedMotionEstimator`: what the servo model misses
is small and slow (the servo's deflection under the operator's push), so a low-bandwidth filter
keeps the encoders' quantisation out. Measured with the 2.35 kg zoo tool along sinusoids, with and
without a push rising over 0.1 s: sensor-frame acceleration error 0.009-0.017 m/s^2 at 1e2,
0.015-0.021 at 1e3, 0.028-0.031 at 1e4, 0.038-0.041 at 3e4 (the Kalman filter's own PSD)."""

MIN_MEASUREMENT_VARIANCE = 1e-18
"""Floor of the measurement variance [rad^2] (1e-9 rad): keeps the Riccati equation
well-posed for ideal encoders."""


@runtime_checkable
class MotionSource(Protocol):
    """Provides the sensor frame's motion in sensor axes, refreshed by the source's `update`.

    Attributes (buffers: the same arrays every tick):
        a_S: (3,) linear acceleration of the sensor origin, gravity excluded [m/s^2].
        alpha_S: (3,) angular acceleration [rad/s^2].
        omega_S: (3,) angular velocity [rad/s].
        g_S: (3,) gravity [m/s^2].
    """

    a_S: np.ndarray
    alpha_S: np.ndarray
    omega_S: np.ndarray
    g_S: np.ndarray


class SensorFrameKinematics:
    """Joint motion (q, qd, qdd) -> the sensor frame's a, alpha, omega, g in sensor axes, its rotation R and position p.

    Evaluated by the compiled chain kinematics read from the Pinocchio model (wtp.model.chain,
    the same figures as Pinocchio's forwardKinematics and frame accelerations), or with
    `compiled=False` by Pinocchio itself and numpy (no kernel is loaded: for a one-off offline
    pass, e.g. the report's, where loading the kernels costs ~0.2 s of CPU, more than they save);
    with buffers of its own, so it never disturbs `kinematics.data` (which others use).

    Args:
        kinematics: the cell's Pinocchio model (the tool changes no frame of the arm).
        frame: the frame whose motion is computed (default `ft_sensor`).
        compiled: the kernels (True) or Pinocchio and numpy (False).
    """

    def __init__(self, kinematics: Kinematics, frame: str = SENSOR_FRAME, compiled: bool = True):
        self.compiled = bool(compiled)
        self.model = kinematics.model
        self.data = None if self.compiled else self.model.createData()
        if not self.model.existFrame(frame):
            raise EstimationError(f"no frame {frame!r} in the model; frames: "
                                  f"{', '.join(f.name for f in self.model.frames)}")
        self.frame_id = self.model.getFrameId(frame)
        self.nq = self.model.nq
        self.gravity_world = np.array(self.model.gravity.linear)
        self.gravity_world.setflags(write=False)
        # the compiled kinematics of the model's chain (wtp.model.chain): its own work buffers
        self.chain = ChainKinematics(self.model)
        self._frame = self.chain.frame(frame)
        # the buffers below are views into one (24,) array, filled by one kernel call per `compute`
        self._motion = np.zeros(24)
        self.R_world_sensor = self._motion[:9].reshape(3, 3)
        self.omega_S = self._motion[9:12]
        self.a_S = self._motion[12:15]
        self.alpha_S = self._motion[15:18]
        self.g_S = self._motion[18:21]
        self.p_world_sensor = self._motion[21:24]
        self.R_world_sensor[:] = np.eye(3)

    def compute(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> None:
        """Fills a_S, alpha_S, omega_S, g_S, R_world_sensor and p_world_sensor [m] for the joint motion (q, qd, qdd)."""
        q, qd, qdd = (checked(x, (self.nq,), name, EstimationError) for x, name in ((q, "q"), (qd, "qd"), (qdd, "qdd")))
        if self.compiled:
            frame_motion(self.chain.joints, self.chain.work, self._frame, self.gravity_world, q, qd, qdd, self._motion)
        else:
            self._compute_with_pinocchio(q, qd, qdd)

    def _compute_own(self) -> None:
        """`compute` on the subclass's own (q, qd, qdd) buffers (float64 (nq,) already: no checks)."""
        if self.compiled:
            frame_motion(self.chain.joints, self.chain.work, self._frame, self.gravity_world, self.q, self.qd,
                         self.qdd, self._motion)
        else:
            self._compute_with_pinocchio(self.q, self.qd, self.qdd)

    def _compute_with_pinocchio(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> None:
        m, d, fid = self.model, self.data, self.frame_id
        pin.forwardKinematics(m, d, q, qd, qdd)
        # Pinocchio's results alias its internal memory: copy them out at once.
        placement = pin.updateFramePlacement(m, d, fid)
        self.R_world_sensor[:] = placement.rotation
        self.p_world_sensor[:] = placement.translation
        np.dot(self.gravity_world, self.R_world_sensor, out=self.g_S)  # R^T g
        self.omega_S[:] = pin.getFrameVelocity(m, d, fid, pin.LOCAL).angular
        acceleration = pin.getFrameClassicalAcceleration(m, d, fid, pin.LOCAL)
        self.a_S[:] = acceleration.linear
        self.alpha_S[:] = acceleration.angular


class ReferenceMotion(SensorFrameKinematics):
    """The sensor frame's motion from the commanded joint motion (the paper's x = x_ref).

    Pair a sensor reading with the reference commanded for the instant of that reading (with
    wtp.cell.sim: the one passed to `set_reference` before the `step` that ended there).
    `update(q_ref, qd_ref, qdd_ref)` fills `q, qd, qdd` (copies) and the `MotionSource` buffers.
    """

    def __init__(self, kinematics: Kinematics, frame: str = SENSOR_FRAME):
        super().__init__(kinematics, frame)
        self.q = np.zeros(self.nq)
        self.qd = np.zeros(self.nq)
        self.qdd = np.zeros(self.nq)
        self.reset(kinematics.home)

    def reset(self, q: np.ndarray) -> None:
        """At rest at q [rad]."""
        self.qd.fill(0.0)
        self.qdd.fill(0.0)
        self.q[:] = q
        self._compute_own()

    def update(self, q_ref: np.ndarray, qd_ref: np.ndarray, qdd_ref: np.ndarray) -> None:
        """The commanded joint positions [rad], velocities [rad/s] and accelerations [rad/s^2]."""
        self.q[:] = q_ref
        self.qd[:] = qd_ref
        self.qdd[:] = qdd_ref
        self._compute_own()


def encoder_measurement_variance(encoder: EncoderParams) -> float:
    """Variance [rad^2] of one encoder reading: quantisation step^2 / 12 + noise^2 (floored)."""
    variance = encoder.resolution_rad ** 2 / 12.0 + encoder.noise_std_rad ** 2
    return max(variance, MIN_MEASUREMENT_VARIANCE)


def steady_state_filter(dt: float, process_psd: float, measurement_variance: float,
                        order: int = DEFAULT_ORDER, delay_ticks: int = 0
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The steady-state Kalman filter of one joint on a chain of `order` integrators.

    State x = [q, qd, ..., q^(order-1)]: order 3 is the white-jerk (constant-acceleration)
    model, order 4 the white-snap (constant-jerk) one. Per tick of dt [s]:
    x_{k+1} = F x_k + w_k, w_k the integral over the tick of white noise of PSD `process_psd`
    ([rad^2/s^5] for order 3, [rad^2/s^7] for order 4) driving the highest derivative;
    z_k = q_k + v_k, var(v_k) = `measurement_variance` [rad^2].

    With `delay_ticks` = d > 0 the state is augmented by the d previous states
    [x_k, x_{k-1}, ..., x_{k-d}]: a fixed-lag smoother, whose last block estimates x_{k-d}
    from the readings up to k.

    Returns:
        transition: (n, n + 1) matrix T with x_k = T @ [x_{k-1}; z_k] (prediction and
            correction fused: T = [(I - K H) F, K]).
        gain: (n,) the steady-state Kalman gain K.
        covariance: (n, n) the steady-state a-posteriori covariance.
    """
    if not (dt > 0 and process_psd > 0 and measurement_variance > 0):
        raise EstimationError(f"dt, process_psd and measurement_variance must be positive, got "
                              f"{dt=}, {process_psd=}, {measurement_variance=}")
    if order not in (3, 4, 5):
        raise EstimationError(f"order must be 3, 4 or 5 (states per joint), got {order!r}")
    if not (isinstance(delay_ticks, int) and 0 <= delay_ticks <= 50):
        raise EstimationError(f"delay_ticks must be an integer in [0, 50], got {delay_ticks!r}")
    r = order
    F1 = np.array([[dt ** (j - i) / math.factorial(j - i) if j >= i else 0.0 for j in range(r)]
                   for i in range(r)])
    Q1 = process_psd * np.array([[dt ** (2 * r - 1 - i - j)
                                  / (math.factorial(r - 1 - i) * math.factorial(r - 1 - j) * (2 * r - 1 - i - j))
                                  for j in range(r)] for i in range(r)])
    n = r * (delay_ticks + 1)
    F = np.zeros((n, n))
    F[:r, :r] = F1
    F[r:, :-r] = np.eye(n - r)
    Q = np.zeros((n, n))
    Q[:r, :r] = Q1
    # A negligible regularisation of the delayed blocks keeps the Riccati solver's pencil regular.
    Q[r:, r:] = 1e-30 * np.eye(n - r)
    H = np.zeros((1, n))
    H[0, 0] = 1.0
    # The filter's Riccati equation (the control one's dual) gives the predicted covariance P.
    P = solve_discrete_are(F.T, H.T, Q, np.array([[measurement_variance]]))
    K = P[:, 0] / (P[0, 0] + measurement_variance)
    posterior = P - np.outer(K, P[0])
    transition = np.hstack([(np.eye(n) - np.outer(K, H[0])) @ F, K[:, None]])
    return transition, K, posterior


class KalmanMotionEstimator(SensorFrameKinematics):
    """The sensor frame's motion from the measured joint positions: steady-state KF + kinematics.

    `update(q_measured)` once per control tick advances the joint filters (one matrix product
    on the (n, 7) state of all joints) and fills `q, qd, qdd` (the joint estimates, [rad],
    [rad/s], [rad/s^2]) and the `MotionSource` buffers. With `delay_ticks` = d > 0 every output
    describes the instant d ticks ago (fixed-lag smoothing): pair it with that instant's reading.

    Args:
        kinematics: the cell's Pinocchio model.
        control_dt: the period [s] at which `update` is called.
        encoder: the encoders' model: the measurement variance is step^2 / 12 + noise^2.
        process_psd: PSD of the model's white noise on the highest derivative (see
            `steady_state_filter`; default `DEFAULT_PROCESS_PSD`, tuned for order 4).
        order: states per joint (4: q, qd, qdd, qddd; 3: the constant-acceleration model).
        delay_ticks: the smoother's fixed lag in ticks (0: a filter, no delay).
        measurement_variance: overrides the encoder-derived variance [rad^2].
        frame: the frame whose motion is estimated.
        compiled: the kernels (True) or Pinocchio and numpy, no kernel loaded (False; `SensorFrameKinematics`).
    """

    def __init__(self, kinematics: Kinematics, control_dt: float, encoder: EncoderParams | None = None,
                 process_psd: float = DEFAULT_PROCESS_PSD, order: int = DEFAULT_ORDER, delay_ticks: int = 0,
                 measurement_variance: float | None = None, frame: str = SENSOR_FRAME, compiled: bool = True):
        super().__init__(kinematics, frame, compiled)
        self.control_dt = float(control_dt)
        self.process_psd = float(process_psd)
        self.order = order
        self.delay_ticks = delay_ticks
        self.measurement_variance = (encoder_measurement_variance(encoder or EncoderParams())
                                     if measurement_variance is None else float(measurement_variance))
        self.transition, self.gain, self.covariance = steady_state_filter(
            self.control_dt, self.process_psd, self.measurement_variance, order, delay_ticks)
        self.transition.setflags(write=False)
        n = self.transition.shape[0]
        # Rows 0..n-1: the filter state (column j: joint j); row n: the latest reading.
        self._stacked = np.zeros((n + 1, self.nq))
        self._state = self._stacked[:n]
        self._reading = self._stacked[n]
        self._next_state = np.zeros((n, self.nq))
        out = order * delay_ticks
        self.q = self._stacked[out]
        self.qd = self._stacked[out + 1]
        self.qdd = self._stacked[out + 2]
        self.reset(kinematics.home)

    @property
    def delay_s(self) -> float:
        """The deliberate delay of every output [s]: delay_ticks * control_dt."""
        return self.delay_ticks * self.control_dt

    def acceleration_response(self, frequency_hz: float) -> complex:
        """Steady-state frequency response of the joint acceleration estimate to the true one.

        For q = sin(2 pi f t) read every tick: qdd_estimate / qdd_true as a complex gain; its
        phase / (-2 pi f) is the lag [s] (including `delay_s`). Quantisation ignored.
        """
        n = self.transition.shape[0]
        w = 2.0 * math.pi * frequency_hz
        z = complex(math.cos(w * self.control_dt), math.sin(w * self.control_dt))
        A, B = self.transition[:, :n], self.transition[:, n]
        x = np.linalg.solve(z * np.eye(n) - A, z * B)
        return complex(x[self.order * self.delay_ticks + 2] / (-w * w))

    def reset(self, q: np.ndarray) -> None:
        """The arm at rest at q [rad]: every state block becomes (q, 0, ...)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise EstimationError(f"reset: q must have shape ({self.nq},), got {q.shape}")
        self._stacked.fill(0.0)
        self._state[::self.order] = q
        self._compute_own()

    def update(self, q_measured: np.ndarray) -> None:
        """One tick: the encoders' joint positions [rad] -> joint state -> sensor-frame motion."""
        if not self.compiled:
            self.update_joints(q_measured)
            self._compute_with_pinocchio(self.q, self.qd, self.qdd)
            return
        _filter_and_motion(self.transition, self._stacked, checked(q_measured, (self.nq,), "q_measured", EstimationError),
                           self._next_state, self.order * self.delay_ticks, self.chain.joints, self.chain.work,
                           self._frame, self.gravity_world, self._motion)

    def prepare(self, joints_only: bool = False) -> None:
        """Load the kernel of `update` (or of `update_joints`) now, not at its first call (wtp.jit.prepare)."""
        if not self.compiled:
            return
        reading = np.zeros(self.nq)
        if joints_only:
            prepare(_filter_step, self.transition, self._stacked, reading, self._next_state)
        else:
            prepare(_filter_and_motion, self.transition, self._stacked, reading, self._next_state,
                    self.order * self.delay_ticks, self.chain.joints, self.chain.work, self._frame,
                    self.gravity_world, self._motion)

    def update_joints(self, q_measured: np.ndarray) -> None:
        """One tick of the joint filters only (q, qd, qdd; the sensor-frame buffers are left alone)."""
        if not self.compiled:
            self._reading[:] = q_measured
            np.dot(self.transition, self._stacked, out=self._next_state)
            np.copyto(self._state, self._next_state)
            return
        _filter_step(self.transition, self._stacked, checked(q_measured, (self.nq,), "q_measured", EstimationError),
                     self._next_state)


class CommandedMotionEstimator(SensorFrameKinematics):
    """The sensor frame's motion from the references sent to the servo and the measured joints.

    q = q_model + r: q_model is the identified servo model driven by the references (exact per
    tick, no noise); r = q_measured - q_model, what the model misses, is estimated by the
    steady-state Kalman filter of `KalmanMotionEstimator` (its overshoot then only touches r).
    `update(q_measured, q_ref, qd_ref)` takes the reference that was sent for this reading's
    instant (with wtp.cell.sim: the one passed to `set_reference` before the `step` that ended
    there) and fills `q, qd, qdd` and the `MotionSource` buffers.

    Args:
        kinematics: the cell's Pinocchio model.
        control_dt: the period [s] at which `update` is called.
        servo: the identified servo model (`wtp.control.servo_model.load_servo_model()`).
        encoder, process_psd: the residual filter's settings, as for `KalmanMotionEstimator`
            (default PSD `RESIDUAL_PROCESS_PSD`).
    """

    def __init__(self, kinematics: Kinematics, control_dt: float, servo: ServoModel,
                 encoder: EncoderParams | None = None, process_psd: float = RESIDUAL_PROCESS_PSD,
                 frame: str = SENSOR_FRAME):
        super().__init__(kinematics, frame)
        self.control_dt = float(control_dt)
        self.servo = servo
        self._phi, self._gamma = servo.discrete(self.control_dt)
        self._omega = servo.omega
        self.residual = KalmanMotionEstimator(kinematics, control_dt, encoder, process_psd, frame=frame)
        self._knots = np.zeros((4, self.nq))  # reference (q, qd) at the tick's start, then at its end
        self._model = np.zeros((2, self.nq))  # the model's q, qd
        self._next = np.zeros((2, self.nq))
        self._r = np.zeros(self.nq)
        self.q = np.zeros(self.nq)
        self.qd = np.zeros(self.nq)
        self.qdd = np.zeros(self.nq)
        self.reset(kinematics.home)

    def reset(self, q: np.ndarray) -> None:
        """At rest at q [rad], the reference holding q."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise EstimationError(f"reset: q must have shape ({self.nq},), got {q.shape}")
        self._knots.fill(0.0)
        self._knots[0] = self._knots[2] = q
        self._model.fill(0.0)
        self._model[0] = q
        self.residual.reset(np.zeros(self.nq))
        self.q[:] = q
        self.qd.fill(0.0)
        self.qdd.fill(0.0)
        self._compute_own()

    def update(self, q_measured: np.ndarray, q_ref: np.ndarray, qd_ref: np.ndarray) -> None:
        """One tick: the reference sent for this instant [rad, rad/s] and the encoders [rad]."""
        start, end = self._arguments(q_ref, qd_ref)
        _commanded_step(*start, checked(q_measured, (self.nq,), "q_measured", EstimationError), *end)

    def bound_update(self, q_ref: np.ndarray, qd_ref: np.ndarray) -> Callable[[np.ndarray], None]:
        """`update` with the reference read from these buffers, checked once here: the function returned takes
        the encoders' reading and uses the buffers' contents then (for a loop that refills the same buffers
        every tick, as the controller's inversion does)."""
        (start, end), nq = self._arguments(q_ref, qd_ref), self.nq
        prepare(_commanded_step, *start, np.zeros(nq), *end)

        def update(q_measured: np.ndarray) -> None:
            _commanded_step(*start, checked(q_measured, (nq,), "q_measured", EstimationError), *end)
        return update

    def _arguments(self, q_ref, qd_ref) -> tuple[tuple, tuple]:
        """`_commanded_step`'s arguments before and after q_measured."""
        residual = self.residual
        return ((self._phi, self._gamma, self._omega, self.servo.damping_ratio, self._knots, self._model, self._next,
                 checked(q_ref, (self.nq,), "q_ref", EstimationError),
                 checked(qd_ref, (self.nq,), "qd_ref", EstimationError)),
                (self._r, residual.transition, residual._stacked, residual._next_state, self.q, self.qd, self.qdd,
                 self.chain.joints, self.chain.work, self._frame, self.gravity_world, self._motion))


@kernel
def _filter_step(transition, stacked, reading, next_state):
    """One tick of the joint filters, in place: stacked = [T [x_{k-1}; z_k]; z_k], z_k = reading (one column per joint).

    The product through BLAS (np.dot), as numpy computes it: the same bits as before it was compiled.
    """
    n, joints = next_state.shape
    for j in range(joints):
        stacked[n, j] = reading[j]
    np.dot(transition, stacked, next_state)
    for i in range(n):
        for j in range(joints):
            stacked[i, j] = next_state[i, j]


@kernel
def _commanded_step(phi, gamma, omega, damping_ratio, knots, model, next_model, q_ref, qd_ref, q_measured, r,
                    transition, stacked, next_state, q, qd, qdd, joints, work, frame, gravity, motion):
    """`CommandedMotionEstimator.update`'s arithmetic, in place: the servo model's tick, the residual's filter
    (its state rows 0, 1, 2 are r, r', r''), q, qd, qdd = model + residual, and the frame's motion there."""
    nq = q.shape[0]
    for j in range(nq):
        knots[0, j], knots[1, j] = knots[2, j], knots[3, j]
        knots[2, j], knots[3, j] = q_ref[j], qd_ref[j]
    np.dot(phi, model, next_model)  # through BLAS, as numpy did before this was compiled (the same bits)
    next_model += np.dot(gamma, knots)
    for i in range(2):
        for j in range(nq):
            model[i, j] = next_model[i, j]
    for j in range(nq):
        r[j] = q_measured[j] - model[0, j]
    _filter_step(transition, stacked, r, next_state)
    w2, w_damping = omega * omega, 2.0 * damping_ratio * omega
    for j in range(nq):
        q[j] = model[0, j] + stacked[0, j]
        qd[j] = model[1, j] + stacked[1, j]
        qdd[j] = (w2 * (knots[2, j] - model[0, j]) - w_damping * model[1, j]) + stacked[2, j]
    frame_motion(joints, work, frame, gravity, q, qd, qdd, motion)


@kernel
def _filter_and_motion(transition, stacked, reading, next_state, out, joints, work, frame, gravity, motion):
    """`KalmanMotionEstimator.update`: the joint filters' tick, then the frame's motion at the estimate (rows out..out+2)."""
    _filter_step(transition, stacked, reading, next_state)
    frame_motion(joints, work, frame, gravity, stacked[out], stacked[out + 1], stacked[out + 2], motion)
