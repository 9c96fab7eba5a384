"""wtp.teach.bandpass: the same bits as scipy.signal's butter(..., output="sos") and sosfiltfilt."""

import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt

from wtp.teach.bandpass import butterworth_bandpass_sos, zero_phase


@pytest.mark.parametrize("order", [2, 4, 6])
def test_sections_are_scipys_to_the_bit(order):
    """Over many rates and bands (the report's 8-40 Hz at the teach and replay rates among them), the sections are
    scipy.signal.butter's exactly."""
    rng = np.random.default_rng(11)
    cases = [(8.0, 40.0, 500.0), (8.0, 40.0, 499.99), (5.0, 240.0, 1000.0), (8.0, 40.0, 100.0)]
    cases += [(low, low * rng.uniform(1.2, 20.0), rate) for low, rate in
              zip(rng.uniform(0.5, 20.0, 40), rng.uniform(100.0, 5000.0, 40))]
    for low, high, rate in cases:
        high = min(high, 0.45 * rate)
        expected = butter(order, [low, high], btype="bandpass", fs=rate, output="sos")
        np.testing.assert_array_equal(butterworth_bandpass_sos(order, low, high, rate), expected,
                                      err_msg=f"{order=} {low=} {high=} {rate=}")


def test_zero_phase_is_sosfiltfilt_to_the_bit():
    """Random walks, sines and steps, 1-D and (n, 3), filter forwards and backwards exactly as sosfiltfilt."""
    rng = np.random.default_rng(3)
    sos = butter(4, [8.0, 40.0], btype="bandpass", fs=500.0, output="sos")
    t = np.arange(4000) * 2e-3
    signals = [np.cumsum(rng.normal(0.0, 1e-4, (4000, 3)), axis=0),
               np.column_stack([np.sin(2 * np.pi * f * t) for f in (3.0, 17.0, 60.0)]),
               np.where(t > 3.0, 0.1, 0.0), rng.normal(0.0, 1.0, 30)]
    for x in signals:
        np.testing.assert_array_equal(zero_phase(sos, x), sosfiltfilt(sos, x, axis=0))


def test_bad_designs_and_short_signals_are_refused():
    """An odd order, a band beyond Nyquist or a signal shorter than the padding raise ValueError."""
    with pytest.raises(ValueError):
        butterworth_bandpass_sos(3, 8.0, 40.0, 500.0)
    with pytest.raises(ValueError):
        butterworth_bandpass_sos(4, 8.0, 260.0, 500.0)
    sos = butterworth_bandpass_sos(4, 8.0, 40.0, 500.0)
    with pytest.raises(ValueError):
        zero_phase(sos, np.zeros(27))
