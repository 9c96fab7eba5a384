"""The sensor and encoder models: noise, offset, drift, quantisation, saturation, sampling, faults."""

import numpy as np
import pytest

from wtp.errors import ConfigError
from wtp.cell.sensor import EncoderParams, Encoders, FTSensor, FTSensorParams, SensorFault

ZERO = np.zeros(6)


def sensor(**overrides) -> FTSensor:
    fields = dict(noise_std=ZERO, offset=ZERO, drift_per_s=ZERO, quantum=ZERO)
    fields.update(overrides)
    return FTSensor(FTSensorParams(**fields), np.random.default_rng(0))


def test_noise_has_the_configured_standard_deviation():
    """White noise per axis has the configured standard deviation (defaults: the IIT sensor)."""
    s = FTSensor(FTSensorParams(offset=ZERO, drift_per_s=ZERO, quantum=ZERO), np.random.default_rng(1))
    samples = []
    for k in range(20000):
        s.sample(k * 1e-3, ZERO)
        samples.append(s.wrench.copy())
    np.testing.assert_allclose(np.std(samples, axis=0), [0.25] * 3 + [0.005] * 3, rtol=0.03)
    np.testing.assert_allclose(np.mean(samples, axis=0), ZERO, atol=0.01)


def test_offset_and_linear_drift_add_to_the_reading():
    """The reading is truth + offset + drift rate x t, and bias_at(t) says what that is."""
    offset, drift = np.arange(6.0), np.full(6, 0.5)
    s = sensor(offset=offset, drift_per_s=drift)
    truth = np.array([1.0, -2, 3, 0.1, 0.2, 0.3])
    s.sample(4.0, truth)
    np.testing.assert_allclose(s.wrench, truth + offset + 2.0)
    np.testing.assert_allclose(s.bias_at(4.0), offset + 2.0)


def test_quantisation_rounds_to_the_step():
    """Each axis is rounded to its quantum."""
    s = sensor(quantum=np.array([0.5, 0.5, 0.5, 0.01, 0.01, 0.01]))
    s.sample(0.0, np.array([0.26, 0.74, -0.26, 0.0149, 0.0151, -0.004]))
    np.testing.assert_allclose(s.wrench, [0.5, 0.5, -0.5, 0.01, 0.02, 0.0])


def test_saturation_clips_and_flags():
    """A wrench beyond the range is clipped to it and flagged saturated; back in range, the flag clears."""
    s = sensor()
    s.sample(0.0, np.array([1600.0, 0, 0, 0, 0, -30.0]))
    assert s.saturated
    np.testing.assert_allclose(s.wrench, [1500, 0, 0, 0, 0, -25])
    s.sample(0.001, ZERO)
    assert not s.saturated


def test_sample_rate_below_the_tick_rate_gives_stale_ticks():
    """At 250 Hz sampled every 2 ms, every other call brings no new sample and the sequence does not advance."""
    s = sensor(sample_rate_hz=250.0)
    fresh = []
    for k in range(10):
        s.sample(k * 0.002, np.full(6, float(k)))
        fresh.append(s.fresh)
    assert fresh == [True, False] * 5
    assert s.sequence == 5
    assert s.wrench[0] == 8.0


def test_faults_nan_and_dropped_samples():
    """A `nan` fault delivers NaN samples, a `drop` fault delivers none; outside them, normal samples."""
    s = sensor(faults=(SensorFault("nan", 0.010, 0.004), SensorFault("drop", 0.020, 0.006)))
    log = []
    for k in range(15):
        s.sample(k * 0.002, np.ones(6))
        log.append((s.fresh, bool(np.isnan(s.wrench).any())))
    assert log[5] == (True, True) and log[6] == (True, True)
    assert log[7] == (True, False)
    assert [f for f, _ in log[10:13]] == [False, False, False]
    assert log[13] == (True, False)


def test_bad_parameters_are_rejected_with_the_key():
    """Wrong shapes, negative noise and unknown fault kinds raise ConfigError naming the field."""
    with pytest.raises(ConfigError, match="offset"):
        FTSensorParams(offset=[1, 2, 3])
    with pytest.raises(ConfigError, match="noise_std"):
        FTSensorParams(noise_std=-np.ones(6))
    with pytest.raises(ConfigError, match="faults.kind"):
        SensorFault("spike", 0.0, 1.0)


def test_encoders_quantise_and_add_noise():
    """Encoders round to their resolution; with noise, the error has the configured spread."""
    q = np.linspace(-1, 1, 7) + 3.3e-7
    enc = Encoders(EncoderParams(resolution_rad=1e-6), 7, np.random.default_rng(0))
    measured = enc.read(q)
    np.testing.assert_allclose(measured, np.round(q / 1e-6) * 1e-6, atol=1e-15)
    assert np.abs(measured - q).max() <= 0.5e-6 + 1e-15
    noisy = Encoders(EncoderParams(resolution_rad=0.0, noise_std_rad=1e-5), 7, np.random.default_rng(0))
    errors = np.array([noisy.read(q) - q for _ in range(3000)])
    assert errors.std() == pytest.approx(1e-5, rel=0.05)
