"""Vibration of the TCP: RMS of its measured position in the 8-40 Hz band [um].

The band holds the admittance loop's oscillations (a tool over-compensated by the motion
estimate rings at 10-30 Hz) and none of a hand's guiding motion (a person's moves sit below
~5 Hz). The band-pass is a 4th-order Butterworth applied forwards and backwards (zero phase,
`scipy.signal.sosfiltfilt`) to the whole path; the RMS of the filtered 3-D displacement's norm
is then taken over the samples of interest (guided, or hands off).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import butter, sosfiltfilt

VIBRATION_BAND_HZ = (8.0, 40.0)
_MIN_SAMPLES = 64  # below this the band-pass has too little to work on


def band_motion_m(t: np.ndarray, p: np.ndarray, band_hz: tuple[float, float] = VIBRATION_BAND_HZ) -> np.ndarray | None:
    """The zero-phase band-pass of positions p (n, 3) [m] sampled at times t (n,) [s]; None if too short."""
    if t.shape[0] < _MIN_SAMPLES:
        return None
    rate = 1.0 / float(np.median(np.diff(t)))
    high = min(band_hz[1], 0.45 * rate)
    sos = butter(4, [band_hz[0], high], btype="bandpass", fs=rate, output="sos")
    return sosfiltfilt(sos, p, axis=0)


def vibration_rms_um(band: np.ndarray | None, mask: np.ndarray) -> float | None:
    """RMS [um] of the band-passed displacement's norm over the samples in mask (None without any)."""
    if band is None or not np.any(mask):
        return None
    return 1e6 * float(np.sqrt(np.mean(np.sum(band[mask] ** 2, axis=1))))
