"""The paper's theory as numbers (fts_mj.analysis.theory) and the schedule generator (fts_mj.network.generator)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fts_mj.errors import ScheduleError
from fts_mj.network.graph import build_graph
from fts_mj.network.schedule import schedule_from_intervals
from fts_mj.network.generator import generate_schedule
from fts_mj.analysis.theory import analyse, epsilon_max, gamma_range, l1_upper


def test_ring_lambda_min_and_lemma22(paper):
    r = analyse(paper)
    assert r.lambda_min_H == pytest.approx(0.18639, abs=1e-5)
    assert r.lambda_min_H_B == pytest.approx(0.18639, abs=1e-5)
    # undirected graph: H symmetric, so c = d, F = I and U = 2H (Lemma 2.2), to 1e-12
    np.testing.assert_allclose(r.F, np.ones(4), atol=1e-12)
    np.testing.assert_allclose(r.U, 2 * build_graph(paper.network).H, atol=1e-12)
    assert r.lambda_min_U == pytest.approx(2 * 0.18639, abs=2e-5)


def test_paper_l1_l2_feasible_on_the_ring(paper):
    r = analyse(paper)
    lam = r.lambda_min_H
    assert r.conditions_c1_c4_hold
    # the interval by hand: C2 gives the low end, C1 the high end
    assert r.gamma_low == pytest.approx(1 / (2 * 3 * lam + 2 * (0.5 + 1.2) - 2.1), rel=1e-12)
    assert r.gamma_high == pytest.approx(2 * 8 * lam - 2.1, rel=1e-12)
    assert r.gamma_low == pytest.approx(0.41350, abs=1e-5) and r.gamma_high == pytest.approx(0.88230, abs=1e-5)
    assert r.epsilon_tolerable == pytest.approx(0.5676, abs=1e-4)
    # the paper's own schedule has epsilon = 5/6 > 0.5676: C5, hence Theorem 2, fails there
    assert r.epsilon == pytest.approx(5 / 6) and not r.theorem2_conditions_hold and r.bound_T is None
    # a generated schedule below the tolerable ratio satisfies all five
    ok = analyse(paper.replace({"schedule.rest_ratio": 0.5}))
    assert ok.theorem2_conditions_hold and ok.bound_T is not None and ok.bound_T > ok.bound_T1 > 0


def test_path_graph_infeasible(paper):
    r = analyse(paper.replace({"network.topology": "path"}))
    assert r.lambda_min_H == pytest.approx(0.12061, abs=1e-5)
    assert not r.conditions_c1_c4_hold and not r.theorem2_conditions_hold
    assert r.gamma_high == pytest.approx(2 * 8 * r.lambda_min_H - 2.1, rel=1e-12) and r.gamma_high < 0


def _brute_epsilon_max(lam, g, n=1500):
    """max l1/(l1+l2) over a dense (l1, Gamma) grid, l2 the smallest value C3, C4 allow."""
    c = 2 * (g.a + g.y)
    l1 = np.linspace(1e-4, 2 * g.k1 * lam, n)[:, None]
    gam = np.geomspace(1e-4, 10.0, n)[None, :]
    ok = (gam <= 2 * g.k1 * lam - l1) & (1 / gam <= 2 * g.k3 * lam + c - l1)
    l2 = np.maximum(gam, 1 / gam - c)
    ratio = np.where(ok, l1 / (l1 + l2), 0.0)
    return ratio.max()


def test_epsilon_max_matches_brute_force_and_its_maximiser_is_feasible(paper):
    g = paper.gains
    lam = build_graph(paper.network).lambda_min_H
    em = epsilon_max(lam, g)
    assert em.epsilon == pytest.approx(0.83617, abs=1e-5)
    brute = _brute_epsilon_max(lam, g)
    assert brute <= em.epsilon + 1e-9 and brute >= em.epsilon - 2e-3
    # the maximiser meets C1-C4 (to rounding), and C5 for any epsilon just below the supremum
    rng = gamma_range(lam, g, em.l1, em.l2)
    assert rng.low <= em.gamma * (1 + 1e-12) and em.gamma <= rng.high * (1 + 1e-12)
    assert em.l1 - (em.l1 + em.l2) * (em.epsilon - 1e-9) > 0


@settings(max_examples=60, deadline=None)
@given(k1=st.floats(0.5, 20), k3=st.floats(0.1, 10), a=st.floats(0.05, 2), y=st.floats(0.05, 2),
       lam=st.floats(0.02, 2))
def test_epsilon_max_closed_form_against_brute_force(paper, k1, k3, a, y, lam):
    g = paper.replace({"gains.k1": k1, "gains.k3": k3, "gains.a": a, "gains.y": y}).gains
    em = epsilon_max(lam, g)
    brute = _brute_epsilon_max(lam, g, n=600)
    assert brute <= em.epsilon + 1e-9  # the closed form is never beaten by a grid point
    assert brute >= em.epsilon - 3e-2  # and the grid (1-2 % steps in Gamma) gets close to it


def _l1_upper_exact(lam, g):
    """The smaller root of (A - l)(B - l) = 1 in 640-digit decimal arithmetic (no cancellation)."""
    from decimal import Decimal, localcontext

    with localcontext() as ctx:
        ctx.prec = 640  # A, B up to 1e300: the difference of the root's terms needs all their digits
        A = 2 * Decimal(g.k1) * Decimal(lam)
        B = 2 * Decimal(g.k3) * Decimal(lam) + 2 * (Decimal(g.a) + Decimal(g.y))
        return float(((A + B) - ((A - B) ** 2 + 4).sqrt()) / 2)


@pytest.mark.parametrize("key,value", [("gains.k1", 1e17), ("gains.k1", 1e18), ("gains.k1", 1e100),
                                       ("gains.k1", 1e300), ("gains.k3", 1e18), ("gains.k3", 1e300),
                                       ("gains.a", 1e18), ("gains.y", 1e200)])
def test_huge_gains_do_not_cancel_the_feasible_range(paper, key, value):
    # issue 20 item 18: k1 = 1e18 gave l1_max = 0 and epsilon_max = 0 where 1e17 gave 0.967
    g = paper.replace({key: value}).gains
    lam = build_graph(paper.network).lambda_min_H
    assert l1_upper(lam, g) == pytest.approx(_l1_upper_exact(lam, g), rel=1e-12)
    em = epsilon_max(lam, g)
    # a larger gain only widens C1 (k1) or C2 (k3, a, y): epsilon_max never falls below the
    # paper's gains' value, and it is a ratio l1/(l1+l2) < 1 whose maximiser meets C1-C4
    # (a huge a or y makes Gamma* ~ 1/c, so the ratio rounds to 1: allowed)
    assert paper_eps(paper, lam) - 1e-12 <= em.epsilon <= 1.0
    rng = gamma_range(lam, g, em.l1, em.l2)
    assert rng.low <= em.gamma * (1 + 1e-9) + 1e-12 and em.gamma <= rng.high * (1 + 1e-9) + 1e-12


def test_epsilon_max_levels_off_as_k1_grows(paper):
    # with C1 gone (k1 -> inf) the supremum is a fixed number: 1e6 and 1e300 agree
    lam = build_graph(paper.network).lambda_min_H
    eps = [epsilon_max(lam, paper.replace({"gains.k1": k}).gains).epsilon for k in (1e6, 1e17, 1e18, 1e300)]
    assert eps == pytest.approx([eps[0]] * 4, abs=1e-9) and eps[0] > 0.8


def paper_eps(paper, lam):
    return epsilon_max(lam, paper.gains).epsilon


def test_bounds_by_hand_on_two_arms(paper):
    """Two followers on a path 1-2, leader pinned to 1, one rest interval [1, 2] of a 5 s run
    (epsilon = 0.5); every formula written out by hand."""
    x = np.array([[0.3, -0.2], [0.1, 0.4]])
    xd = np.array([[0.5, 0.1], [-0.3, 0.2]])
    sc = paper.replace({
        "network.n_agents": 2, "network.topology": "path", "network.pins": [1],
        "initial.x": x.tolist(), "initial.xd": xd.tolist(), "initial.vhat": "zeros",
        "schedule.rest_intervals": [[1.0, 2.0]], "sim.t_final": 5.0, "theory.l1": 2.0, "theory.l2": 1.0,
    })
    r = analyse(sc)
    k1, k2, k3, k4, a, y, y1, u, al = 8.0, 3.0, 3.0, 2.0, 0.5, 1.2, 1.2, 0.7, 0.3
    l1, l2, eps = 2.0, 1.0, 0.5
    Q = np.array([0.2, 0.3])
    lam = (3 - math.sqrt(5)) / 2  # eigenvalues of H = [[2, -1], [-1, 1]]
    assert r.lambda_min_H == pytest.approx(lam, rel=1e-12)
    sig = lambda z: np.sign(z) * np.abs(z) ** al  # noqa: E731
    phi1 = -k1 * ((x[0] - x[1]) + x[0]) - k2 * (sig(x[0] - x[1]) + sig(x[0]))
    phi2 = -k1 * (x[1] - x[0]) - k2 * sig(x[1] - x[0])
    s = xd - np.array([phi1, phi2])
    V = np.sum(x ** 2) + np.sum(s ** 2)
    assert r.V_initial == pytest.approx(V, rel=1e-12)
    # estimator disagreement z = H (vhat - Q) = (-Q, 0); F = I; lambda_min(U) = 2 lam
    V0 = (0.2 ** (1 + u) + 0.3 ** (1 + u)) / (1 + u)
    c1 = 0.5 * y1 * 2 * lam * (1 + u) ** (2 * u / (1 + u))
    T1 = (1 + u) * V0 ** ((1 - u) / (1 + u)) / (c1 * (1 - u) * (1 - eps))
    kbar = 2 ** ((1 + al) / 2) * min(k2, k4)
    T = T1 + 2 / (1 - al) * math.log(1 + l1 / (kbar * lam) * V ** ((1 - al) / 2)) / (l1 - (l1 + l2) * eps)
    assert r.V0_estimator == pytest.approx(V0, rel=1e-12)
    assert r.c1 == pytest.approx(c1, rel=1e-12)
    assert r.bound_T1 == pytest.approx(T1, rel=1e-12)
    assert r.theorem2_conditions_hold
    assert r.bound_T == pytest.approx(T, rel=1e-12)
    # the best bound over feasible (Gamma, l1, l2) is no worse than the scenario's
    assert r.bound_T_best <= r.bound_T * (1 + 1e-12)
    # plain Python numbers only (no numpy scalars leaking into JSON and CSV)
    assert all(type(v) in (float, int, bool, str, list, dict, type(None)) for v in r.as_dict().values())


def test_initial_lyapunov_value_matches_the_simulated_s(paper, paper_run):
    """V(0) of the theory is e'e + s's of the run's first logged step (the controller's s)."""
    tr = paper_run.trajectory
    e = tr.x[0] - tr.x0[0]
    V = float(np.sum(e ** 2) + np.sum(tr.s[0] ** 2))
    assert analyse(paper).V_initial == pytest.approx(V, rel=1e-12)


def test_metrics_carry_the_theory_and_theorem1_holds(paper, paper_run):
    m, r = paper_run.metrics, analyse(paper)
    assert m["bound_T1"] == pytest.approx(r.bound_T1, rel=1e-12)
    assert m["bound_T"] is None and m["theorem2_conditions_hold"] is False
    assert m["epsilon_max_feasible"] == pytest.approx(0.83617, abs=1e-5)
    # Theorem 1 in physics: the estimator settles (to 1e-6 rad/s) before its bound T1
    assert m["settling_time_estimator"] is not None and m["settling_time_estimator"] <= m["bound_T1"]


# -- the schedule generator --------------------------------------------------------------------

@settings(max_examples=300, deadline=None)
@given(eps=st.floats(0.01, 0.95), mu=st.floats(0.2, 3.0), frac=st.floats(0.01, 1.0),
       extra=st.floats(0.0, 40.0), seed=st.integers(0, 2 ** 32 - 1))
def test_generated_schedule_meets_its_targets(eps, mu, frac, extra, seed):
    rho = frac * (1 - eps) * mu  # every compatible rho, up to its largest (1 - eps) mu
    t_final = 2 * mu + extra
    s = generate_schedule(rest_ratio=eps, rho=rho, mu=mu, t_final=t_final, seed=seed)
    ratios = np.array(s.rest_ratios)
    comm = np.array([sm - tm for tm, sm, _ in s.cycles])
    length = np.array([e - tm for tm, _, e in s.cycles])
    # one-sided bounds hold exactly (as the Schedule measures them); targets attained to a few
    # ulps of the end points (tol on times, tol / mu on the ratio of the length-mu cycle)
    tol = 64 * math.ulp(t_final)
    assert ratios.max() <= eps and comm.min() >= rho and length.max() <= mu
    assert eps - ratios.max() <= 2 * tol / mu
    assert s.rho - rho <= tol and mu - s.mu <= tol
    assert s.rest[-1][1] <= t_final and s.rest[0][0] > 0
    assert t_final - s.rest[-1][1] <= rho + tol  # no long stretch of free communication at the end
    again = generate_schedule(rest_ratio=eps, rho=rho, mu=mu, t_final=t_final, seed=seed)
    assert again.rest == s.rest  # same seed, same schedule, bit for bit


def test_generated_schedules_differ_between_seeds_and_defaults_are_compatible():
    a = generate_schedule(rest_ratio=0.5, t_final=15.0, seed=1)
    b = generate_schedule(rest_ratio=0.5, t_final=15.0, seed=2)
    assert a.rest != b.rest
    for eps in (0.1, 0.5, 0.9, 0.95):  # defaults: mu = 2 s, rho = min(0.1, 1 - eps) mu
        s = generate_schedule(rest_ratio=eps, t_final=15.0, seed=0)
        assert s.rest_ratio_max == pytest.approx(eps, rel=1e-12)
        assert s.mu == pytest.approx(2.0, rel=1e-12) and s.rho == pytest.approx(min(0.1, 1 - eps) * 2, rel=1e-12)
    assert generate_schedule(rest_ratio=0.0, t_final=15.0, seed=0).rest == ()


@pytest.mark.parametrize("kw, words", [
    (dict(rest_ratio=0.9, rho=0.5, mu=2.0, t_final=15.0), "needs a cycle of at least"),
    (dict(rest_ratio=0.5, rho=0.5, mu=2.0, t_final=2.0), "too short"),
    (dict(rest_ratio=0.5, rho=2.0, mu=1.0, t_final=15.0), "must be shorter"),
    (dict(rest_ratio=1.0, t_final=15.0), r"in \[0, 1\)"),
    (dict(rest_ratio=0.0, rho=0.2, t_final=15.0), "continuous communication"),
])
def test_incompatible_targets_are_one_line_errors(kw, words):
    with pytest.raises(ScheduleError, match=words):
        generate_schedule(seed=0, **kw)


def test_scenario_uses_the_generated_schedule(paper):
    from fts_mj.network.build import build_schedule

    sc = paper.replace({"schedule.rest_ratio": 0.4, "schedule.mu": 1.5, "sim.seed": 7})
    s = build_schedule(sc.schedule, t_final=sc.sim.t_final, seed=sc.sim.seed, dt=sc.sim.dt)
    assert s.rest_ratio_max == pytest.approx(0.4, rel=1e-12) and s.mu == pytest.approx(1.5, rel=1e-12)
    assert s.rest == generate_schedule(rest_ratio=0.4, mu=1.5, t_final=15.0, seed=7, dt=1e-3).rest
    assert s.rest != schedule_from_intervals(paper.schedule.rest_intervals, 15.0).rest


def test_theory_command_table_and_json(capsys):
    import json

    from fts_mj.cli import main

    assert main(["theory", "--json", "--set", "network.topology=path"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["lambda_min_H"] == pytest.approx(0.12061, abs=1e-5) and out["conditions_c1_c4_hold"] is False
    assert main(["theory"]) == 0
    table = capsys.readouterr().out
    assert "[0.4135, 0.8823]" in table and "0.83617" in table and "66.95 s" in table
