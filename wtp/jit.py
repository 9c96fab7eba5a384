"""What the control loop's compiled kernels share: the decorator and small dense linear algebra.

The loop's arithmetic runs in a few numba-compiled functions (one per stage: the inversion, the
servo, the truth, the sensor, the hand) instead of ~190 small numpy calls per tick. numba's `@`
and `np.linalg` go through BLAS/LAPACK and take seconds to compile per signature; the loops here
compile in milliseconds and are as fast for 3x3 to 7x7. Compiled code is cached beside the
modules, so only the first run after an install compiles (about ten seconds, announced on
stderr once; `compile_seconds` tells how long, so that loop timings can leave it out).
"""

from __future__ import annotations

import inspect
import math
import sys
import time

import numpy as np
from numba import njit
from numba.core import event


class _CompileClock(event.Listener):
    """Adds up the wall time numba spends compiling (cache misses only), and says once on stderr that it
    does, since it stalls the first run. Kernels compiled inside another's compilation count once."""

    def __init__(self):
        self.seconds = 0.0
        self.told = False
        self._depth = 0
        self._start = 0.0

    def on_start(self, ev):
        if self._depth == 0:
            self._start = time.perf_counter()
            if not self.told:
                self.told = True
                print("wtp: compiling the control loop for this machine (once after an install, about 10 s)",
                      file=sys.stderr, flush=True)
        self._depth += 1

    def on_end(self, ev):
        self._depth -= 1
        if self._depth == 0:
            self.seconds += time.perf_counter() - self._start


_compile_clock = _CompileClock()
event.register("numba:compile", _compile_clock)


def compile_seconds() -> float:
    """Wall time this process has spent compiling kernels so far [s] (0 when everything came from the cache)."""
    return _compile_clock.seconds


def kernel(function):
    """Compile `function` with numba (nopython, cached on disk)."""
    return njit(cache=True)(function)


def prepare(function, *arguments) -> None:
    """Load kernel `function`'s machine code for arguments of these types now, from numba's cache (compiled on
    a miss): otherwise numba does it at the first call, 5-40 ms that a control loop's first ticks must not wait."""
    parameters = list(inspect.signature(function.py_func).parameters.values())
    starred = next((k for k, p in enumerate(parameters) if p.kind is p.VAR_POSITIONAL), None)
    if starred is not None:  # numba takes a *args parameter's values as one tuple
        arguments = (*arguments[:starred], tuple(arguments[starred:]))
    function.compile(tuple(function.typeof_pyval(argument) for argument in arguments))


_FLOAT64 = np.dtype(np.float64)  # numpy's one native float64 dtype (others, e.g. byte-swapped, take the slow path)


def checked(value, shape: tuple[int, ...], name: str, error: type[Exception] = ValueError,
            in_place: bool = False) -> np.ndarray:
    """`value` as a float64 array of `shape` for a kernel, which checks no bounds; `error` naming it otherwise.

    Arrays of that shape and dtype pass as they are; anything else array-like is converted,
    unless `in_place` (the kernel writes into it: it must be such an array already, writeable).
    """
    if type(value) is np.ndarray and value.dtype is _FLOAT64 and value.shape == shape:
        if in_place and not value.flags.writeable:
            raise error(f"{name} must be writeable")
        return value
    if value is None:
        raise error(f"{name} is needed, got None")
    if in_place:
        raise error(f"{name} must be a float64 array of shape {shape}, got {type(value).__name__} "
                    f"{getattr(value, 'shape', '')} {getattr(value, 'dtype', '')}".rstrip())
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise error(f"{name} must be numbers of shape {shape}, got {value!r}") from None
    if array.shape != shape:
        raise error(f"{name} must have shape {shape}, got {array.shape}")
    return array


@kernel
def matvec(A, x, out):
    """out = A x for A (m, n), x (n,); returns out."""
    m, n = A.shape
    for i in range(m):
        total = 0.0
        for j in range(n):
            total += A[i, j] * x[j]
        out[i] = total
    return out


@kernel
def rmatvec(A, x, out):
    """out = A^T x for A (m, n), x (m,); returns out."""
    m, n = A.shape
    for j in range(n):
        total = 0.0
        for i in range(m):
            total += A[i, j] * x[i]
        out[j] = total
    return out


@kernel
def matmul(A, B, out):
    """out = A B for A (m, k), B (k, n); returns out."""
    m, k = A.shape
    n = B.shape[1]
    for i in range(m):
        for j in range(n):
            total = 0.0
            for p in range(k):
                total += A[i, p] * B[p, j]
            out[i, j] = total
    return out


@kernel
def gram(A, out):
    """out = A A^T for A (m, n); returns out."""
    m, n = A.shape
    for i in range(m):
        for j in range(i + 1):
            total = 0.0
            for p in range(n):
                total += A[i, p] * A[j, p]
            out[i, j] = total
            out[j, i] = total
    return out


@kernel
def smallest_eigenvalue(S, work):
    """The smallest eigenvalue of the symmetric matrix S (cyclic Jacobi; `work` is overwritten, same shape)."""
    n = S.shape[0]
    work[:, :] = S
    a = work
    for _ in range(50):
        off, diagonal = 0.0, 0.0
        for p in range(n):
            diagonal += a[p, p] * a[p, p]
            for q in range(p + 1, n):
                off += a[p, q] * a[p, q]
        if off <= 1e-32 * diagonal:
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = a[p, q]
                if apq == 0.0:
                    continue
                theta = (a[q, q] - a[p, p]) / (2.0 * apq)
                t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(n):  # columns p, q
                    akp, akq = a[k, p], a[k, q]
                    a[k, p] = c * akp - s * akq
                    a[k, q] = s * akp + c * akq
                for k in range(n):  # rows p, q
                    apk, aqk = a[p, k], a[q, k]
                    a[p, k] = c * apk - s * aqk
                    a[q, k] = s * apk + c * aqk
    smallest = a[0, 0]
    for p in range(1, n):
        smallest = min(smallest, a[p, p])
    return smallest


@kernel
def quaternion_xyzw(R, out):
    """out = the unit quaternion (x, y, z, w) of the rotation matrix R, as Eigen (and Pinocchio) compute it."""
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    if trace > 0.0:
        t = math.sqrt(trace + 1.0)
        out[3] = 0.5 * t
        t = 0.5 / t
        out[0] = (R[2, 1] - R[1, 2]) * t
        out[1] = (R[0, 2] - R[2, 0]) * t
        out[2] = (R[1, 0] - R[0, 1]) * t
        return out
    i = 0
    if R[1, 1] > R[0, 0]:
        i = 1
    if R[2, 2] > R[i, i]:
        i = 2
    j = (i + 1) % 3
    k = (j + 1) % 3
    t = math.sqrt(R[i, i] - R[j, j] - R[k, k] + 1.0)
    out[i] = 0.5 * t
    t = 0.5 / t
    out[3] = (R[k, j] - R[j, k]) * t
    out[j] = (R[j, i] + R[i, j]) * t
    out[k] = (R[k, i] + R[i, k]) * t
    return out


# Rotations for compiled kernels, which cannot call Pinocchio (pin.exp3 / pin.log3 outside them).

@kernel
def exp3(w):
    """Rotation matrix of the rotation vector w [rad] (Rodrigues); pin.exp3 for compiled kernels."""
    theta = math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    if theta < 1e-8:
        a, b = 1.0, 0.5
    else:
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta ** 2
    K = np.zeros((3, 3))
    K[0, 1], K[0, 2], K[1, 2] = -w[2], w[1], -w[0]
    K[1, 0], K[2, 0], K[2, 1] = w[2], -w[1], w[0]
    R = matmul(K, K, np.empty((3, 3)))
    for i in range(3):
        for j in range(3):
            R[i, j] = b * R[i, j] + a * K[i, j] + (1.0 if i == j else 0.0)
    return R


@kernel
def log3(R):
    """Rotation vector [rad] of the rotation matrix R, angle in [0, pi]; pin.log3 for compiled kernels.

    The angle from atan2(sin, cos), both read off R (accurate at every angle, unlike acos near pi).
    """
    w = np.empty(3)
    w[0], w[1], w[2] = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    sin_theta = 0.5 * math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    cos_theta = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    theta = math.atan2(sin_theta, cos_theta)
    if math.pi - theta > 1e-3:
        scale = 0.5 if theta < 1e-6 else 0.5 * theta / sin_theta
        for i in range(3):
            w[i] *= scale
        return w
    # near pi the skew part vanishes: the axis from the diagonal, its signs from the symmetric part
    k = 0
    for i in range(3):
        if R[i, i] > R[k, k]:
            k = i
    sign = 1.0 if w[k] >= 0.0 else -1.0
    for i in range(3):
        magnitude = theta * math.sqrt(max((R[i, i] - cos_theta) / (1.0 - cos_theta), 0.0))
        w[i] = sign * (magnitude if i == k else math.copysign(magnitude, R[i, k] + R[k, i]))
    return w
