"""Small helpers that turn arrays into report.json figures: RMS, maximum, JSON-clean copies."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["clean", "largest", "rms"]


def rms(x: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else None


def largest(x: np.ndarray) -> float | None:
    return float(np.max(x)) if x.size else None


def clean(value: Any) -> Any:
    """JSON-able copy: numpy to Python, NaN and infinities to None."""
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return [clean(v) for v in value.tolist()]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value
