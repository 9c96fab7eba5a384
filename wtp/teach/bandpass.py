"""A zero-phase Butterworth band-pass, the same bits as scipy.signal's, without importing scipy.signal.

`butterworth_bandpass_sos(order, low_hz, high_hz, rate_hz)` is
`scipy.signal.butter(order, [low_hz, high_hz], btype="bandpass", fs=rate_hz, output="sos")` and
`zero_phase(sos, x)` is `scipy.signal.sosfiltfilt(sos, x, axis=0)`: the same steps in the same order
(the analog prototype, the band-pass and bilinear transforms, the sections' nearest pairing, the
odd extension, the steady-state initial conditions, two passes of the transposed direct form II),
so that every figure computed from them is the same to the bit (tests/test_bandpass.py compares
them with scipy.signal's over many rates, bands and signals).

Why not scipy.signal itself: importing it takes ~1 s of CPU here (it imports scipy.stats,
scipy.optimize and rewrites the docstrings of hundreds of functions), several times the work of
a report's band-pass, and `wtp report` needs nothing else of it. Only what the vibration figures
use is here: even orders, digital filters, the "nearest" pairing, axis 0. A design this code
does not cover (a real pole, which no even-order Butterworth band-pass has) is left to scipy.signal.
"""

from __future__ import annotations

import numpy as np

from wtp.jit import kernel

__all__ = ["butterworth_bandpass_sos", "zero_phase"]


def butterworth_bandpass_sos(order: int, low_hz: float, high_hz: float, rate_hz: float) -> np.ndarray:
    """(order, 6) second-order sections of the digital Butterworth band-pass low_hz..high_hz at rate_hz [Hz]."""
    if order < 1 or order % 2 or not 0.0 < low_hz < high_hz < rate_hz / 2:
        raise ValueError(f"need an even order and 0 < low < high < rate / 2, got {order}, {low_hz}, {high_hz}, "
                         f"{rate_hz}")
    # the analog prototype (scipy.signal.buttap)
    m = np.arange(-order + 1, order, 2, dtype=np.float64)
    p = -np.exp(1j * np.pi * m / (2 * order))
    # the band edges pre-warped for the bilinear transform at fs = 2 (scipy.signal.iirfilter)
    wn = np.asarray([low_hz, high_hz], dtype=np.float64) / (float(rate_hz) / 2)
    fs = 2.0
    warped = 2 * fs * np.tan(np.pi * wn / fs)
    bw, wo = float(warped[1] - warped[0]), float(np.sqrt(warped[0] * warped[1]))
    # low-pass to band-pass (scipy.signal.lp2bp_zpk): no zeros, `order` of them at s = 0
    p_lp = (p * bw / 2).astype(np.complex128)
    p = np.concatenate((p_lp + np.sqrt(p_lp ** 2 - wo ** 2), p_lp - np.sqrt(p_lp ** 2 - wo ** 2)))
    z = np.concatenate((np.zeros(0, dtype=np.complex128), np.zeros(order)))
    k = 1.0 * bw ** order
    # bilinear transform (scipy.signal.bilinear_zpk)
    fs2 = 2.0 * fs
    degree = p.shape[0] - z.shape[0]
    z_z = np.concatenate(((fs2 + z) / (fs2 - z), -np.ones(degree)))
    p_z = (fs2 + p) / (fs2 - p)
    k = k * np.real(np.prod(fs2 - z) / np.prod(fs2 - p))
    return _nearest_sections(z_z, p_z, k)


def _nearest_sections(z: np.ndarray, p: np.ndarray, k: float) -> np.ndarray:
    """scipy.signal.zpk2sos(z, p, k) (pairing "nearest") for real zeros and complex-conjugate poles."""
    n_sections = (max(len(p), len(z)) + 1) // 2
    zc, zr = _complex_and_real(z)
    pc, pr = _complex_and_real(p)
    if zc.size or pr.size:
        return _scipy_sos(z, p, k)
    z, p = np.concatenate((zc, zr)), np.concatenate((pc, pr))
    sos = np.zeros((n_sections, 6))
    for section in range(n_sections - 1, -1, -1):
        worst = np.argmin(np.abs(1 - np.abs(p)))  # the pole closest to the unit circle first
        p1 = p[worst]
        p = np.delete(p, worst)
        zeros = []
        for _ in range(2):  # the zero nearest to it, then the next (all real)
            nearest = np.argsort(np.abs(z - p1))[0]
            zeros.append(z[nearest])
            z = np.delete(z, nearest)
        sos[section, :3], sos[section, 3:] = 1.0 * np.poly(zeros), np.poly([p1, p1.conj()])
    sos[0][:3] *= k
    return sos


def _complex_and_real(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """scipy.signal's _cplxreal: (one of each complex-conjugate pair, averaged; the real values), sorted."""
    tol = 100 * np.finfo((1.0 * z).dtype).eps
    z = z[np.lexsort((abs(z.imag), z.real))]
    real = abs(z.imag) <= tol * abs(z)
    zr = z[real].real
    if len(zr) == len(z):
        return np.array([]), zr
    z = z[~real]
    zp, zn = z[z.imag > 0], z[z.imag < 0]
    if len(zp) != len(zn):
        raise ValueError("a complex value without its conjugate")
    same_real = np.diff(zp.real) <= tol * abs(zp[:-1])
    diffs = np.diff(np.concatenate(([0], same_real, [0])))
    for start, stop in zip(np.nonzero(diffs > 0)[0], np.nonzero(diffs < 0)[0] + 1):
        for chunk in (zp[start:stop], zn[start:stop]):
            chunk[...] = chunk[np.lexsort([abs(chunk.imag)])]
    if any(abs(zp - zn.conj()) > tol * abs(zn)):
        raise ValueError("a complex value without its conjugate")
    return (zp + zn.conj()) / 2, zr


def _scipy_sos(z, p, k):
    from scipy.signal import zpk2sos

    return zpk2sos(z, p, k)


def zero_phase(sos: np.ndarray, x: np.ndarray) -> np.ndarray:
    """x (n, ...) filtered forwards and backwards along axis 0 by the sections (scipy.signal.sosfiltfilt, padtype
    "odd"): the same length, no phase shift. Needs n > 3 (2 sections + 1) samples."""
    x = np.asarray(x, dtype=np.float64)
    n_sections = sos.shape[0]
    edge = 3 * (2 * n_sections + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum())))
    if x.shape[0] <= edge:
        raise ValueError(f"need more than {edge} samples to filter, got {x.shape[0]}")
    ext = np.concatenate((2 * x[:1] - x[edge:0:-1], x, 2 * x[-1:] - x[-2:-(edge + 2):-1]), axis=0)
    zi = _steady_state(sos).reshape((n_sections, 2) + (1,) * (x.ndim - 1))
    y = _filtered(sos, ext, zi * ext[:1])
    y = _filtered(sos, y[::-1], zi * y[-1:])[::-1]
    return y[edge:-edge]


def _steady_state(sos: np.ndarray) -> np.ndarray:
    """(n_sections, 2) initial states of a unit step's steady state (scipy.signal.sosfilt_zi)."""
    zi = np.empty((sos.shape[0], 2))
    scale = 1.0
    for section in range(sos.shape[0]):
        b, a = sos[section, :3], sos[section, 3:]
        bn, an = (b / a[0], a / a[0]) if a[0] != 1.0 else (b, a)  # scipy.signal.lfilter_zi from here
        companion = np.zeros((2, 2))
        companion[0, :] = -an[1:] / (1.0 * an[0:1])
        companion[1, 0] = 1
        zi[section] = scale * np.linalg.solve(np.eye(2) - companion.T, bn[1:] - an[1:] * bn[0])
        scale *= np.sum(b) / np.sum(a)
    return zi


def _filtered(sos: np.ndarray, x: np.ndarray, zi: np.ndarray) -> np.ndarray:
    """One pass of the sections over axis 0 of x from the states zi (n_sections, 2, ...) (scipy.signal.sosfilt)."""
    signals = np.array(np.moveaxis(x, 0, -1).reshape(-1, x.shape[0]), order="C")
    states = np.ascontiguousarray(np.moveaxis(zi, (0, 1), (-2, -1)).reshape(-1, sos.shape[0], 2))
    _sections_inplace(np.ascontiguousarray(sos), signals, states)
    return np.moveaxis(signals.reshape(x.shape[1:] + (x.shape[0],)), -1, 0)


@kernel
def _sections_inplace(sos, x, zi):
    """Transposed direct form II over each row of x, in place, states zi (rows, sections, 2): scipy's _sosfilt loop,
    operation for operation."""
    for i in range(x.shape[0]):
        for n in range(x.shape[1]):
            x_n = x[i, n]
            for s in range(sos.shape[0]):
                x[i, n] = sos[s, 0] * x_n + zi[i, s, 0]
                zi[i, s, 0] = sos[s, 1] * x_n - sos[s, 4] * x[i, n] + zi[i, s, 1]
                zi[i, s, 1] = sos[s, 2] * x_n - sos[s, 5] * x[i, n]
                x_n = x[i, n]
