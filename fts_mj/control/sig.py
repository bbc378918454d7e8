"""sig(z)^p = sign(z) |z|^p and its derivative, with an optional boundary layer.

Inside the layer |z| < delta the function is replaced by its chord z * delta^(p-1), which
is continuous at |z| = delta and Lipschitz; delta = 0 is the paper's exact function.

Written once for both paths: these are numba ufuncs, element-wise on numpy arrays for the
per-agent reference and scalar calls inside the compiled kernel.
"""
from __future__ import annotations

import numpy as np
from numba import float64, vectorize


@vectorize([float64(float64, float64, float64)], cache=True)
def sig(z, p, delta):
    """sig(z)^p element-wise; ``delta`` > 0 is the half-width of the linear boundary layer."""
    a = abs(z)
    if delta > 0.0 and a < delta:
        return z * delta ** (p - 1.0)
    return np.sign(z) * a ** p


@vectorize([float64(float64, float64, float64, float64)], cache=True)
def dsig(z, p, delta, floor):
    """d sig(z)^p / dz element-wise. The exact derivative p|z|^(p-1) is singular at 0: |z| is
    floored at ``floor`` outside the boundary layer; inside it the chord's slope delta^(p-1)."""
    a = abs(z)
    if delta > 0.0 and a < delta:
        return delta ** (p - 1.0)
    return p * max(a, floor) ** (p - 1.0)
