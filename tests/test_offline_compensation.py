"""The report's offline re-run of every compensation mode (wtp.report.compensation.offline_compensation) against
the per-tick loop it replaces: the controller's ContactEstimator and Compensator.update tick by tick, as the
session ran them. Seeded random recordings: raw wrenches with non-finite samples, motion, settling times and
re-tares (one refused: a non-finite sample in its window). Bit for bit."""

from types import SimpleNamespace

import numpy as np
import pytest

from wtp.control.compensation import CompensationMode, Compensator, CompensatorParams
from wtp.control.controller import ContactEstimator
from wtp.names import COMPENSATION_MODES
from wtp.report.compensation import offline_compensation


def _params(rng, mode):
    phi = np.concatenate([[rng.uniform(0.2, 7.0)], rng.normal(scale=0.05, size=3), rng.normal(scale=0.01, size=6)])
    return CompensatorParams(mode=CompensationMode(mode), phi=phi, delta_phi=np.abs(rng.normal(scale=0.01, size=10)),
                             f_min=np.abs(rng.normal(size=6)), sensor_bias=rng.normal(size=6))


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("mode", COMPENSATION_MODES)
def test_unthresholded_many_is_update_bit_for_bit(seed, mode):
    rng = np.random.default_rng(seed)
    params = _params(rng, mode)
    one, many = Compensator(params), Compensator(params)
    n = 300
    readings, a, alpha, omega = (rng.normal(scale=s, size=(n, k)) for s, k in ((20, 6), (3, 3), (5, 3), (2, 3)))
    g = rng.normal(size=(n, 3)) * 9.81
    for compensator in (one, many):
        compensator.zero(readings[0], g[0])
    expected = np.array([one.update(readings[k], a[k], alpha[k], omega[k], g[k]) is not None
                         and one.F_c_unthresholded.copy() for k in range(n)])
    assert np.array_equal(many.unthresholded_many(readings, a, alpha, omega, g), expected)
    assert many.unthresholded_many(readings[:0], a[:0], alpha[:0], omega[:0], g[:0]).shape == (0, 6)


def _per_tick(recording, motion, params_of, settle_s, retare_times):
    """The loop the report ran before: one ContactEstimator per mode, Compensator.update every tick."""
    raw, t = recording.wrenches["raw"], recording.time_s
    n = raw.shape[0]
    dt = float(np.median(np.diff(t)))
    retare_ticks = {min(int(np.searchsorted(t, when - 1e-6)), n - 1) for when in retare_times}
    finite = np.all(np.isfinite(raw), axis=1)
    results = {}
    for name, params in params_of.items():
        compensator = Compensator(params)
        contact = ContactEstimator(compensator, dt, settle_s)
        estimate = np.full((n, 6), np.nan)
        for k in range(n):
            tick = SimpleNamespace(a_S=motion["a"][k], alpha_S=motion["alpha"][k], omega_S=motion["omega"][k],
                                   g_S=motion["g"][k])
            contact.step(float(t[k]), raw[k], tick, update=bool(finite[k]))
            if finite[k] and not contact.settling:
                estimate[k] = compensator.F_c_unthresholded
            if k in retare_ticks:
                contact.retare(float(t[k]))
        results[name] = estimate
    return results


@pytest.mark.parametrize("seed", range(6))
def test_offline_compensation_is_the_per_tick_loop(seed):
    rng = np.random.default_rng(100 + seed)
    n, dt = int(rng.integers(400, 1500)), 0.002
    t = np.arange(n) * dt
    raw = rng.normal(scale=15.0, size=(n, 6)) + rng.normal(scale=30.0, size=6)
    raw[rng.random(n) < 0.02] = np.nan
    motion = {key: rng.normal(scale=s, size=(n, 3)) for key, s in (("a", 2.0), ("alpha", 4.0), ("omega", 1.5))}
    motion["g"] = np.tile([0.0, 0.0, -9.81], (n, 1)) + rng.normal(scale=0.3, size=(n, 3))
    settle_s = float(rng.uniform(0.25, 0.6))
    raw[(t > settle_s - 0.25) & (t < settle_s + 0.01)] = rng.normal(size=6)  # a finite initial tare (else both raise)
    retare_times = sorted(rng.uniform(settle_s + 0.3, t[-1], size=int(rng.integers(0, 4))).tolist())
    if retare_times:  # this one is refused by the estimator: a non-finite sample in its window
        k = int(np.searchsorted(t, retare_times[0] - 1e-6))
        raw[max(k - 3, 0)] = np.nan
    base = _params(rng, "full")
    modes = {mode: (base.sensor_bias if mode == "none" else None) for mode in COMPENSATION_MODES}
    params_of = {mode: CompensatorParams(mode=CompensationMode(mode), phi=base.phi, delta_phi=base.delta_phi,
                                         f_min=base.f_min, sensor_bias=base.sensor_bias if mode == "none" else np.zeros(6))
                 for mode in modes}
    recording = SimpleNamespace(wrenches={"raw": raw}, time_s=t)
    fast = offline_compensation(recording, motion, base.phi, base.delta_phi, base.f_min, settle_s, retare_times, modes)
    slow = _per_tick(recording, motion, params_of, settle_s, retare_times)
    assert set(fast) == set(slow) == set(COMPENSATION_MODES)
    for mode in modes:
        assert np.array_equal(fast[mode], slow[mode], equal_nan=True), mode
        assert np.isfinite(fast[mode][t >= settle_s + dt]).any()


@pytest.mark.parametrize("seed", range(5))
def test_tare_load_is_the_regressors_bit_for_bit(seed):
    """Tare.zero's F_g_init (the regressor's Python source, no kernel) is -V(0, 0, 0, g) phi of `regressor`."""
    from wtp.control.compensation import Tare, regressor

    rng = np.random.default_rng(200 + seed)
    phi, g = _params(rng, "full").phi, rng.normal(size=3) * 9.81
    tare = Tare(phi)
    tare.zero(rng.normal(size=6), g)
    assert np.array_equal(tare.f_g_init, -(regressor(np.zeros(3), np.zeros(3), np.zeros(3), g) @ phi))
