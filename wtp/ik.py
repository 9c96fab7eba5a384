"""Kinematic inversion, every tick: TCP reference twist -> joint reference velocity and position.

Damped least squares, qd = J^T (J J^T + lambda^2 I)^-1 (v - J z) + z, with z = k (q_home - q) the
null-space pull towards `home` (the elbow of the 7-axis arm drifts otherwise) and lambda raised
smoothly as the smallest singular value of J falls below `singular_threshold` (Nakamura's rule),
so that the inversion stays bounded through singularities. Damping lets the posture pull leak
into the TCP's motion, so the pull fades out as the damping rises.

Limits, in this order:
1. joint position margins: towards a limit a joint may move no faster than it can brake to a
   stop at `margin` inside it (sqrt(2 a_max d)); a joint that would is held at that speed (its
   Jacobian column removed) and the rest is solved again, so the arm stops at the margin in
   that direction but stays free in the others;
2. joint speed limits: if any joint would exceed `speed_fraction` of its limit, ALL joints are
   scaled by the same factor (scaling joints one by one bends the path and winds the reference
   up; a prototype here oscillated violently that way);
3. joint acceleration limits: the change of qd over a tick is scaled down uniformly so that no
   joint accelerates beyond its limit (the arm's motion stays smooth when a margin or a limit
   takes joints out of the solution, and the tool's inertial wrench stays within what the
   motion estimate can follow).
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
from scipy.linalg import lapack

from wtp.errors import ConfigError
from wtp.robot import Kinematics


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
        self._inverse_speed_max = 1.0 / self.speed_max
        self._inverse_velocity_step_max = 1.0 / self.velocity_step_max
        self._fastest_up = np.zeros(kinematics.nq)
        self._fastest_down = np.zeros(kinematics.nq)
        self.home = kinematics.home.copy()
        n = kinematics.nq
        self.q = kinematics.home.copy()
        self.qd = np.zeros(n)
        self.achieved_twist = np.zeros(6)
        self.at_margin = np.zeros(n, dtype=bool)
        self.speed_scale = 1.0
        self.min_singular_value = 1.0
        self.J = np.zeros((6, n))
        self._Jw = np.zeros((6, n))
        self._A = np.zeros((6, 6))
        self._JJt = np.zeros((6, 6))
        self._z = np.zeros(n)
        self._rhs = np.zeros(6)
        self._qd_new = np.zeros(n)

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
        J = self.jacobian()
        z = self._z
        np.subtract(self.home, self.q, out=z)
        z *= self.params.nullspace_gain
        self.at_margin.fill(False)
        lam2 = self._damping_squared(J)
        if lam2 > 0.0:
            # damping lets the posture pull leak into the TCP's motion: fade it out near singularities
            z *= (1.0 - lam2 / self.params.damping_max**2) ** 2
        qd = self._solve_all(J, twist, z, lam2)
        self._update_braking_speeds()
        over = self._too_fast_for_margins(qd)
        if over.any():
            qd = self._respect_margins(J, twist, z, lam2, qd, over)
        ratio = float(np.max(np.abs(qd) * self._inverse_speed_max))
        self.speed_scale = 1.0 if ratio <= 1.0 else 1.0 / ratio
        if ratio > 1.0:
            qd *= self.speed_scale
        change = qd - self.qd
        ratio = float(np.max(np.abs(change) * self._inverse_velocity_step_max))
        if ratio > 1.0:
            qd = self.qd + change / ratio
        # the acceleration limit must not carry a joint past its margin: a last per-joint brake
        over = self._too_fast_for_margins(qd)
        if over.any():
            np.clip(qd, -self._fastest_down, self._fastest_up, out=qd)
            self.at_margin |= over
        np.dot(J, qd, out=self.achieved_twist)
        self._cap_tcp_speed(qd)
        self.q += (self.qd + qd) * (0.5 * self.dt)
        np.clip(self.q, self.lower, self.upper, out=self.q)
        self.qd[:] = qd
        return self.qd

    def _cap_tcp_speed(self, qd: np.ndarray) -> None:
        """The limits above can bend the motion away from the twist asked for; the TCP speed cap must still hold."""
        v = self.achieved_twist
        speed = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
        angular = math.sqrt(v[3] ** 2 + v[4] ** 2 + v[5] ** 2)
        scale = min(1.0, self.params.tcp_speed_max_m_s / speed if speed > 0 else 1.0,
                    self.params.tcp_angular_speed_max_rad_s / angular if angular > 0 else 1.0)
        if scale < 1.0:
            qd *= scale
            v *= scale

    def _update_braking_speeds(self) -> None:
        """Per joint, the fastest speed towards each margin from which it can still brake to a stop there."""
        for fastest, room in ((self._fastest_up, self.upper - self.q), (self._fastest_down, self.q - self.lower)):
            np.maximum(room, 0.0, out=room)
            np.sqrt(room * self._two_brake, out=fastest)
            np.minimum(fastest, room / self.dt, out=fastest)

    def _too_fast_for_margins(self, qd: np.ndarray) -> np.ndarray:
        """Joints that would move faster towards their margin than they can brake (bool mask)."""
        return (qd > self._fastest_up) | (qd < -self._fastest_down)

    def _respect_margins(self, J, twist, z, lam2, qd, over: np.ndarray) -> np.ndarray:
        """Hold every joint that would move faster than it can brake at its margin; solve again for the rest."""
        free = np.ones(qd.shape[0], dtype=bool)
        fixed_qd = np.zeros(qd.shape[0])
        while over.any():
            fixed_qd[over] = np.clip(qd[over], -self._fastest_down[over], self._fastest_up[over])
            free &= ~over
            self.at_margin |= over
            qd = self._solve(J, twist, z, free, fixed_qd, lam2)
            over = free & self._too_fast_for_margins(qd)
        return qd

    def _damping_squared(self, J: np.ndarray) -> float:
        """lambda^2 from the smallest singular value of J; keeps J J^T for the solve."""
        np.dot(J, J.T, out=self._JJt)
        eigenvalues = lapack.dsyev(self._JJt, compute_v=0)[0]
        sigma_min = math.sqrt(max(eigenvalues[0], 0.0))
        self.min_singular_value = sigma_min
        eps = self.params.singular_threshold
        if sigma_min >= eps:
            return 0.0
        return (1.0 - (sigma_min / eps) ** 2) * self.params.damping_max ** 2

    def _solve_all(self, J, twist, z, lam2) -> np.ndarray:
        """qd = J^T (J J^T + lam2 I)^-1 (v - J z) + z, every joint free."""
        rhs = self._rhs
        np.dot(J, z, out=rhs)
        np.subtract(twist, rhs, out=rhs)
        A = self._A
        A[:] = self._JJt  # J J^T, from _damping_squared
        y = self._damped_solve(A, rhs, lam2)
        qd = self._qd_new
        np.dot(J.T, y, out=qd)
        qd += z
        return qd

    @staticmethod
    def _damped_solve(A: np.ndarray, rhs: np.ndarray, lam2: float) -> np.ndarray:
        """y = (A + lam2 I)^-1 rhs for the symmetric positive semi-definite 6x6 A (modified in place)."""
        A.flat[::7] += lam2 + 1e-12
        _, y, info = lapack.dposv(A, rhs)
        if info != 0:
            raise FloatingPointError(f"IK: the damped normal matrix is not positive definite (info={info})")
        return y

    def _solve(self, J, twist, z, free, fixed_qd, lam2) -> np.ndarray:
        """qd = Jf^T (Jf Jf^T + lam2 I)^-1 (v - J_fixed qd_fixed - Jf z_f) + z_f on the free joints."""
        Jw = self._Jw
        np.multiply(J, free, out=Jw)
        rhs = self._rhs
        np.subtract(twist, J @ np.where(free, z, fixed_qd), out=rhs)
        A = self._A
        np.dot(Jw, Jw.T, out=A)
        y = self._damped_solve(A, rhs, lam2)
        return Jw.T @ y + np.where(free, z, fixed_qd)
