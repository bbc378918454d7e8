"""The scalar equations of the implicit (backward-Euler) discretization of the law, and their solver.

``controller.discretization = "implicit"`` evaluates every sig term an agent owns at the *next*
sample instead of the current one (Acary & Brogliato 2010; Polyakov, Efimov & Brogliato 2019).
With the neighbours' values held, each such update is one scalar equation per joint,

    lin * w + sum_k c_k sig(w - o_k)^p = rhs,      lin > 0, c_k >= 0,                      (*)

whose left side is continuous and strictly increasing in w, so it has exactly one root. The
three instances (docs/discretization.md derives them):

- the estimator (19): w = sum_j b_ij (v̂_i⁺ - v̂_j), lin = 1, one term c = dt y1 sum_j b_ij, o = 0;
- the virtual error (17), (18): w = s_i⁺ - s_i, lin = 1 + dt (a + y + k3 sum_j a_ij),
  c_j = dt k4 a_ij, o_j = s_j - s_i;
- the position term (16): w = x_i⁺ - x_i - dt ẋ_i = dt² ẍ_i, lin = 1 + dt k1 sum_j a_ij,
  c_j = dt k2 a_ij, o_j = x_j - x_i + dt (ẋ_j - ẋ_i) (the neighbour's predicted next position,
  relative to agent i's inertial one).

The unknowns are increments, so that the relative tolerance applies to what the torque is made
of and not to the (much larger) states.

:func:`solve` finds the root by a safeguarded Newton iteration: a bracket from the offsets and the
linear part, Newton steps while they stay inside it and halve it at least every second step,
bisection otherwise. It stops when the bracket [lo, hi] holding the root is at most
``tol(w) = TOL_REL * m / lin + TOL_ABS`` wide (m: the size of the terms of (*) at w, see
:func:`tolerance`), so the returned w is within tol of the root
(and exact when the residual is exactly zero). Written once, with numba, for both the per-agent
reference and the compiled kernel.
"""
from __future__ import annotations

import numpy as np

from fts_mj.jitcache import njit  # numba's njit, its cache stamped with the package's source
from fts_mj.control.sig import chord, sig_dsig1
from fts_mj.control.sig import sig1 as _sig


TOL_REL = 1e-14  # relative tolerance on the root of (*)
TOL_ABS = 1e-30  # absolute floor (in the unknown's unit: rad/s or rad), far below rounding of any state
MAX_ITER = 300  # bisection alone from a bracket of width 1e3 to TOL_ABS takes ~110 halvings
WARM_STEPS = 6  # Newton steps from a guess before solve_from_counted falls back to the bracket


@njit(cache=True, inline="always")
def residual(w, lin, c, o, n, p, delta, rhs):
    """lin w + sum_{k < n} c[k] sig(w - o[k])^p - rhs: the residual of (*) at w (float).

    ``c``, ``o`` (>= n,): weights and offsets; ``delta`` the boundary layer of sig (0 exact)."""
    g = lin * w - rhs
    for k in range(n):
        g += c[k] * _sig(w - o[k], p, delta)
    return g


@njit(cache=True, inline="always")
def _evaluate(w, lin, c, o, n, p, delta, rhs):
    """(residual, slope, size) at w in one pass: the residual of (*), its derivative (inf at an
    offset, where sig^p is vertical) and m = lin |w| + |rhs| + sum_k c_k |sig(w - o_k)^p|."""
    g = lin * w - rhs
    d = lin
    m = lin * abs(w) + abs(rhs)
    cd = chord(p, delta)
    for k in range(n):
        # one power for both; unfloored: the slope is inf at z = 0 outside a boundary layer
        s, ds = sig_dsig1(w - o[k], p, delta, cd, 0.0, np.inf)
        t = c[k] * s
        g += t
        m += abs(t)
        d += c[k] * ds
    return g, d, m


@njit(cache=True)
def tolerance(w, lin, c, o, n, p, delta, rhs):
    """The stopping width of :func:`solve` near w: TOL_REL * m / lin + TOL_ABS, with
    m = lin |w| + |rhs| + sum_k c_k |sig(w - o_k)^p| the size of the terms of (*), the scale of
    the residual's rounding (the slope is at least lin, so the residual changes sign across the
    root by more than its rounding)."""
    return TOL_REL * _evaluate(w, lin, c, o, n, p, delta, rhs)[2] / lin + TOL_ABS


@njit(cache=True)
def solve_counted(lin, c, o, n, p, delta, rhs):
    """(w, iterations): the root of (*) and the number of evaluations after the bracket.

    ``lin`` > 0, ``c`` (>= n,) >= 0, ``o`` (>= n,), exponent ``p`` in (0, 1], boundary layer
    ``delta`` >= 0 (0: the exact sig)."""
    if n == 0:
        return rhs / lin, 0
    # bracket: the residual at every offset; the root lies between the two that straddle zero,
    # or beyond the extreme ones, where sig(w - o_k) has one sign and lin w bounds the root
    lo, hi = -np.inf, np.inf
    glo, ghi = -np.inf, np.inf
    for k in range(n):
        g = residual(o[k], lin, c, o, n, p, delta, rhs)
        if g == 0.0:
            return o[k], 0
        if g < 0.0 and o[k] > lo:
            lo, glo = o[k], g
        elif g > 0.0 and o[k] < hi:
            hi, ghi = o[k], g
    csum = 0.0
    for k in range(n):
        csum += c[k]
    if hi == np.inf:
        # root w = lo + e above every offset: every sig(w - o_k) >= sig(e), so
        # lin e + csum sig(e) <= R = -residual(lo), hence e <= min(R / lin, (R / csum)^(1/p))
        r = -glo
        e = r / lin
        if csum > 0.0 and delta == 0.0:
            e = min(e, (r / csum) ** (1.0 / p))
        hi = lo + e
        ghi = residual(hi, lin, c, o, n, p, delta, rhs)
        step = max(e, 1e-15 * abs(lo), TOL_ABS)
        while ghi < 0.0:  # rounding only: widen, doubling the step
            hi = hi + step
            step *= 2.0
            ghi = residual(hi, lin, c, o, n, p, delta, rhs)
    if lo == -np.inf:  # the mirror image: root below every offset
        r = ghi
        e = r / lin
        if csum > 0.0 and delta == 0.0:
            e = min(e, (r / csum) ** (1.0 / p))
        lo = hi - e
        glo = residual(lo, lin, c, o, n, p, delta, rhs)
        step = max(e, 1e-15 * abs(hi), TOL_ABS)
        while glo > 0.0:
            lo = lo - step
            step *= 2.0
            glo = residual(lo, lin, c, o, n, p, delta, rhs)
    if glo == 0.0:
        return lo, 0
    if ghi == 0.0:
        return hi, 0
    # Newton from the end with the smaller residual, safeguarded by the bracket
    w = lo if -glo < ghi else hi
    g, d, m = _evaluate(w, lin, c, o, n, p, delta, rhs)
    return _refine(lo, glo, hi, ghi, w, g, d, m, 1, lin, c, o, n, p, delta, rhs)


@njit(cache=True, inline="always")
def _refine(lo, glo, hi, ghi, w, g, d, m, it, lin, c, o, n, p, delta, rhs):
    """(w, it): the safeguarded Newton iteration inside the bracket [lo, hi] (glo < 0 < ghi its
    residuals) from the point w of the bracket, (g, d, m) its :func:`_evaluate`, ``it``
    evaluations made so far. A Newton step that leaves the bracket, or one after a step that did
    not halve |residual|, is replaced by bisection; it stops when the bracket is within tol."""
    bisect = False
    while it < MAX_ITER:
        tol = TOL_REL * m / lin + TOL_ABS
        if hi - lo <= tol:
            break
        probing = False
        if bisect or not np.isfinite(d):
            wn = 0.5 * (lo + hi)
        else:
            dx = g / d
            if abs(dx) <= tol:
                # Newton has converged to within tol: probe one tol beyond w, toward the root,
                # so that the bracket closes around it
                wn = w - tol if g > 0.0 else w + tol
                probing = True
            else:
                wn = w - dx
            if not (lo < wn < hi):
                wn = 0.5 * (lo + hi)
        gn, dn, mn = _evaluate(wn, lin, c, o, n, p, delta, rhs)
        it += 1
        if gn == 0.0:
            return wn, it
        if gn < 0.0:
            lo, glo = wn, gn
        else:
            hi, ghi = wn, gn
        bisect = (not probing) and abs(gn) > 0.5 * abs(g)
        w, g, d, m = wn, gn, dn, mn
    # a last Newton step inside the closed bracket takes w from within tol of the root to
    # within rounding of it, so that two callers that sum the same terms in different orders,
    # or start from different guesses, get the same root to far better than tol. From the last
    # point; where that step leaves the bracket (the last point was a probe a hair past the
    # root, its residual rounding), from the bracket's other end with the same slope (it
    # barely changes across a bracket of width tol)
    if np.isfinite(d) and d > 0.0:
        wp = w - g / d
        if lo <= wp <= hi:
            return wp, it
        wp = (hi - ghi / d) if w == lo else (lo - glo / d)
        if lo <= wp <= hi:
            return wp, it
    return w, it


@njit(cache=True)
def solve_from_counted(lin, c, o, n, p, delta, rhs, guess):
    """(w, evaluations): the root of (*) (arguments as :func:`solve_counted`) by Newton from
    ``guess`` (a float in the unknown's unit), within :func:`tolerance` as :func:`solve_counted`.

    No bracket from the offsets (n evaluations of n powers each): plain Newton steps from the
    guess, a step of at most tol replaced by a probe one tol beyond (as :func:`_refine` does),
    until two points straddle the root; from there the safeguarded iteration of
    :func:`_refine`. A guess from which :data:`WARM_STEPS` steps do not straddle the root (an
    infinite slope at an offset, a slow approach along a kink) falls back to
    :func:`solve_counted` from scratch, its evaluations added, so that any guess gives a root
    within tol; a good one (the root moves little between ticks) saves the bracket's n
    residuals and some Newton steps besides."""
    if n == 0:
        return rhs / lin, 0
    if not np.isfinite(guess):
        return solve_counted(lin, c, o, n, p, delta, rhs)
    # the root lies in [L, U]: above every offset each term is positive, so lin w < rhs there
    # (and the mirror image below); guess and steps are kept inside, so that a bracket found
    # from a wild guess is no wider than the offsets' own (bisection from 1e300 would not end)
    L = U = rhs / lin
    for k in range(n):
        L = min(L, o[k])
        U = max(U, o[k])
    w = min(max(guess, L), U)
    g, d, m = _evaluate(w, lin, c, o, n, p, delta, rhs)
    it = 1
    if not np.isfinite(g):  # a guess so far out that a term overflows
        w, cold = solve_counted(lin, c, o, n, p, delta, rhs)
        return w, it + cold
    if g == 0.0:
        return w, it
    lo, glo, hi, ghi = -np.inf, -np.inf, np.inf, np.inf
    if g < 0.0:
        lo, glo = w, g
    else:
        hi, ghi = w, g
    for _ in range(WARM_STEPS):
        if not (np.isfinite(d) and d > 0.0):
            break
        tol = TOL_REL * m / lin + TOL_ABS
        dx = g / d
        wn = w - dx if abs(dx) > tol else (w - tol if g > 0.0 else w + tol)
        if not np.isfinite(wn):
            break
        wn = min(max(wn, L), U)
        gn, dn, mn = _evaluate(wn, lin, c, o, n, p, delta, rhs)
        it += 1
        if gn == 0.0:
            return wn, it
        # f is increasing: the new point moves the bound on its side (Newton can overshoot)
        if gn < 0.0:
            if wn > lo:
                lo, glo = wn, gn
        elif wn < hi:
            hi, ghi = wn, gn
        w, g, d, m = wn, gn, dn, mn
        if lo > -np.inf and hi < np.inf:
            return _refine(lo, glo, hi, ghi, w, g, d, m, it, lin, c, o, n, p, delta, rhs)
    w, cold = solve_counted(lin, c, o, n, p, delta, rhs)
    return w, it + cold


@njit(cache=True, inline="always")
def solve(lin, c, o, n, p, delta, rhs):
    """The root w of (*), within :func:`tolerance` (see the module docstring for the arguments)."""
    return solve_counted(lin, c, o, n, p, delta, rhs)[0]


@njit(cache=True, inline="always")
def solve_warm(lin, c, o, n, p, delta, rhs, roots):
    """The root w of (*) within :func:`tolerance`, Newton started from the root of the same
    equation two solves before (:func:`solve_from_counted`); the one solver of both the per-agent
    reference and the compiled kernel.

    ``roots`` (2,): the equation's last two roots, older first (zeros before any), shifted here
    (w appended) whenever there are terms (n > 0). Two solves back and not one: on the paper's
    implicit run the increments (the unknowns) alternate in sign from tick to tick, each about
    equal to the one two ticks before, so the last root is a guess as bad as 2 |w| while the
    one before is within a few 1e-4 of w; a smooth sequence of roots is served about as well
    by either."""
    if n == 0:
        return rhs / lin
    w = solve_from_counted(lin, c, o, n, p, delta, rhs, roots[0])[0]
    roots[0] = roots[1]
    roots[1] = w
    return w
