"""Closed-form eigenvalues of symmetric 2 x 2 matrices, the one routine the built-in controllers share."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["eig_sym2"]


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
