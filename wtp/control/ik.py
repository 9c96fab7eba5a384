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
4. last, the two limits that take precedence over the acceleration limit: the margin brake
   again (the acceleration limit must not carry a joint past its margin) and the TCP speed
   caps (the limits above can bend the motion away from the twist asked for). Both only slow
   joints down, possibly faster than the acceleration limit.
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
import pinocchio as pin

from wtp.errors import ConfigError, NumericalError
from wtp.jit import checked, gram, kernel, matvec, rmatvec, smallest_eigenvalue
from wtp.model.robot import Kinematics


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

    def __post_init__(self):
        if not (self.damping_max > 0 and self.singular_threshold > 0 and self.nullspace_gain >= 0):
            raise ConfigError("ik", "damping_max/singular_threshold/nullspace_gain", "must be positive")
        if not (0 <= self.joint_margin_rad < 0.5 and 0 < self.speed_fraction <= 1):
            raise ConfigError("ik", "joint_margin_rad/speed_fraction", "margin in [0, 0.5) rad, fraction in (0, 1]")


class DifferentialIK:
    """Integrates the reference joints q_ref under a TCP twist; `step` fills `qd`, `q`, `achieved_twist`.

    Attributes after `step`:
        q: the new joint reference [rad]; qd: its velocity [rad/s]; achieved_twist: J qd.
        at_margin: per joint, True where the margin stopped it this tick.
        speed_scale: the common factor applied for the speed limits (1 when none bit).
    """

    def __init__(self, kinematics: Kinematics, params: IKParams, dt: float, frame: str = "tcp"):
        self.kinematics = kinematics
        self.params = params
        self.dt = dt
        self.frame_id = kinematics.frame_ids[frame]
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
        self.speed_scale = 1.0
        self.min_singular_value = 1.0
        self.J = np.zeros((6, n))

    def reset(self, q: np.ndarray) -> None:
        self.q[:] = q
        self.qd.fill(0.0)
        self.achieved_twist.fill(0.0)
        self.at_margin.fill(False)

    def jacobian(self) -> np.ndarray:
        """The frame's world-aligned Jacobian at the current q_ref (kinematics must be updated at q)."""
        model, data = self.kinematics.model, self.kinematics.data
        pin.computeJointJacobians(model, data, self.q)
        self.J[:] = pin.getFrameJacobian(model, data, self.frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return self.J

    def step(self, twist: np.ndarray) -> np.ndarray:
        """One tick: solve for qd under the limits, integrate q, return qd."""
        p = self.params
        self.min_singular_value, self.speed_scale, solved = _inversion_step(
            self.jacobian(), checked(twist, (6,), "twist"), self.q, self.qd, self.home, self.lower, self.upper, self.speed_max,
            self._two_brake, self.velocity_step_max, self.dt, p.nullspace_gain, p.damping_max,
            p.singular_threshold, p.tcp_speed_max_m_s, p.tcp_angular_speed_max_rad_s,
            self.achieved_twist, self.at_margin)
        if not solved:
            raise NumericalError("IK: the damped normal matrix is not positive definite")
        return self.qd


@kernel
def _inversion_step(J, twist, q, qd, home, lower, upper, speed_max, two_brake, velocity_step_max, dt,
                    nullspace_gain, damping_max, singular_threshold, tcp_speed_max, tcp_angular_speed_max,
                    achieved_twist, at_margin):
    """The module docstring's step, in place on q, qd, achieved_twist, at_margin.

    Returns (smallest singular value of J, common speed scale, solved); solved is False when
    the damped normal matrix was not positive definite.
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

    # towards a margin no faster than the joint can brake to a stop there
    fastest_up = np.empty(n)
    fastest_down = np.empty(n)
    for i in range(n):
        room_up = max(upper[i] - q[i], 0.0)
        room_down = max(q[i] - lower[i], 0.0)
        fastest_up[i] = min(math.sqrt(room_up * two_brake[i]), room_up / dt)
        fastest_down[i] = min(math.sqrt(room_down * two_brake[i]), room_down / dt)
    free = np.empty(n, dtype=np.bool_)
    fixed_qd = np.zeros(n)
    for i in range(n):
        free[i] = True
        at_margin[i] = False
    new_qd = np.empty(n)
    if not _damped_solve(J, twist, z, free, fixed_qd, lam2, new_qd):
        return sigma_min, 1.0, False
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
        if not _damped_solve(J, twist, z, free, fixed_qd, lam2, new_qd):
            return sigma_min, 1.0, False

    # 3. acceleration limits: the change over the tick scaled down uniformly
    ratio = 0.0
    for i in range(n):
        ratio = max(ratio, abs(new_qd[i] - qd[i]) / velocity_step_max[i])
    if ratio > 1.0:
        for i in range(n):
            new_qd[i] = qd[i] + (new_qd[i] - qd[i]) / ratio
    # the acceleration limit must not carry a joint past its margin: a last per-joint brake
    for i in range(n):
        if new_qd[i] > fastest_up[i] or new_qd[i] < -fastest_down[i]:
            new_qd[i] = min(max(new_qd[i], -fastest_down[i]), fastest_up[i])
            at_margin[i] = True

    # the limits can bend the motion away from the twist asked for: the TCP speed caps must still hold
    matvec(J, new_qd, achieved_twist)
    speed = math.sqrt(achieved_twist[0] ** 2 + achieved_twist[1] ** 2 + achieved_twist[2] ** 2)
    angular = math.sqrt(achieved_twist[3] ** 2 + achieved_twist[4] ** 2 + achieved_twist[5] ** 2)
    scale = 1.0
    if speed > 0.0:
        scale = min(scale, tcp_speed_max / speed)
    if angular > 0.0:
        scale = min(scale, tcp_angular_speed_max / angular)
    if scale < 1.0:
        for i in range(n):
            new_qd[i] *= scale
        for i in range(achieved_twist.shape[0]):
            achieved_twist[i] *= scale

    for i in range(n):
        q[i] = min(max(q[i] + (qd[i] + new_qd[i]) * (0.5 * dt), lower[i]), upper[i])
        qd[i] = new_qd[i]
    return sigma_min, speed_scale, True


@kernel
def _damped_solve(J, twist, z, free, fixed_qd, lam2, qd):
    """qd = Jf^T (Jf Jf^T + lam2 I)^-1 (v - J_fixed qd_fixed - Jf z_f) + z_f over the free joints.

    Fixed joints keep fixed_qd. A Cholesky solve of the 6x6 system; False if it is not
    positive definite.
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
