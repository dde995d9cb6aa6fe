"""Closed-form eigenvalues of symmetric 2 x 2 matrices, the one routine the built-in controllers share, and the
eigenvalue floor built on it."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["eig_sym2", "floor_sym2"]


def eig_sym2(a: Any, b: Any, d: Any) -> tuple[Any, Any]:
    """[[a, b], [b, d]]: (half, r), the eigenvalues being half - r <= half + r.

    half = (a + d) / 2 is their mean and r = hypot((a - d) / 2, b) >= 0 half their gap (r = 0: a multiple
    of I).  Python floats (a controller's per-period path) stay Python floats (math.hypot, no numpy scalar
    overhead); arrays are evaluated elementwise (np.hypot).
    """
    half = 0.5 * (a + d)
    if isinstance(half, float) and isinstance(b, float):
        return half, math.hypot(0.5 * (a - d), b)
    return half, np.hypot(0.5 * (a - d), b)


def floor_sym2(a: float, b: float, d: float, floor: float) -> tuple[float, float, float]:
    """The symmetric [[a, b], [b, d]] with its eigenvalues raised to at least ``floor`` (same eigenvectors):
    its entries (a, b, d), Python floats.

    With M = lo P_lo + hi P_hi and P_hi = (M - lo I) / (hi - lo), the floored matrix is
    lo2 (I - P_hi) + hi2 P_hi, lo2 = max(lo, floor), hi2 = max(hi, floor).
    """
    half_tr, r = eig_sym2(a, b, d)
    lo, hi = half_tr - r, half_tr + r
    if lo >= floor:
        return a, b, d
    if r == 0.0:
        return max(lo, floor), 0.0, max(lo, floor)
    lo2, hi2 = max(lo, floor), max(hi, floor)
    w = (hi2 - lo2) / (hi - lo)
    return lo2 + w * (a - lo), w * b, lo2 + w * (d - lo)
