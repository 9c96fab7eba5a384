"""Models of the measuring chain: the wrist force/torque sensor and the joint encoders.

Sign convention of every wrench in wtp (written once, here): a sensor wrench [f; tau] is the
wrench that the TOOL (and whatever holds it) exerts ON the sensor, at the ft_sensor origin, in
ft_sensor axes [N, N m]. A tool at rest therefore reads its own weight m g_S and the moment
c x m g_S of that weight about the sensor origin (g_S: gravity in sensor axes).

The sensor adds to the true wrench: a constant offset, a slow linear thermal drift, white Gaussian
noise, quantisation, and saturation at its range. It samples at its own rate; between samples the
last sample is held and reported as stale. Faults (NaN bursts, dropped samples) can be scheduled.
Everything is deterministic under the generator the simulator passes in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from wtp.config import param_number, param_vector
from wtp.errors import ConfigError
from wtp.jit import checked, kernel

IIT_NOISE_STD = (0.25, 0.25, 0.25, 0.005, 0.005, 0.005)
IIT_RANGE = (1500.0, 1500.0, 2000.0, 35.0, 35.0, 25.0)
FAULT_KINDS = ("nan", "drop")
MAX_ENCODER_ERROR_RAD = math.radians(1.0)  # resolution and noise of the joint encoders: at most a degree


@dataclass(frozen=True)
class SensorFault:
    """A scheduled sensor fault: `nan` samples or `drop`ped samples (none arrive) in [start_s, start_s + duration_s)."""

    kind: str
    start_s: float
    duration_s: float

    def __post_init__(self):
        if self.kind not in FAULT_KINDS:
            raise ConfigError("sensor", "faults.kind", f"{self.kind!r} is not one of {', '.join(FAULT_KINDS)}")
        object.__setattr__(self, "start_s", param_number("sensor", "faults.start_s", self.start_s))
        object.__setattr__(self, "duration_s", param_number("sensor", "faults.duration_s", self.duration_s, 0.0,
                                                            low_open=True))

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.start_s + self.duration_s


@dataclass(frozen=True)
class FTSensorParams:
    """The simulated six-axis sensor; defaults are the paper's IIT FTSens.

    Attributes:
        noise_std: white noise standard deviation per axis [N, N m].
        offset: constant offset [N, N m] (what a tare removes).
        drift_per_s: linear thermal drift rate [N/s, N m/s].
        quantum: quantisation step [N, N m] (0 disables).
        range: saturation limit per axis [N, N m]; a clipped sample is flagged saturated.
        sample_rate_hz: samples per second; the sensor is sampled at control ticks when a sample is due.
        faults: scheduled faults.
    """

    noise_std: np.ndarray = field(default_factory=lambda: np.array(IIT_NOISE_STD))
    offset: np.ndarray = field(default_factory=lambda: np.array([1.8, -2.4, 3.1, 0.06, -0.045, 0.02]))
    drift_per_s: np.ndarray = field(default_factory=lambda: np.array([0.005, -0.004, 0.006, 1e-4, -8e-5, 5e-5]))
    quantum: np.ndarray = field(default_factory=lambda: np.array([1 / 32] * 3 + [1 / 1600] * 3))
    range: np.ndarray = field(default_factory=lambda: np.array(IIT_RANGE))
    sample_rate_hz: float = 1000.0
    faults: tuple[SensorFault, ...] = ()

    def __post_init__(self):
        for name in ("noise_std", "offset", "drift_per_s", "quantum", "range"):
            object.__setattr__(self, name, param_vector("sensor", name, getattr(self, name), 6))
        for name, bad, must in (("noise_std", self.noise_std < 0, ">= 0"), ("quantum", self.quantum < 0, ">= 0"),
                                 ("range", self.range <= 0, "> 0")):
            if np.any(bad):
                raise ConfigError("sensor", name, f"every component must be {must}, got {getattr(self, name).tolist()}")
        object.__setattr__(self, "sample_rate_hz", param_number("sensor", "sample_rate_hz", self.sample_rate_hz, 0.0,
                                                                low_open=True))
        object.__setattr__(self, "faults", tuple(self.faults))

    @classmethod
    def ideal(cls) -> FTSensorParams:
        """A perfect sensor: no offset, drift, noise or quantisation (for tests against the truth)."""
        zero = np.zeros(6)
        return cls(noise_std=zero, offset=zero, drift_per_s=zero, quantum=zero)


@dataclass(frozen=True)
class EncoderParams:
    """Joint position encoders: quantisation step [rad] and white noise [rad] (0 disables either)."""

    resolution_rad: float = 1e-6
    noise_std_rad: float = 0.0

    def __post_init__(self):
        for name in ("resolution_rad", "noise_std_rad"):  # beyond a degree it is no encoder: the estimate is noise
            object.__setattr__(self, name, param_number("encoder", name, getattr(self, name), 0.0, MAX_ENCODER_ERROR_RAD))

    @classmethod
    def ideal(cls) -> EncoderParams:
        return cls(resolution_rad=0.0, noise_std_rad=0.0)


class NormalStream:
    """Standard normal vectors of size n from `rng`, drawn a block at a time.

    The values are exactly those of one `rng.standard_normal(n)` per `draw`; a draw costs
    0.2 us instead of 1.2 us (5 us inside the control loop).
    """

    def __init__(self, rng: np.random.Generator, n: int, block: int = 1024):
        self.rng, self.n, self.block = rng, n, block
        self._rows = np.empty((0, n))
        self._next = 0

    def draw(self) -> np.ndarray:
        """The next (n,) draw (a view, valid until the next call)."""
        if self._next == self._rows.shape[0]:
            self._rows = self.rng.standard_normal((self.block, self.n))
            self._next = 0
        row = self._rows[self._next]
        self._next += 1
        return row


class FTSensor:
    """The sensor at run time: `sample(t, true_wrench)` fills `wrench` and the status fields.

    Attributes after each call:
        wrench: (6,) the latest reading [N, N m] (NaN during a `nan` fault).
        time_s: time of the latest sample [s].
        sequence: number of samples taken so far (unchanged when none arrived: stale).
        fresh: a new sample arrived at this call.
        saturated: the latest sample was clipped at the range.
    """

    def __init__(self, params: FTSensorParams, rng: np.random.Generator):
        self.params = params
        self.rng = rng
        self._normals = NormalStream(rng, 6)
        self.period_s = 1.0 / params.sample_rate_hz
        self.wrench = np.zeros(6)
        # axes without quantisation get a step of 2^-900: rounding to it changes nothing, exactly
        self._quantised = bool(params.quantum.any())
        self._quantum = np.where(params.quantum > 0, params.quantum, 2.0**-900)
        self.reset()

    def reset(self) -> None:
        """Start sampling afresh at t = 0 (the noise generator runs on)."""
        self.wrench.fill(0.0)
        self.time_s = -np.inf
        self.next_sample_s = 0.0
        self.sequence = 0
        self.fresh = False
        self.saturated = False

    def sample(self, t: float, true_wrench: np.ndarray) -> None:
        """Take a sample of the true wrench at time t [s] if one is due."""
        p = self.params
        self.fresh = False
        if not math.isfinite(t):
            raise ValueError(f"FTSensor.sample: the time must be finite, got {t!r}")
        if t + 1e-12 < self.next_sample_s:
            return
        self.next_sample_s += self.period_s * max(1.0, math.floor((t - self.next_sample_s) / self.period_s) + 1)
        for fault in p.faults:
            if fault.active(t):
                if fault.kind == "drop":
                    return
                self.wrench.fill(np.nan)
                self._mark_sample(t, saturated=False)
                return
        saturated = _reading(self.wrench, t, p.drift_per_s, p.offset, checked(true_wrench, (6,), "true_wrench"),
                             self._normals.draw(), p.noise_std, self._quantised, self._quantum, p.range)
        self._mark_sample(t, saturated)

    def _mark_sample(self, t: float, saturated: bool) -> None:
        self.time_s = t
        self.sequence += 1
        self.fresh = True
        self.saturated = saturated

    def bias_at(self, t: float) -> np.ndarray:
        """Offset plus drift at time t [N, N m]: what zeroing the sensor with no tool mounted would remove."""
        return self.params.offset + self.params.drift_per_s * t


class Encoders:
    """Joint encoders: `read(q_true)` returns the measured joint positions [rad] (a reused buffer)."""

    def __init__(self, params: EncoderParams, n_joints: int, rng: np.random.Generator):
        self.params = params
        self.rng = rng
        self._normals = NormalStream(rng, n_joints)
        self.q = np.zeros(n_joints)
        self._no_noise = np.zeros(n_joints)

    def read(self, q_true: np.ndarray) -> np.ndarray:
        p = self.params
        noise = self._normals.draw() if p.noise_std_rad > 0 else self._no_noise
        _encoder_reading(self.q, checked(q_true, self.q.shape, "q_true"), noise, p.noise_std_rad, p.resolution_rad)
        return self.q


@kernel
def _reading(wrench, t, drift_per_s, offset, true_wrench, noise, noise_std, quantised, quantum, wrench_range):
    """wrench = true + offset + drift t + noise, quantised, clipped at the range; True if it was clipped."""
    saturated = False
    for i in range(6):
        w = drift_per_s[i] * t + offset[i] + true_wrench[i] + noise[i] * noise_std[i]
        if quantised:
            w = np.rint(w / quantum[i]) * quantum[i]
        if abs(w) >= wrench_range[i]:
            saturated = True
            w = min(max(w, -wrench_range[i]), wrench_range[i])
        wrench[i] = w
    return saturated


@kernel
def _encoder_reading(q, q_true, noise, noise_std, resolution):
    """q = q_true + noise (when noise_std > 0), rounded to the resolution (when > 0) [rad]."""
    for i in range(q.shape[0]):
        value = q_true[i] + noise_std * noise[i] if noise_std > 0 else q_true[i]
        q[i] = np.rint(value / resolution) * resolution if resolution > 0 else value
