"""Vibration of the TCP: RMS of its measured position in the 8-40 Hz band [um].

The band holds the admittance loop's oscillations (a tool over-compensated by the motion
estimate rings at 10-30 Hz) and none of a hand's guiding motion (a person's moves sit below
~5 Hz). The band-pass is a 4th-order Butterworth applied forwards and backwards (zero phase,
`scipy.signal.sosfiltfilt`, computed by wtp.teach.bandpass to the same bits) to the whole path;
the RMS of the filtered 3-D displacement's norm is then taken over the samples of interest
(guided, or hands off and at rest).

Hands off, only the samples where the arm rests count (`hands_off_at_rest`): from REST_SETTLE_S after
the hands let go or the TCP last travelled, to REST_SETTLE_S before the hands take it again. A
zero-phase band-pass reaches both ways in time, and its response to a stop (a velocity step, no
oscillation at all) decays slowly: an ideal instant stop from 87 mm/s reads 454 um at the stop,
74 um 0.1 s later, 14 um at 0.2 s and 4.7 um at 0.3 s, in either direction. Counted in, the
arm's stop after a release while moving (and the guided motion before it) made up nearly all of
the hands-off figure (brisk zoo programs: 6-48 um with, 0.1-0.4 um without, static as full).
The stop itself is not vibration; where it drifts on, the drift figure shows it.

`peak_tcp_motion`: the peak TCP speed and acceleration of a sampled path, smoothed over 20 ms (the
teach's and the replay's figures).
"""

from __future__ import annotations

import numpy as np

from wtp.teach.bandpass import butterworth_bandpass_sos, zero_phase

VIBRATION_BAND_HZ = (8.0, 40.0)
_MIN_SAMPLES = 64  # below this the band-pass has too little to work on
REST_SETTLE_S = 0.3
"""The band-pass's reach [s]: its response to a stop has fallen to ~1 % of its peak (module docstring)."""
TRAVEL_WINDOW_S, TRAVEL_M = 0.25, 5e-4
"""The TCP travels while it moved more than TRAVEL_M [m] over the last TRAVEL_WINDOW_S [s] (a mean 2 mm/s):
two periods of the band's lowest frequency, so that no oscillation under 250 um counts as travel."""


def band_motion_m(t: np.ndarray, p: np.ndarray, band_hz: tuple[float, float] = VIBRATION_BAND_HZ) -> np.ndarray | None:
    """The zero-phase band-pass of positions p (n, 3) [m] sampled at times t (n,) [s]; None if too short."""
    if t.shape[0] < _MIN_SAMPLES:
        return None
    rate = 1.0 / float(np.median(np.diff(t)))
    high = min(band_hz[1], 0.45 * rate)
    return zero_phase(butterworth_bandpass_sos(4, band_hz[0], high, rate), p)


def vibration_rms_um(band: np.ndarray | None, mask: np.ndarray) -> float | None:
    """RMS [um] of the band-passed displacement's norm over the samples in mask (None without any)."""
    if band is None or not np.any(mask):
        return None
    return 1e6 * float(np.sqrt(np.mean(np.sum(band[mask] ** 2, axis=1))))


def hands_off_at_rest(t: np.ndarray, p: np.ndarray, hands_on: np.ndarray) -> np.ndarray:
    """The hands-off samples where the arm rests (module docstring): (n,) bool, for times t (n,) [s],
    positions p (n, 3) [m] and the guided samples hands_on (n,)."""
    t, hands_on = np.asarray(t, dtype=float), np.asarray(hands_on, dtype=bool)
    if t.size == 0:
        return np.zeros(0, dtype=bool)
    back = np.searchsorted(t, t - TRAVEL_WINDOW_S)
    travelling = np.linalg.norm(p - p[back], axis=1) > TRAVEL_M
    busy = hands_on | travelling
    # the time of the latest busy sample at or before each sample, and of the next guided one after it
    last_busy = np.maximum.accumulate(np.where(busy, t, -np.inf))
    next_on = np.minimum.accumulate(np.where(hands_on, t, np.inf)[::-1])[::-1]
    return ~hands_on & (t - last_busy > REST_SETTLE_S) & (next_on - t > REST_SETTLE_S)


def peak_tcp_motion(t: np.ndarray, p: np.ndarray, window_s: float = 0.02) -> tuple[float | None, float | None]:
    """Peak TCP speed [m/s] and acceleration [m/s^2] of a sampled path, smoothed over `window_s`.

    The path comes from the encoders (quantised): a moving average before each difference keeps
    the quantisation out of the figures.
    """
    if t.shape[0] < 8:
        return None, None
    dt = float(np.median(np.diff(t)))
    width = max(1, int(round(window_s / dt)))
    kernel = np.ones(width) / width

    def smooth(x: np.ndarray) -> np.ndarray:
        return np.column_stack([np.convolve(x[:, i], kernel, mode="valid") for i in range(x.shape[1])])

    velocity = smooth(np.diff(smooth(p), axis=0) / dt)
    acceleration = smooth(np.diff(velocity, axis=0) / dt)
    return float(np.max(np.linalg.norm(velocity, axis=1))), float(np.max(np.linalg.norm(acceleration, axis=1)))
