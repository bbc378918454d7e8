"""sig(z)^p = sign(z) |z|^p and its derivative, with an optional boundary layer.

Inside the layer |z| < delta the function is replaced by its chord z * delta^(p-1), which
is continuous at |z| = delta and Lipschitz; delta = 0 is the paper's exact function.

Written once for every path: :func:`sig1`, :func:`dsig1` and :func:`sig_dsig1` are the bodies,
called on floats by the compiled kernel and the implicit solver; :func:`sig` and :func:`dsig`
are the same as numba ufuncs, element-wise on numpy arrays for the per-agent reference.

One power per value: the derivative is written p |z|^p / |z|, from the same |z|^p that sig
uses, so that :func:`sig_dsig1` gives both for one ``pow`` (a fractional pow is most of the
law's cost, docs/architecture.md) and is bitwise the pair (:func:`sig1`, :func:`dsig1`). The
constants of the layer and of the floor (``delta^(p-1)``, the slope at the floor) are the
caller's to compute once, by :func:`chord` and :func:`floor_slope`.
"""
from __future__ import annotations

import numpy as np

from fts_mj.jitcache import njit  # numba's njit, its cache stamped with the package's source


@njit(cache=True, inline="always")
def chord(p, delta):
    """delta^(p-1): the slope of sig(z)^p's chord inside the boundary layer (0 when delta = 0)."""
    return delta ** (p - 1.0) if delta > 0.0 else 0.0


@njit(cache=True, inline="always")
def floor_slope(p, floor):
    """p floor^p / floor: d sig(z)^p / dz at |z| = ``floor`` (inf when floor = 0)."""
    return p * floor ** p / floor if floor > 0.0 else np.inf


@njit(cache=True, inline="always")
def sig_dsig1(z, p, delta, cdelta, floor, dfloor):
    """(sig(z)^p, d sig(z)^p / dz) of one float for one ``pow``: bitwise (:func:`sig1`,
    :func:`dsig1`). ``cdelta`` = :func:`chord` (p, delta), ``dfloor`` = :func:`floor_slope`
    (p, floor): constants the caller computes once per tick."""
    a = abs(z)
    if delta > 0.0 and a < delta:
        return z * cdelta, cdelta
    q = a ** p
    if a < floor or a == 0.0:  # the slope of the floor: at a = floor both branches agree
        return np.sign(z) * q, dfloor
    return np.sign(z) * q, p * q / a


@njit(cache=True, inline="always")
def sigc1(z, p, delta, cdelta):
    """sig(z)^p of one float, ``cdelta`` = :func:`chord` (p, delta) computed by the caller."""
    if delta > 0.0 and abs(z) < delta:
        return z * cdelta
    return np.sign(z) * abs(z) ** p


@njit(cache=True, inline="always")
def sig1(z, p, delta):
    """sig(z)^p of one float: the body of :func:`sig`, for compiled callers (a ufunc called on
    scalars inside a loop of thousands of calls per tick costs several times the arithmetic)."""
    return sigc1(z, p, delta, chord(p, delta))


@njit(cache=True, inline="always")
def dsig1(z, p, delta, floor):
    """d sig(z)^p / dz of one float: the body of :func:`dsig`. ``floor`` = 0 gives the exact,
    unfloored derivative (inf at z = 0 outside a boundary layer: the implicit solver's)."""
    return sig_dsig1(z, p, delta, chord(p, delta), floor, floor_slope(p, floor))[1]


# sig and dsig element-wise for Python callers (the per-agent reference, V(0) of the theory,
# the tests): compiled loops over flat arrays, cached on disk like the kernel. Not numba ufuncs:
# a ufunc builds its loop wrappers in every process (at import with its signatures given, else
# at its first call), about 1 s of CPU that every run paid for the theory's V(0).
@njit(cache=True)
def _sig_flat(z, p, delta):
    out = np.empty_like(z)
    for i in range(z.shape[0]):
        out[i] = sig1(z[i], p, delta)
    return out


@njit(cache=True)
def _dsig_flat(z, p, delta, floor):
    out = np.empty_like(z)
    for i in range(z.shape[0]):
        out[i] = dsig1(z[i], p, delta, floor)
    return out


def _elementwise(kernel, z, *consts):
    a = np.asarray(z, dtype=np.float64)
    out = kernel(np.ascontiguousarray(a).reshape(-1), *(float(c) for c in consts)).reshape(a.shape)
    return out if a.ndim else out[()]


def sig(z, p, delta):
    """sig(z)^p element-wise (``z`` a float or an array; ``p``, ``delta`` floats); ``delta`` > 0
    is the half-width of the linear boundary layer."""
    return _elementwise(_sig_flat, z, p, delta)


def dsig(z, p, delta, floor):
    """d sig(z)^p / dz element-wise (``z`` a float or an array; the rest floats). The exact
    derivative p|z|^(p-1) is singular at 0: |z| is floored at ``floor`` outside the boundary
    layer; inside it the chord's slope delta^(p-1)."""
    return _elementwise(_dsig_flat, z, p, delta, floor)
