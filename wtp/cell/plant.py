"""What a controller sees of an arm, simulated or real: the `Plant` protocol and its `Measurement`.

A plant is an arm with encoders and a wrist F/T sensor behind a joint position servo. Once per
control period the loop reads a measurement, lets the controller compute the reference, writes
it, and advances:

    measurement = plant.read()
    command = controller.step(measurement)
    plant.write(command)
    plant.advance()

When the controller latches a fault (`command.brake`), the loop calls `plant.brake()` once: the
arm stops and holds where it is (a real arm's protective stop with its holding brakes).

`wtp.cell.sim.Cell` is the simulated plant (MuJoCo). Teaching, replay and calibration drive it
through these methods only. A real arm's driver (KUKA FRI, a ros2_control hardware interface)
implements the same methods (and `reset`): `read` fills the sample of the cycle that has just
begun, `write` hands (q_ref, qd_ref) to the arm's position interface, `advance` waits for the
next cycle, `brake` triggers the arm's protective stop. Nothing of the simulator's truth or of the
operator's hand is part of it: those stay on the simulation's side.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["JointReference", "Measurement", "Plant", "Reference"]


class Measurement:
    """One control tick's inputs, as the arm measured them (buffers: a plant refreshes the same object).

    Attributes:
        time_s: the tick's time [s].
        q: (7,) measured joint positions [rad] (encoders), joints joint1..joint7.
        wrench: (6,) the F/T sensor's latest sample [N, N m], at the ft_sensor origin in its axes,
            the wrench the tool exerts ON the sensor (wtp.cell.sensor); NaN when the sensor says so.
        wrench_time_s: when that sample was taken [s]; older than the tick when no new one came (stale).
        wrench_fresh: a new sample came with this tick.
        saturated: the sample was clipped at the sensor's range.
    """

    __slots__ = ("time_s", "q", "wrench", "wrench_time_s", "wrench_fresh", "saturated")

    def __init__(self, time_s: float = 0.0, q: np.ndarray | None = None, wrench: np.ndarray | None = None,
                 wrench_time_s: float = 0.0, wrench_fresh: bool = True, saturated: bool = False):
        self.time_s = float(time_s)
        self.q = np.zeros(7) if q is None else q
        self.wrench = np.zeros(6) if wrench is None else wrench
        self.wrench_time_s = float(wrench_time_s)
        self.wrench_fresh = wrench_fresh
        self.saturated = saturated

    def __repr__(self) -> str:
        return (f"Measurement(time_s={self.time_s!r}, q={self.q.tolist()}, wrench={self.wrench.tolist()}, "
                f"wrench_time_s={self.wrench_time_s!r}, wrench_fresh={self.wrench_fresh}, "
                f"saturated={self.saturated})")


@runtime_checkable
class JointReference(Protocol):
    """What a plant needs of a command: the servo's reference for the end of the next tick."""

    q: np.ndarray   # (7,) joint positions [rad]
    qd: np.ndarray  # (7,) joint velocities [rad/s]


class Reference:
    """A joint reference to `Plant.write` from planned arrays (calibration, replay): q [rad], qd [rad/s], (7,) each."""

    __slots__ = ("q", "qd")

    def __init__(self, q: np.ndarray, qd: np.ndarray):
        self.q, self.qd = q, qd


@runtime_checkable
class Plant(Protocol):
    """An arm with encoders and a wrist F/T sensor, driven by a joint position reference every `control_dt` [s]."""

    @property
    def control_dt(self) -> float:
        """The control period [s]."""
        ...

    def reset(self, q: np.ndarray | None = None) -> None:
        """Start at rest at q [rad] (a real arm: check that it is there), the reference at q."""
        ...

    def read(self) -> Measurement:
        """The tick's measurement (the plant's own buffer, valid until the next `advance`)."""
        ...

    def write(self, reference: JointReference) -> None:
        """The reference (q [rad], qd [rad/s]) for the end of the next tick."""
        ...

    def advance(self) -> None:
        """One control period on (simulated, or waited for on a real arm)."""
        ...

    def brake(self) -> None:
        """Stop and hold the arm where it is (its holding brakes: a fault's stop), until `reset`."""
        ...
