"""controller.discretization = "implicit": the scalar solver, a scalar finite-time system, and the
paper's scenario (docs/discretization.md)."""
import numpy as np
import pytest

import fts_mj
from fts_mj.control import implicit
from fts_mj.control.implicit import residual, solve, solve_counted, solve_from_counted, solve_warm, tolerance
from fts_mj.control.sig import sig as sig_ufunc
from fts_mj.errors import ScenarioError


def _random_equation(rng):
    """A random instance of lin w + sum_k c_k sig(w - o_k)^p = rhs over many decades."""
    n = int(rng.integers(0, 6))
    c = np.abs(rng.normal(size=6)) * 10 ** rng.uniform(-6, 1)
    o = rng.normal(size=6) * 10 ** rng.uniform(-14, 1)
    lin = 1.0 + abs(rng.normal()) * rng.uniform(0, 0.2)
    p = rng.uniform(0.05, 1.0)
    rhs = rng.normal() * 10 ** rng.uniform(-16, 1)
    if n and rng.random() < 0.2:
        rhs = lin * o[0]  # roots near an offset, where sig is vertical
    delta = 0.0 if rng.random() < 0.7 else 10 ** rng.uniform(-6, -1)
    return lin, c, o, n, p, delta, rhs


def test_solver_meets_its_tolerance_at_random_points():
    """At 20000 random equations (up to 5 terms, exponents 0.05-1, offsets and right sides over
    15 decades, with and without a boundary layer) the residual changes sign across
    [w - tol, w + tol], tol = 1e-14 of the equation's terms + 1e-30: the root is within tol of w."""
    rng = np.random.default_rng(15)
    worst = 0
    for _ in range(20000):
        lin, c, o, n, p, delta, rhs = _random_equation(rng)
        w, iterations = solve_counted(lin, c, o, n, p, delta, rhs)
        tol = tolerance(w, lin, c, o, n, p, delta, rhs)
        if delta == 0.0:  # the stated tolerance
            size = lin * abs(w) + abs(rhs) + np.sum(c[:n] * np.abs(w - o[:n]) ** p)
            assert tol == pytest.approx(1e-14 * size / lin + 1e-30, rel=1e-9)
        assert residual(w - tol, lin, c, o, n, p, delta, rhs) <= 0.0 <= residual(w + tol, lin, c, o, n, p, delta, rhs)
        worst = max(worst, iterations)
    assert worst < implicit.MAX_ITER  # never stopped by the iteration cap


def _within_tol(w, lin, c, o, n, p, delta, rhs):
    tol = tolerance(w, lin, c, o, n, p, delta, rhs)
    return residual(w - tol, lin, c, o, n, p, delta, rhs) <= 0.0 <= residual(w + tol, lin, c, o, n, p, delta, rhs)


def test_warm_started_solver_meets_its_tolerance_from_any_guess():
    """At 5000 random equations (as above, plus exponents 0.01 and 0.999), from guesses near the
    root, far from it (1e8 away), at an offset (an infinite slope), at zero, at a huge value
    (a term overflows) and not finite: the warm-started root is within tol, as the cold one."""
    rng = np.random.default_rng(21)
    for k in range(5000):
        lin, c, o, n, p, delta, rhs = _random_equation(rng)
        if k % 5 == 0:
            p = (0.01, 0.999)[k % 2]
        if n == 0:
            continue
        w0 = solve(lin, c, o, n, p, delta, rhs)
        for guess in (w0, w0 * (1 + 1e-3), w0 + 1e-9, w0 - 1e8, w0 + 1e8, o[0], o[n - 1], 0.0, 1e300, np.nan, np.inf):
            w, _ = solve_from_counted(lin, c, o, n, p, delta, rhs, guess)
            assert _within_tol(w, lin, c, o, n, p, delta, rhs), (lin, c[:n], o[:n], p, delta, rhs, guess, w)


def test_warm_start_near_the_root_saves_evaluations():
    """From a guess within 1e-3 (relative) of the root, the warm-started solve needs at most
    2/3 of the evaluations of the cold one with its bracket (n residuals at the offsets, plus one
    where the root lies beyond them), averaged over 3000 random equations with terms."""
    rng = np.random.default_rng(4)
    warm = cold = 0
    for _ in range(3000):
        lin, c, o, n, p, delta, rhs = _random_equation(rng)
        if n == 0:
            continue
        w0, it = solve_counted(lin, c, o, n, p, delta, rhs)
        cold += it + n
        warm += solve_from_counted(lin, c, o, n, p, delta, rhs, w0 * (1 + 1e-3 * rng.uniform(-1, 1)))[1]
    assert warm <= 2 / 3 * cold, (warm, cold)  # measured: 0.58


def test_solve_warm_keeps_the_last_two_roots():
    """solve_warm starts from roots[0] (two solves back) and shifts the new root in; an
    equation without terms (a rest) leaves the history alone."""
    c, o = np.array([0.5, 0.2]), np.array([0.1, -0.3])
    roots = np.zeros(2)
    ws = [solve_warm(1.0, c, o, 2, 0.3, 0.0, rhs, roots) for rhs in (1.0, 2.0)]
    np.testing.assert_array_equal(roots, ws)
    assert solve_warm(2.0, c, o, 0, 0.3, 0.0, 3.0, roots) == 1.5
    np.testing.assert_array_equal(roots, ws)
    w3 = solve_warm(1.0, c, o, 2, 0.3, 0.0, 3.0, roots)
    np.testing.assert_array_equal(roots, [ws[1], w3])
    assert _within_tol(w3, 1.0, c, o, 2, 0.3, 0.0, 3.0)


def test_solver_is_exact_on_closed_forms():
    """lin w = rhs without terms; w + c sig(w)^1 = z is linear: w = z / (1 + c); an exact zero at an offset."""
    assert solve(2.0, np.zeros(1), np.zeros(1), 0, 0.3, 0.0, 3.0) == 1.5
    w = solve(1.0, np.array([0.5]), np.array([0.0]), 1, 1.0, 0.0, 3.0)
    assert abs(w - 2.0) <= 1e-14 * 2.0
    assert solve(1.0, np.array([0.5, 0.5]), np.array([-1.0, 1.0]), 2, 0.3, 0.0, 0.0) == 0.0


def test_scalar_sig_equals_the_shared_ufunc():
    """The solver's scalar sig is control/sig.py's, bit for bit."""
    rng = np.random.default_rng(0)
    z = rng.normal(size=2000) * 10.0 ** rng.uniform(-20, 1, size=2000)
    for p, delta in ((0.3, 0.0), (0.7, 0.0), (0.3, 1e-2)):
        ours = np.array([implicit._sig(v, p, delta) for v in z])
        np.testing.assert_array_equal(ours, sig_ufunc(z, p, delta))


@pytest.mark.parametrize("alpha", [0.3, 0.7])
def test_scalar_finite_time_system_implicit_converges_explicit_chatters(alpha):
    """x' = -k sig(x)^alpha, k = 3, dt = 1 ms, x(0) = 1: backward Euler (x⁺ + dt k sig(x⁺) = x,
    solved by control/implicit.py) never changes sign and reaches exactly 0 within 2 s; forward
    Euler ends on the period-2 orbit +-(k dt / 2)^(1/(1-alpha)), a sign change at every step."""
    k, dt, steps = 3.0, 1e-3, 3000
    c, o = np.array([dt * k]), np.zeros(1)
    xi, xe = 1.0, 1.0
    imp, exp_ = [], []
    for _ in range(steps):
        xi = solve(1.0, c, o, 1, alpha, 0.0, xi)
        xe = xe - dt * k * np.sign(xe) * abs(xe) ** alpha
        imp.append(xi)
        exp_.append(xe)
    imp, exp_ = np.array(imp), np.array(exp_)
    assert (imp >= 0.0).all()  # no sign flip, ever
    assert np.flatnonzero(imp == 0.0).size and np.flatnonzero(imp == 0.0)[0] < 2000  # exactly 0, then stays
    assert (imp[np.flatnonzero(imp == 0.0)[0]:] == 0.0).all()
    tail = exp_[-1000:]
    flips = np.count_nonzero(np.sign(tail[1:]) != np.sign(tail[:-1]))
    assert flips >= 900  # explicit: a sign change nearly every step
    # a period-2 limit cycle x -> -x, x = dt k x^alpha / 2, not convergence
    np.testing.assert_allclose(np.abs(tail), (k * dt / 2.0) ** (1.0 / (1.0 - alpha)), rtol=1e-6)


def test_paper_scenario_implicit_meets_the_target(paper):
    """The exact law (no boundary layer) at dt = 1 ms, implicit: final velocity error <= 1e-4
    rad/s (explicit: 5.0e-3), and the chattering gone: the torque's variation over the last
    3 s below 10 N m/s (explicit: ~4e4) while both settle in position."""
    imp = fts_mj.simulate(paper.replace({"controller.discretization": "implicit"}))
    m = imp.metrics
    assert m["final_velocity_error"] <= 1e-4
    assert m["final_position_error"] <= 1e-8
    assert m["final_estimator_error"] <= 1e-12
    assert m["settling_time_position"] is not None and m["settling_time_position"] < 8.0
    tr = imp.trajectory
    win = tr.t >= tr.t[-1] - 3.0
    tv = np.abs(np.diff(tr.tau[win], axis=0)).sum(axis=0).max() / 3.0  # [N m / s], worst joint
    assert tv < 10.0


def test_paper_scenario_implicit_and_explicit_agree_to_first_order(paper):
    """Before the first change of sign of any x_i - x_j (the first 0.1 s) the two discretizations
    differ by O(dt) in position: at most 10 dt rad, and halving dt halves the gap (ratio 1.7-2.3)."""
    gaps = []
    for dt in (1e-3, 5e-4):
        s = paper.replace({"sim.dt": dt, "sim.t_final": 0.1})
        a = fts_mj.simulate(s).trajectory
        b = fts_mj.simulate(s.replace({"controller.discretization": "implicit"})).trajectory
        gaps.append(np.abs(a.x - b.x).max())
        assert gaps[-1] <= 10 * dt
    assert 1.7 <= gaps[0] / gaps[1] <= 2.3


def test_unknown_discretization_is_refused_in_one_line(paper):
    with pytest.raises(ScenarioError, match=r"controller.discretization.*'explicit', 'implicit'"):
        paper.replace({"controller.discretization": "semi"})
