"""A teach session's per-tick record in memory (`SessionLog`) and the one kernel that fills a tick of it.

Each tick the session hands its numbers (the measured joints, the TCP pose at them, the
controller's wrenches, the simulator's truth) to `fill_tick`, which writes the log's row and,
when the session records, the recorder's row (laid out as `Recorder.row_layout`) in one compiled
call instead of some twenty numpy assignments.
"""

from __future__ import annotations

import numpy as np

from wtp.jit import kernel, quaternion_xyzw

__all__ = ["RECORDED_FIELDS", "SessionLog", "fill_tick", "recorded_offsets"]

RECORDED_FIELDS = ("q", "qd", "tau", "tcp_position", "tcp_quaternion_xyzw", "wrench.raw", "wrench.noncontact",
                   "wrench.contact", "wrench.contact_unthresholded", "wrench.operator_truth", "q_reference",
                   "qd_reference")
"""The per-tick fields of a teach recording, in the order of `fill_tick`'s sources."""


class SessionLog:
    """Per-tick arrays kept in memory for the summary and the significant-pose extraction (grows as needed)."""

    COLUMNS = {"time_s": (), "q": (7,), "tcp_position": (3,), "tcp_quaternion_xyzw": (4,),
               "contact_error": (6,), "tick_us": (), "hands_on": (), "q_true": (7,), "qd_true": (7,), "tcp_true": (3,),
               "controlling": (), "min_singular_value": (), "threshold": (6,)}

    def __init__(self, capacity: int):
        self.n = 0
        self.capacity = max(int(capacity), 16)
        for name, shape in self.COLUMNS.items():
            dtype = bool if name in ("hands_on", "controlling") else float
            setattr(self, name, np.zeros((self.capacity, *shape), dtype=dtype))
        self.columns = tuple(getattr(self, name) for name in self.COLUMNS)  # in COLUMNS order, for `fill_tick`

    def next_row(self) -> int:
        """The index of a free row (doubling the arrays when they are full)."""
        if self.n == self.capacity:
            self.capacity *= 2
            for name in self.COLUMNS:
                old = getattr(self, name)
                new = np.zeros((self.capacity, *old.shape[1:]), dtype=old.dtype)
                new[: self.n] = old
                setattr(self, name, new)
            self.columns = tuple(getattr(self, name) for name in self.COLUMNS)
        return self.n

    def view(self, name: str) -> np.ndarray:
        return getattr(self, name)[: self.n]


def recorded_offsets(row_layout: dict[str, slice]) -> np.ndarray:
    """Where each of RECORDED_FIELDS starts in a recorder's row (-1: not recorded), for `fill_tick`."""
    return np.array([row_layout[name].start if name in row_layout else -1 for name in RECORDED_FIELDS],
                    dtype=np.int64)


@kernel
def _put(row, offset, values):
    if offset >= 0:
        for j in range(values.shape[0]):
            row[offset + j] = values[j]


@kernel
def fill_tick(i, time_s, q, tcp_position, tcp_quaternion, contact_error, tick_us, hands_on, q_true, qd_true,
              tcp_true, controlling, min_singular_value, threshold,
              t, tick_duration_us, hands_on_now, controlling_now, singular_value,
              q_measured, R_tcp, p_tcp, qd_estimate, tau, reading, F_nc, F_c, F_c_unthresholded, F_th, operator_S,
              q_truth, qd_truth, p_tcp_truth, reference, q_sent, qd_sent, row, offsets):
    """Row i of the log's columns (SessionLog.COLUMNS order) and, when `row` is not empty, the
    recorder's row at `offsets` (`recorded_offsets`) from the tick's numbers; the TCP quaternion
    (x, y, z, w) of R_tcp goes to both.

    `reference` (2, 7): the joint reference (q_ref, qd_ref) [rad, rad/s] the servo tracked for this
    tick's instant (sent by the previous tick), recorded as /joint_reference; it becomes the
    reference this tick sent (q_sent, qd_sent), the next tick's."""
    time_s[i] = t
    tick_us[i] = tick_duration_us
    hands_on[i] = hands_on_now
    controlling[i] = controlling_now
    min_singular_value[i] = singular_value
    quaternion = quaternion_xyzw(R_tcp, tcp_quaternion[i])
    for j in range(7):
        q[i, j] = q_measured[j]
        q_true[i, j] = q_truth[j]
        qd_true[i, j] = qd_truth[j]
    for j in range(3):
        tcp_position[i, j] = p_tcp[j]
        tcp_true[i, j] = p_tcp_truth[j]
    for j in range(6):
        contact_error[i, j] = F_c_unthresholded[j] - operator_S[j]
        threshold[i, j] = F_th[j]  # the deadband's (eq. 11) this tick: teach.json threshold_force_N
    if row.shape[0]:
        _put(row, offsets[0], q_measured)
        _put(row, offsets[1], qd_estimate)
        _put(row, offsets[2], tau)
        _put(row, offsets[3], p_tcp)
        _put(row, offsets[4], quaternion)
        _put(row, offsets[5], reading)
        _put(row, offsets[6], F_nc)
        _put(row, offsets[7], F_c)
        _put(row, offsets[8], F_c_unthresholded)
        _put(row, offsets[9], operator_S)
        _put(row, offsets[10], reference[0])
        _put(row, offsets[11], reference[1])
    for j in range(7):
        reference[0, j] = q_sent[j]
        reference[1, j] = qd_sent[j]
