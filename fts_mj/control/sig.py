"""sig(z)^p = sign(z) |z|^p and its derivative, with an optional boundary layer.

Inside the layer |z| < delta the function is replaced by its chord z * delta^(p-1), which
is continuous at |z| = delta and Lipschitz; delta = 0 is the paper's exact function.

Written once for every path: :func:`sig1` and :func:`dsig1` are the bodies, called on floats
by the compiled kernel and the implicit solver; :func:`sig` and :func:`dsig` are the same as
numba ufuncs, element-wise on numpy arrays for the per-agent reference.
"""
from __future__ import annotations

import numpy as np
from numba import float64, njit, vectorize


@njit(cache=True, inline="always")
def sig1(z, p, delta):
    """sig(z)^p of one float: the body of :func:`sig`, for compiled callers (a ufunc called on
    scalars inside a loop of thousands of calls per tick costs several times the arithmetic)."""
    a = abs(z)
    if delta > 0.0 and a < delta:
        return z * delta ** (p - 1.0)
    return np.sign(z) * a ** p


@njit(cache=True, inline="always")
def dsig1(z, p, delta, floor):
    """d sig(z)^p / dz of one float: the body of :func:`dsig`. ``floor`` = 0 gives the exact,
    unfloored derivative (inf at z = 0 outside a boundary layer: the implicit solver's)."""
    a = abs(z)
    if delta > 0.0 and a < delta:
        return delta ** (p - 1.0)
    a = max(a, floor)
    if a == 0.0:
        return np.inf
    return p * a ** (p - 1.0)


@vectorize([float64(float64, float64, float64)], cache=True)
def sig(z, p, delta):
    """sig(z)^p element-wise; ``delta`` > 0 is the half-width of the linear boundary layer."""
    return sig1(z, p, delta)


@vectorize([float64(float64, float64, float64, float64)], cache=True)
def dsig(z, p, delta, floor):
    """d sig(z)^p / dz element-wise. The exact derivative p|z|^(p-1) is singular at 0: |z| is
    floored at ``floor`` outside the boundary layer; inside it the chord's slope delta^(p-1)."""
    return dsig1(z, p, delta, floor)
