"""Kinematic inversion, every tick: TCP reference twist -> joint reference velocity and position.

Damped least squares, qd = J^T (J J^T + lambda^2 I)^-1 (v - J z) + z, with z = k (q_home - q) the
null-space pull towards `home` (the elbow of the 7-axis arm drifts otherwise) and lambda raised
smoothly as the smallest singular value of J falls below `singular_threshold` (Nakamura's rule),
so that the inversion stays bounded through singularities. Damping lets the posture pull leak
into the TCP's motion, so the pull fades out as the damping rises.

Limits, in this order:
1. joint speed limits: if any joint would exceed `speed_fraction` of its limit, ALL joints are
   scaled by the same factor (scaling joints one by one bends the path and winds the reference
   up; a prototype here oscillated violently that way);
2. joint position margins: towards a limit a joint may move no faster than it can brake to a
   stop at `margin` inside it (sqrt(2 a_max d)); a joint whose scaled speed would is held at
   that speed (its Jacobian column removed) and the rest is solved again, and scaled again, so
   the arm stops at the margin in that direction but stays free in the others (checked after
   the scaling: a fast twist far from every limit must not read as a joint at its margin);
3. joint acceleration limits: the change of qd over a tick is scaled down uniformly so that no
   joint accelerates beyond its limit (the arm's motion stays smooth when a margin or a limit
   takes joints out of the solution, and the tool's inertial wrench stays within what the
   motion estimate can follow);
4. the limits that take precedence over the acceleration limit: the margin brake again (the
   acceleration limit must not carry a joint past its margin) and the TCP speed caps (the
   limits above can bend the motion away from the twist asked for);
5. last, the workspace box, on the motion the joints will actually make (a joint held at its
   margin, damping or a brake can turn the achieved TCP motion into a wall the commanded twist
   kept clear of). Where the reference TCP reaches this tick if the joints stop at its end,
   c = p + J qd_prev dt / 2 (trapezoidal rule), plus a full tick at the new speed, c + J qd dt,
   must stay inside the box, and towards each wall the TCP moves no faster than it can brake to a
   stop there (sqrt(2 a d), a = TCP_BRAKE_M_S2: a reference that stopped dead at the wall left the
   lagging arm to overshoot it). Keeping that every tick keeps the reference TCP inside at every tick
   (by induction: qd = 0 always satisfies it), and the servo, critically damped, approaches its
   reference without overshoot. The box is moved in by the TCP's deflection under the operator's
   push (J times the joints' deflection, below, at most TCP_DEFLECTION_MAX_M), so the arm's true
   TCP stays inside too; a reference past that box moves back in at (the distance) / RECEDE_S.
   When the box bites, the into-wall components of the achieved twist are cut to what the box
   allows by the smallest change of the free joints' speeds (the same joints held; the TCP slides
   along the wall), limited as above; what the acceleration limit left of the cut is cut by a
   second, small change (a residual into-wall speed of 2e-7 m/s at the wall made the scale below
   0: a dead stop from 0.9 rad/s, which clipped a 5 kg tool's motors, shook the arm and faulted);
   then scaled down uniformly until every limit and cap holds (a uniform
   scale towards zero keeps every joint, margin and cap limit that already held).
   Steps 4 and 5 only slow joints down, possibly faster than the acceleration limit.
The margins hold on the measured joints too. The servo resists the operator's push with no more
than its stiffness, so a hand pushing a joint held at its margin bends the arm past the reference
(a few hundredths of a degree; more when the push saturates a motor). The inversion predicts where
the servo's model (wtp.control.servo_model) puts the arm for the references it sent. The measured
joints minus that prediction, low-passed over DEFLECTION_FILTER_S, is the push's deflection: the
servo's lag is not in it. That deflection moves the margin towards the reference by as much, at
most half the margin. A reference already closer to that margin than its deflection moves back
out at (the shortfall) / RECEDE_S. The recede goes through the acceleration limit, and the caps and
the box take precedence over it. Step 4's brake never speeds a joint up. The shift only ever
tightens a margin. Because the lag is predicted, the recede's own motion reaches the deflection
only through the model's error: about 1 ms of lag here (damping 1.2 identified, the simulated servo
critically damped), a loop gain of about 0.1 at RECEDE_S.
q_ref is integrated with the trapezoidal rule, q += (qd_prev + qd) dt / 2, which makes the
servo's Hermite interpolation a constant acceleration over each tick. (With q += qd dt the
interpolated reference overshoots mid-tick and decelerates at the tick's end, so the arm's
acceleration at the sampling instants has the opposite sign of its mean: the compensation then
feeds the tool's inertia back with the wrong sign.)
The twist actually achieved, J qd, is returned for the admittance to take as its state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wtp.control.box import beyond_box, box_scale, cap_scale, towards_wall
from wtp.control.safety import JOINT_MARGIN_MAX_DEG
from wtp.errors import ConfigError, NumericalError
from wtp.jit import checked, gram, kernel, matvec, prepare, rmatvec, smallest_eigenvalue
from wtp.model.chain import ChainKinematics, frame_jacobian
from wtp.model.robot import Kinematics

DEFLECTION_FILTER_S = 0.005
"""Time constant [s] of the low-pass on the arm's deflection (measured joints - the servo model's prediction)."""

RECEDE_S = 0.01
"""A reference inside its deflection-corrected margin (or box) moves back out at (the shortfall) / RECEDE_S."""

TCP_BRAKE_M_S2 = 3.0
"""The reference TCP brakes to a stop at a wall with this deceleration [m/s^2] (sqrt(2 a d), as a joint at its
margin; 6 mm from 0.25 m/s, 0.24 m from 1.2 m/s): stopped dead there, the lagging arm overshot it by 2-9 mm."""

TCP_DEFLECTION_MAX_M = 0.01
"""The box moves in by the TCP's deflection (J times the joints') up to this much [m] per axis."""

OVERPOWERED_DEFLECTION_RAD = math.radians(2.0)
"""A joint deflected this far from the servo's predicted response is overpowered: the push is more than the
servo's torque holds (a hand-guiding push of 100 N deflects a joint by hundredths of a degree)."""
OVERPOWERED_PAST_MARGIN_RAD = math.radians(0.5)
"""Overpowered too: a measured joint half its margin (at least this much) past the margin line."""
OVERPOWERED_PAST_WALL_M = 0.01
"""Overpowered too: the TCP (the reference's plus J times the deflection) this far past a workspace wall [m]."""
OVERPOWERED_PAST_MARGIN, OVERPOWERED_OVERSPEED = 10, 20
"""`DifferentialIK.overpowered` codes: joint i past its margin line is 10 + i, too fast 20 + i (bent: i)."""
OVERPOWERED_SPEED_RATIO = 1.1
"""Overpowered too: a measured joint speed (encoder difference over a tick) above its limit by this factor (the
reference stays within `speed_fraction` of it)."""


@dataclass(frozen=True)
class IKParams:
    """Settings of the inversion: damping [-], singularity threshold [-], null-space gain [1/s], margins."""

    damping_max: float = 0.05
    singular_threshold: float = 0.04
    nullspace_gain: float = 0.5
    joint_margin_rad: float = np.radians(5.0)
    speed_fraction: float = 0.95
    tcp_speed_max_m_s: float = math.inf
    tcp_angular_speed_max_rad_s: float = math.inf
    workspace_min_m: tuple[float, float, float] = (-math.inf, -math.inf, -math.inf)
    workspace_max_m: tuple[float, float, float] = (math.inf, math.inf, math.inf)

    def __post_init__(self):
        for name in ("workspace_min_m", "workspace_max_m"):
            box = np.array(getattr(self, name), dtype=float).reshape(-1)
            if box.shape != (3,) or np.any(np.isnan(box)):
                raise ConfigError("ik", name, f"expected 3 numbers, got {getattr(self, name)!r}")
            box.setflags(write=False)
            object.__setattr__(self, name, box)
        if np.any(self.workspace_min_m >= self.workspace_max_m):
            raise ConfigError("ik", "workspace_min_m", "must be below workspace_max_m on every axis")
        if not (self.damping_max > 0 and self.singular_threshold > 0 and self.nullspace_gain >= 0):
            raise ConfigError("ik", "damping_max/singular_threshold/nullspace_gain", "must be positive")
        if not (0 <= self.joint_margin_rad < math.radians(JOINT_MARGIN_MAX_DEG) and 0 < self.speed_fraction <= 1):
            raise ConfigError("ik", "joint_margin_rad/speed_fraction",
                              f"margin in [0, {JOINT_MARGIN_MAX_DEG:g}) deg, fraction in (0, 1]")


class DifferentialIK:
    """Integrates the reference joints q_ref under a TCP twist; `step` fills `qd`, `q`, `achieved_twist`.

    Attributes after `step`:
        q: the new joint reference [rad]; qd: its velocity [rad/s]; achieved_twist: J qd.
        at_margin: per joint, True where the margin stopped it this tick.
        at_wall: the workspace box slowed the achieved motion this tick.
        servo_state: (7, 3) where the servo's model puts the arm at the current reference's instant (position
            [rad], velocity [rad/s]), and the deflection: the measured joints minus that position, low-passed [rad].
        deflection: (7,) that last column.
        joints_at_margin: how many joints the margins stopped this tick.
        tcp_speed: the achieved linear speed of the frame |J qd| [m/s].
        p_tcp: the reference TCP position at the tick's start [m] (world).
        frame_positions: (k, 3) the positions [m] (world) of `also_frames` at the tick's start.
        speed_scale: the common factor applied for the speed limits (1 when none bit).

    The Jacobian comes from the compiled chain kinematics read from the Pinocchio model
    (wtp.model.chain), evaluated once per tick: by `jacobian()` if the caller needs the tick
    start's placements before `step`, else by `step`.
    """

    def __init__(self, kinematics: Kinematics, params: IKParams, dt: float, frame: str = "tcp",
                 also_frames: tuple[str, ...] = (), servo: tuple[np.ndarray, np.ndarray] | None = None):
        self.kinematics = kinematics
        self.params = params
        self.dt = dt
        self.frame_id = kinematics.frame_ids[frame]
        self.chain = ChainKinematics(kinematics.model)
        self._frame = self.chain.frame(frame)
        self._also_frames = (np.stack([self.chain.frame(name) for name in also_frames]) if also_frames
                             else np.zeros((0, 13)))
        self.frame_positions = np.zeros((len(also_frames), 3))
        self._placement = np.zeros(12)  # the frame's rotation (9, row-major) and position at the tick's start
        self._evaluated = False  # the Jacobian and placements are those of the current q
        limits = kinematics.limits
        self.lower = limits.position_lower + params.joint_margin_rad
        self.upper = limits.position_upper - params.joint_margin_rad
        self.speed_max = limits.velocity * params.speed_fraction
        self.brake = limits.acceleration * 0.5  # deceleration allowed when nearing a margin [rad/s^2]
        self.velocity_step_max = limits.acceleration * dt
        self._two_brake = 2.0 * self.brake
        self.home = kinematics.home.copy()
        n = kinematics.nq
        self.q = kinematics.home.copy()
        self.qd = np.zeros(n)
        self.achieved_twist = np.zeros(6)
        self.at_margin = np.zeros(n, dtype=bool)
        self.at_wall = False
        self.p_tcp = self._placement[9:]
        self.speed_scale = 1.0
        self.min_singular_value = 1.0
        self.joints_at_margin = 0
        self.tcp_speed = 0.0
        self.overpowered = -1  # the last step's: -1, or where and how (`_inversion_step`)
        self.J = np.zeros((6, n))
        self.servo_state = np.zeros((n, 3))
        self.q_measured_last = kinematics.home.copy()  # the last tick's measured joints, for their speed [rad]
        self.deflection = self.servo_state[:, 2]
        # one tick of the servo: [q, qd] <- Phi [q, qd] + Gamma [q0, qd0, q1, qd1] (default: it tracks exactly)
        phi, gamma = servo if servo is not None else (np.zeros((2, 2)), np.array([[0, 0, 1.0, 0], [0, 0, 0, 1.0]]))
        self._servo = np.ascontiguousarray(np.hstack([phi, gamma]), dtype=float)
        self._jacobian_arguments = (self.chain.joints, self.chain.work, self.q, self._frame, self.J, self._placement,
                                    self._also_frames, self.frame_positions)
        p = params  # `step`'s arguments after the twist (params is frozen; the buffers are updated in place)
        self._step_arguments = (
            self.q, self.qd, self.home, self.lower, self.upper, self.speed_max, self._two_brake,
            self.velocity_step_max, self.dt, self._servo, self.servo_state,
            min(dt / DEFLECTION_FILTER_S, 1.0), 1.0 / RECEDE_S,
            0.5 * params.joint_margin_rad, max(0.5 * params.joint_margin_rad, OVERPOWERED_PAST_MARGIN_RAD),
            self.q_measured_last, OVERPOWERED_SPEED_RATIO / params.speed_fraction, p.nullspace_gain, p.damping_max, p.singular_threshold,
            p.tcp_speed_max_m_s, p.tcp_angular_speed_max_rad_s, self.p_tcp, p.workspace_min_m, p.workspace_max_m,
            2.0 * TCP_BRAKE_M_S2, self.achieved_twist, self.at_margin)
        prepare(frame_jacobian, *self._jacobian_arguments)
        prepare(_inversion_step, self.J, np.zeros(6), self.q, *self._step_arguments)

    def reset(self, q: np.ndarray) -> None:
        self.q[:] = q
        self.qd.fill(0.0)
        self.achieved_twist.fill(0.0)
        self.at_margin.fill(False)
        self.at_wall = False
        self.joints_at_margin = 0
        self.tcp_speed = 0.0
        self.overpowered = -1
        self.q_measured_last[:] = q
        self.servo_state[:, 0] = q
        self.servo_state[:, 1:] = 0.0
        self._evaluated = False

    def jacobian(self) -> np.ndarray:
        """The frame's world-aligned Jacobian at the current q_ref; also fills p_tcp and frame_positions."""
        frame_jacobian(*self._jacobian_arguments)
        self._evaluated = True
        return self.J

    def step(self, twist: np.ndarray, q_measured: np.ndarray | None = None) -> np.ndarray:
        """One tick: solve for qd under the limits, integrate q, return qd.

        q_measured: (7,) the measured joints [rad] at the instant of the current reference q (the
        margins hold on them too); default: the reference itself (no deflection).
        """
        J = self.J if self._evaluated else self.jacobian()
        self._evaluated = False
        q_measured = self.q if q_measured is None else checked(q_measured, self.q.shape, "q_measured")
        (self.min_singular_value, self.speed_scale, solved, self.at_wall, self.joints_at_margin, self.tcp_speed,
         self.overpowered) = _inversion_step(J, checked(twist, (6,), "twist"), q_measured, *self._step_arguments)
        if not solved:
            raise NumericalError("IK: the damped normal matrix is not positive definite")
        return self.qd


@kernel
def _inversion_step(J, twist, q_measured, q, qd, home, lower, upper, speed_max, two_brake, velocity_step_max, dt,
                    servo, servo_state, deflection_gain, recede_rate, deflection_max, past_margin_max, q_measured_last,
                    overspeed_ratio, nullspace_gain, damping_max, singular_threshold, tcp_speed_max, tcp_angular_speed_max, p_tcp,
                    workspace_min, workspace_max, two_brake_tcp, achieved_twist, at_margin):
    """The module docstring's step, in place on q, qd, achieved_twist, at_margin, servo_state.

    Returns (smallest singular value of J, common speed scale, solved, stopped at the box, joints at their
    margin, the achieved linear TCP speed [m/s], overpowered); solved is False when the damped normal matrix
    was not positive definite; overpowered is -1, or where and how the measured arm shows a push (or a load)
    its servo does not hold: joint i bent (i), past its margin line (OVERPOWERED_PAST_MARGIN + i), too fast
    (OVERPOWERED_OVERSPEED + i), or past the box's x, y, z wall (7-9).
    """
    n = q.shape[0]
    m = J.shape[0]
    sigma_min = math.sqrt(max(smallest_eigenvalue(gram(J, np.empty((m, m))), np.empty((m, m))), 0.0))
    lam2 = 0.0
    if sigma_min < singular_threshold:
        lam2 = (1.0 - (sigma_min / singular_threshold) ** 2) * damping_max ** 2
    # damping lets the posture pull leak into the TCP's motion: fade it out near singularities
    pull = nullspace_gain * (1.0 - lam2 / damping_max ** 2) ** 2
    z = np.empty(n)
    for i in range(n):
        z[i] = pull * (home[i] - q[i])

    # towards a margin no faster than the joint can brake to a stop there; the margin moved in by the arm's
    # deflection (fastest < 0: the reference must move back out at least that fast); brake_*: never < 0
    speeds = np.empty((4, n))  # one allocation for the four (a tick's kernel calls are counted in microseconds)
    fastest_up, fastest_down, brake_up, brake_down = speeds[0], speeds[1], speeds[2], speeds[3]
    passed = False  # a margin moved in by the deflection is passed: the reference recedes (step 6)
    overpowered = -1
    deflection = servo_state[:, 2]
    for i in range(n):
        offset = q_measured[i] - servo_state[i, 0]
        if math.isfinite(offset):  # an encoder that reads NaN must not disable the margins
            deflection[i] += deflection_gain * (offset - deflection[i])
            if overpowered < 0:
                if abs(deflection[i]) > OVERPOWERED_DEFLECTION_RAD:
                    overpowered = i
                elif q_measured[i] > upper[i] + past_margin_max or q_measured[i] < lower[i] - past_margin_max:
                    overpowered = OVERPOWERED_PAST_MARGIN + i
                elif abs(q_measured[i] - q_measured_last[i]) > speed_max[i] * overspeed_ratio * dt:
                    overpowered = OVERPOWERED_OVERSPEED + i
            q_measured_last[i] = q_measured[i]
        shift = min(abs(deflection[i]), deflection_max)
        room_up = upper[i] - q[i] - (shift if deflection[i] > 0.0 else 0.0)
        room_down = q[i] - lower[i] - (shift if deflection[i] < 0.0 else 0.0)
        fastest_up[i] = _fastest_towards(room_up, two_brake[i], dt, recede_rate)
        fastest_down[i] = _fastest_towards(room_down, two_brake[i], dt, recede_rate)
        brake_up[i] = max(fastest_up[i], 0.0)
        brake_down[i] = max(fastest_down[i], 0.0)
        passed = passed or fastest_up[i] < 0.0 or fastest_down[i] < 0.0
    free = np.empty(n, dtype=np.bool_)
    fixed_qd = np.zeros(n)
    for i in range(n):
        free[i] = True
        at_margin[i] = False
    new_qd = np.empty(n)
    if not _damped_solve(J, twist, z, free, fixed_qd, lam2, 0.0, singular_threshold, new_qd):
        return sigma_min, 1.0, False, False, 0, 0.0, overpowered
    speed_scale = 1.0
    while True:
        # 1. speed limits: all joints scaled by one factor (held joints only slow down)
        ratio = 0.0
        for i in range(n):
            ratio = max(ratio, abs(new_qd[i]) / speed_max[i])
        if ratio > 1.0:
            speed_scale /= ratio
            for i in range(n):
                new_qd[i] /= ratio
        # 2. margins: hold the joints that would move faster than they can brake; solve for the rest
        over = False
        for i in range(n):
            if free[i] and (new_qd[i] > fastest_up[i] or new_qd[i] < -fastest_down[i]):
                fixed_qd[i] = min(max(new_qd[i], -fastest_down[i]), fastest_up[i])
                free[i] = False
                at_margin[i] = True
                over = True
        if not over:
            break
        if not _damped_solve(J, twist, z, free, fixed_qd, lam2, 0.0, singular_threshold, new_qd):
            return sigma_min, 1.0, False, False, 0, 0.0, overpowered

    # 3. acceleration limits, 4. the margin brake again and the TCP speed caps
    _limit_acceleration(qd, velocity_step_max, new_qd)
    _brake_at_margins(brake_up, brake_down, new_qd, at_margin)
    matvec(J, new_qd, achieved_twist)
    _scale(cap_scale(achieved_twist, tcp_speed_max, tcp_angular_speed_max), new_qd, achieved_twist)

    # 5. the workspace box on the motion the joints will make
    carried = np.empty(m)  # the TCP's motion over this tick if the joints stop at its end, / (dt / 2)
    matvec(J, qd, carried)
    stop = np.empty(3)  # where the reference TCP reaches this tick if the joints stop at its end
    box = np.empty((2, 3))  # the box moved in by the push's deflection of the TCP (J deflection)
    box_min, box_max = box[0], box[1]
    for i in range(3):
        stop[i] = p_tcp[i] + carried[i] * (0.5 * dt)
        bent = 0.0
        for j in range(n):
            bent += J[i, j] * deflection[j]
        if overpowered < 0 and (p_tcp[i] + bent > workspace_max[i] + OVERPOWERED_PAST_WALL_M
                                or p_tcp[i] + bent < workspace_min[i] - OVERPOWERED_PAST_WALL_M):
            overpowered = 7 + i
        bent = min(max(bent, -TCP_DEFLECTION_MAX_M), TCP_DEFLECTION_MAX_M)
        box_min[i] = workspace_min[i] - min(bent, 0.0)
        box_max[i] = workspace_max[i] - max(bent, 0.0)
    at_wall = False
    outside = False  # the reference is past the box moved in by the deflection: it recedes
    for i in range(3):
        outside = outside or stop[i] < box_min[i] or stop[i] > box_max[i]
    if outside or box_scale(stop, achieved_twist, dt, box_min, box_max, two_brake_tcp) < 1.0:
        at_wall = True
        # slide along the wall: the into-wall components cut to what the box allows, the same joints held
        # (those the margins stopped)
        target = achieved_twist.copy()
        for i in range(3):  # past a wall (the deflection's box), back inside at (the distance) / RECEDE_S
            low, high = box_min[i] - stop[i], box_max[i] - stop[i]
            target[i] = min(max(target[i], low * recede_rate if low > 0.0 else -towards_wall(-low, two_brake_tcp, dt)),
                            high * recede_rate if high < 0.0 else towards_wall(high, two_brake_tcp, dt))
        # the smallest change of the free joints' speeds that makes the cut (a new solve of the whole twist, shrunk
        # by the acceleration limit, left the uniform scale below to stop fast-turning joints dead)
        for i in range(m):
            target[i] -= achieved_twist[i]
        for i in range(n):
            free[i] = not at_margin[i]
            fixed_qd[i] = 0.0
        change = np.empty(n)
        # damped for the free joints' own singularity: the slide's recede must not ask 1e5 rad/s of them
        if _damped_solve(J, target, np.zeros(n), free, fixed_qd, lam2, damping_max, singular_threshold, change):
            for i in range(n):
                change[i] += new_qd[i]
            _limit_acceleration(qd, velocity_step_max, change)
            for i in range(n):
                new_qd[i] = change[i]
            # what the acceleration limit left of the cut (a tiny into-wall speed there made the scale below 0: a
            # dead stop from 0.9 rad/s that clipped a heavy tool's motors), cut by a second, small change
            matvec(J, new_qd, target)
            for i in range(3):
                v = target[i]
                target[i] = min(max(v, -towards_wall(stop[i] - box_min[i], two_brake_tcp, dt)),
                                towards_wall(box_max[i] - stop[i], two_brake_tcp, dt)) - v
            for i in range(3, m):
                target[i] = 0.0
            if _damped_solve(J, target, np.zeros(n), free, fixed_qd, lam2, damping_max, singular_threshold, change):
                for i in range(n):
                    new_qd[i] += change[i]
        # a uniform scale towards zero keeps every limit that holds and reaches the others (qd = 0 holds all)
        scale = 1.0
        for i in range(n):
            scale = min(scale, speed_max[i] / max(abs(new_qd[i]), 1e-300))
            if new_qd[i] > brake_up[i]:
                scale = min(scale, brake_up[i] / new_qd[i])
            elif new_qd[i] < -brake_down[i]:
                scale = min(scale, brake_down[i] / -new_qd[i])
        matvec(J, new_qd, achieved_twist)
        scale = min(scale, cap_scale(achieved_twist, tcp_speed_max, tcp_angular_speed_max))
        scale = min(scale, box_scale(stop, achieved_twist, dt, box_min, box_max, two_brake_tcp))
        _scale(scale, new_qd, achieved_twist)

    # 6. a reference inside its deflection-corrected margin moves back out, within the acceleration limit and as
    #    far as the TCP caps and the box allow (the uniform scalings above would slow the recede with the rest)
    if passed:
        _recede(J, qd, fastest_up, fastest_down, velocity_step_max, stop, dt, tcp_speed_max, tcp_angular_speed_max,
                box_min, box_max, new_qd, achieved_twist, at_margin)

    held = 0
    for i in range(n):
        q_next = min(max(q[i] + (qd[i] + new_qd[i]) * (0.5 * dt), lower[i]), upper[i])
        x, v = servo_state[i, 0], servo_state[i, 1]  # the servo's model over the tick to the new reference
        servo_state[i, 0] = servo[0, 0] * x + servo[0, 1] * v + servo[0, 2] * q[i] + servo[0, 3] * qd[i] \
            + servo[0, 4] * q_next + servo[0, 5] * new_qd[i]
        servo_state[i, 1] = servo[1, 0] * x + servo[1, 1] * v + servo[1, 2] * q[i] + servo[1, 3] * qd[i] \
            + servo[1, 4] * q_next + servo[1, 5] * new_qd[i]
        q[i] = q_next
        qd[i] = new_qd[i]
        if at_margin[i]:
            held += 1
    tcp_speed = math.sqrt(achieved_twist[0] * achieved_twist[0] + achieved_twist[1] * achieved_twist[1]
                          + achieved_twist[2] * achieved_twist[2])
    return sigma_min, speed_scale, True, at_wall, held, tcp_speed, overpowered


@kernel
def _fastest_towards(room, two_brake, dt, recede_rate):
    """The fastest speed [rad/s] towards a margin `room` [rad] away that still stops there: sqrt(2 a room),
    and no more than the room in one tick; with the margin passed (room < 0), minus the recede speed."""
    if room < 0.0:
        return room * recede_rate
    return min(math.sqrt(room * two_brake), room / dt)


@kernel
def _recede(J, qd, fastest_up, fastest_down, velocity_step_max, stop, dt, tcp_speed_max, tcp_angular_speed_max,
            workspace_min, workspace_max, new_qd, achieved_twist, at_margin):
    """Per joint whose margin is passed (fastest < 0), new_qd moved to the recede speed (as far as its acceleration
    limit allows), then the whole move scaled by the largest s in [0, 1] that keeps the achieved twist within the
    caps and the box as well as it was, or no further past the box (bisection: the s that keep them are an
    interval that holds 0)."""
    n, m = new_qd.shape[0], achieved_twist.shape[0]
    push = np.zeros(n)
    pushed = False
    for i in range(n):
        target = new_qd[i]
        if fastest_down[i] < 0.0:
            target = max(target, min(-fastest_down[i], qd[i] + velocity_step_max[i]))
        if fastest_up[i] < 0.0:
            target = min(target, max(fastest_up[i], qd[i] - velocity_step_max[i]))
        if target != new_qd[i]:
            push[i] = target - new_qd[i]
            at_margin[i] = True
            pushed = True
    if not pushed:
        return
    extra = matvec(J, push, np.empty(m))
    cap_before = min(cap_scale(achieved_twist, tcp_speed_max, tcp_angular_speed_max), 1.0)
    beyond_before = beyond_box(stop, achieved_twist, dt, workspace_min, workspace_max)
    trial = np.empty(m)
    low, high, s = 0.0, 1.0, 1.0
    for _ in range(40):
        for i in range(m):
            trial[i] = achieved_twist[i] + s * extra[i]
        if (cap_scale(trial, tcp_speed_max, tcp_angular_speed_max) >= cap_before
                and beyond_box(stop, trial, dt, workspace_min, workspace_max) <= beyond_before):
            if s == high:
                break
            low = s
        else:
            high = s
        s = 0.5 * (low + high)
    s = low if s != high else s
    for i in range(n):
        new_qd[i] += s * push[i]
    for i in range(m):
        achieved_twist[i] += s * extra[i]


@kernel
def _limit_acceleration(qd, velocity_step_max, new_qd):
    """The change from qd to new_qd over the tick scaled down uniformly to the joints' acceleration limits."""
    ratio = 0.0
    for i in range(qd.shape[0]):
        ratio = max(ratio, abs(new_qd[i] - qd[i]) / velocity_step_max[i])
    if ratio > 1.0:
        for i in range(qd.shape[0]):
            new_qd[i] = qd[i] + (new_qd[i] - qd[i]) / ratio


@kernel
def _brake_at_margins(fastest_up, fastest_down, new_qd, at_margin):
    """Per joint, no faster towards a margin than it can brake to a stop there (marks the joints it slows)."""
    for i in range(new_qd.shape[0]):
        if new_qd[i] > fastest_up[i] or new_qd[i] < -fastest_down[i]:
            new_qd[i] = min(max(new_qd[i], -fastest_down[i]), fastest_up[i])
            at_margin[i] = True


@kernel
def _scale(scale, qd, twist):
    if scale < 1.0:
        for i in range(qd.shape[0]):
            qd[i] *= scale
        for i in range(twist.shape[0]):
            twist[i] *= scale


@kernel
def _damped_solve(J, twist, z, free, fixed_qd, lam2, damping_max, singular_threshold, qd):
    """qd = Jf^T (Jf Jf^T + lam2 I)^-1 (v - J_fixed qd_fixed - Jf z_f) + z_f over the free joints.

    Fixed joints keep fixed_qd. With joints fixed and damping_max > 0, lam2 is at least Nakamura's rule for
    Jf's own smallest singular value: the free joints can be singular where the whole arm is not (the box's
    slide with joint 6 held asked 1e5 rad/s). Steps 1-2 pass 0: there the exact direction scaled down is what
    the operator feels (damped, singular_path's hand missed its target by 189 mm). A Cholesky solve of the 6x6
    system; False if it is not positive definite.
    """
    m, n = J.shape
    base = np.empty(n)  # z on the free joints, the held speed on the others
    for j in range(n):
        base[j] = z[j] if free[j] else fixed_qd[j]
    Jf = np.empty((m, n))  # J without the fixed joints' columns
    for i in range(m):
        for j in range(n):
            Jf[i, j] = J[i, j] if free[j] else 0.0
    A = gram(Jf, np.empty((m, m)))
    held = False
    for j in range(n):
        held = held or not free[j]
    if held and damping_max > 0.0:
        sigma2 = max(smallest_eigenvalue(A, np.empty((m, m))), 0.0)
        if sigma2 < singular_threshold * singular_threshold:
            lam2 = max(lam2, (1.0 - sigma2 / (singular_threshold * singular_threshold)) * damping_max * damping_max)
    rhs = matvec(J, base, np.empty(m))
    for i in range(m):
        rhs[i] = twist[i] - rhs[i]
    L = np.zeros((m, m))
    for i in range(m):
        A[i, i] += lam2 + 1e-12
        for k in range(i + 1):
            total = A[i, k]
            for j in range(k):
                total -= L[i, j] * L[k, j]
            if i == k:
                if total <= 0.0:
                    return False
                L[i, i] = math.sqrt(total)
            else:
                L[i, k] = total / L[k, k]
    y = np.empty(m)
    for i in range(m):  # L y = rhs
        total = rhs[i]
        for j in range(i):
            total -= L[i, j] * y[j]
        y[i] = total / L[i, i]
    for i in range(m - 1, -1, -1):  # L^T x = y
        total = y[i]
        for j in range(i + 1, m):
            total -= L[j, i] * y[j]
        y[i] = total / L[i, i]
    rmatvec(Jf, y, qd)
    for j in range(n):
        qd[j] += base[j]
    return True
