"""The paper's theory as numbers: Lemma 2.2, Theorems 1 and 2, the bounds T1 and T (26).

Everything here is evaluated from a scenario (gains, graph, schedule, initial state); nothing
is simulated. The readings of garbled passages (docs/paper.md) are listed in ``READINGS`` and
returned with every report:

* Theorem 2's constant is one number ``Γ`` (printed both as a script I and as Γ):
  (C1) Γ − 2 k1 λ ≤ −l1, (C2) 1/Γ − 2 k3 λ − 2(a+y) ≤ −l1, (C3) 1/Γ − 2(a+y) ≤ l2,
  (C4) Γ ≤ l2, (C5) l1 − (l1 + l2) ε > 0, with λ = λmin(H) and Γ, l1, l2 > 0.
* ε of a finite schedule is its largest cycle rest ratio (``Schedule.rest_ratio_max``).
* Theorem 1: T1 ≤ (1+u) V0(0)^((1−u)/(1+u)) / (c1 (1−u)(1−ε)),
  c1 = ½ y1 λmin(U_B) ((1+u)/f_max)^(2u/(1+u)) (the printed c1 has a spurious minus sign).
  F, U are Lemma 2.2's matrices of H_B, the matrix of the estimator's graph. V0 (21) is
  evaluated on the estimator's disagreement z = (H_B ⊗ I)(v̂ − 1 ⊗ ẋ0), the variable whose
  dynamics (20) the proof differentiates (``v0_variable="disagreement"``); the literal
  alternative, V0 on the estimation error v̂ − ẋ0 itself, is ``v0_variable="error"``.
* (26): T ≤ T1 + (2/(1−α)) ln(1 + l1/(k̄ λ) V(0)^((1−α)/2)) / (l1 − (l1+l2) ε), with
  k̄ = 2^((1+α)/2) min(k2, k4) and the ratio inside the log the right way up (Lemma 2.6's
  v1/v2 = l1/(k̄ λ), as in (31) and the standard result; (15) prints it upside down).
  V(0) = eᵀe + sᵀs at t = 0 over all agents and joints: e = x(0) − x0(0),
  s = ẋ(0) − v̂(0) − φ(0) with φ(0) from (16) with the exact sig (the paper's s; a run's
  boundary layer does not change the theory), the network communicating at t = 0.
  The bound exists only when C1–C5 hold; otherwise it is None.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

READINGS = {
    "gamma": "Theorem 2's script I and Gamma are one constant Gamma > 0 (Lemma 2.1)",
    "epsilon": "epsilon of a finite schedule = its largest cycle rest ratio",
    "c1": "c1 = 1/2 y1 lambda_min(U_B) ((1+u)/f_max)^(2u/(1+u)) without the printed minus sign",
    "T1": "T1 = (1+u) V0(0)^((1-u)/(1+u)) / (c1 (1-u) (1-epsilon)); F, U of H_B",
    "V0": "V0(0) = sum_i f_i/(1+u) sum_l |z_il|^(1+u); z = (H_B x I)(vhat(0) - xd0) (disagreement) "
          "or z = vhat(0) - xd0 (error), see v0_variable",
    "T": "(26) with ln(1 + l1/(kbar lambda_min(H)) V(0)^((1-alpha)/2)), the ratio of (15) the right way up",
    "V(0)": "V(0) = e'e + s's at t = 0, s = xd - vhat - phi with phi of (16), exact sig, communicating",
}


# -- Lemma 2.2 ------------------------------------------------------------------------------

def lemma22(H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """F = diag(c_i / d_i) with c = H⁻¹1, d = H⁻ᵀ1, and U = F H + Hᵀ F. (For an undirected
    graph H is symmetric, so c = d and F = I, U = 2H.)"""
    H = np.asarray(H, dtype=float)
    ones = np.ones(H.shape[0])
    c = np.linalg.solve(H, ones)
    d = np.linalg.solve(H.T, ones)
    F = np.diag(c / d)
    return F, F @ H + H.T @ F


# -- Theorem 2's conditions -------------------------------------------------------------------

@dataclass(frozen=True)
class GammaRange:
    """The constants Γ for which C1–C4 hold: the closed interval [low, high] (empty when
    ``low > high``). Each condition's own bound on Γ is kept for the report."""

    c1_high: float  # C1: Γ ≤ 2 k1 λ − l1
    c2_low: float  # C2: Γ ≥ 1/(2 k3 λ + 2(a+y) − l1)  (inf when that is ≤ 0)
    c3_low: float  # C3: Γ ≥ 1/(l2 + 2(a+y))
    c4_high: float  # C4: Γ ≤ l2

    @property
    def low(self) -> float:
        """Γ's lower bound: the larger of C2's and C3's."""
        return max(self.c2_low, self.c3_low)

    @property
    def high(self) -> float:
        """Γ's upper bound: the smaller of C1's and C4's."""
        return min(self.c1_high, self.c4_high)

    @property
    def feasible(self) -> bool:
        """Some Γ > 0 meets C1–C4: high > 0 and low ≤ high."""
        return self.high > 0 and self.low <= self.high


def gamma_range(lam: float, gains, l1: float, l2: float) -> GammaRange:
    """C1–C4's bounds on Γ for λ = λmin(H) ``lam``, the gains and l1, l2."""
    c = 2.0 * (gains.a + gains.y)
    b = 2.0 * gains.k3 * lam + c - l1
    return GammaRange(c1_high=2.0 * gains.k1 * lam - l1, c2_low=1.0 / b if b > 0 else math.inf,
                      c3_low=1.0 / (l2 + c), c4_high=l2)


@dataclass(frozen=True)
class EpsilonMax:
    """What :func:`epsilon_max` returns: the sup of the rest ratios ε Theorem 2 certifies, and its (l1, l2, Γ)."""

    epsilon: float  # sup of l1/(l1+l2) over every (Γ, l1, l2) meeting C1–C4 (0 when none)
    l1: float | None  # the maximiser (None when no (Γ, l1, l2) is feasible)
    l2: float | None
    gamma: float | None


def _gamma_star(c: float) -> float:
    """Γ* = (√(c²+4) − c)/2, the Γ where Γ = 1/Γ − c, written as 2/(c + √(c²+4)) so that a
    large c (huge gains a, y) does not cancel it to 0."""
    return 2.0 / (c + math.hypot(c, 2.0))  # hypot: c² does not overflow for c above 1e154


def _recip(x: float) -> float:
    """1/x, infinite at x = 0 (IEEE's answer; Python raises): at the extreme gains where
    B − l1 or Γ* rounds to 0, the bounds are infinite, not an error."""
    return 1.0 / x if x != 0.0 else math.copysign(math.inf, x)


def _l2_min(l1: float, A: float, B: float, c: float) -> tuple[float, float]:
    """The smallest l2 that C1–C4 admit for this l1, and the Γ attaining it."""
    g_star = _gamma_star(c)
    lo, hi = _recip(B - l1) if B > l1 else math.inf, A - l1
    # at l1 = l1_max the interval is the one point A − l1 = 1/(B − l1); when A >> B (or
    # B >> A) one of the two differences rounds to 0 there, and the other one is Γ
    gam = lo if hi <= 0 else min(max(g_star, lo), hi)
    # 1/Γ − c = Γ* + (Γ* − Γ)/(Γ Γ*), since 1/Γ* − c = Γ* exactly: the literal 1/Γ − c
    # cancels for a large c (Γ ≈ 1/c) and can return ~c·1e-16 instead of ~1/c
    # (at gains so extreme that Γ or Γ* rounds to 0 or Γ to inf, the literal form's IEEE limit)
    finite = 0.0 < gam < math.inf and g_star > 0.0
    g = g_star + (g_star - gam) / gam / g_star if finite else _recip(gam) - c
    return max(gam, g), gam


def l1_upper(lam: float, gains) -> float:
    """The largest l1 for which some Γ meets C1 and C2 (≤ 0: none does): the smaller root of
    (A − l1)(B − l1) = 1, ((A+B) − √((A−B)²+4))/2.

    Written as (AB − 1)/L with L the larger root (no cancellation when A or B is huge), on A
    and B scaled by max(A, B, 2) and with hypot (no overflow of (A−B)² or AB for gains up to
    the largest float); an infinite A or B gives the other (the root's limit)."""
    A, B = 2.0 * gains.k1 * lam, 2.0 * gains.k3 * lam + 2.0 * (gains.a + gains.y)
    if not (math.isfinite(A) and math.isfinite(B)):
        return min(A, B)
    m = max(abs(A), abs(B), 2.0)
    a, b = A / m, B / m
    big = (a + b + math.hypot(a - b, 2.0 / m)) / 2.0  # the larger root / m, >= 1/m > 0
    return a * (b / big) * m - (1.0 / big) / m


def epsilon_max(lam: float, gains) -> EpsilonMax:
    """The largest rest ratio Theorem 2 can certify for these gains and this graph.

    Maximise l1/(l1+l2) over Γ, l1, l2 > 0 subject to C1–C4. With A = 2 k1 λ,
    B = 2 k3 λ + c, c = 2(a+y), C1 and C2 read 1/(B − l1) ≤ Γ ≤ A − l1, and C3, C4 read
    l2 ≥ g(Γ) = max(Γ, 1/Γ − c). For fixed l1 the ratio grows as l2 shrinks, so l2 = the
    minimum of g over the Γ interval: g falls then rises, with its minimum at
    Γ* = (√(c²+4) − c)/2, so l2(l1) = g(clip(Γ*, 1/(B−l1), A−l1)). The Γ interval is
    non-empty iff (A − l1)(B − l1) ≥ 1, i.e. 0 < l1 ≤ l1_max = ((A+B) − √((A−B)²+4))/2
    (none when A B ≤ 1). On (0, l1_max] the clip has three regimes, each smooth:

      1. Γ* inside: l2 = Γ*, ratio l1/(l1+Γ*) increasing;
      2. clipped at 1/(B−l1): ratio p/(p+1) with p = l1 (B − l1), stationary at l1 = B/2;
      3. clipped at A−l1: l2 = 1/(A−l1) − c, stationary where c w² − 2w + A = 0, w = A − l1.

    The supremum is therefore the largest ratio over the candidates {l1_max, the regime
    boundaries B − 1/Γ*, A − Γ*, B/2, A − w±} that lie in (0, l1_max]: a closed form, no
    iterative solver. (C5 then holds for every ε < this value; the supremum itself is not
    admitted because C5 is strict.)"""
    A = 2.0 * gains.k1 * lam
    c = 2.0 * (gains.a + gains.y)
    B = 2.0 * gains.k3 * lam + c
    l1_max = l1_upper(lam, gains)
    if not l1_max > 0:
        return EpsilonMax(0.0, None, None, None)
    g_star = _gamma_star(c)
    # B − 1/Γ* written as 2 k3 λ − Γ* (1/Γ* = c + Γ*): the literal difference cancels for a
    # large c; and A − w₋ with w₋ = (1 − r)/c = A/(1 + r) as A r/(1 + r), which does not
    # cancel when c A is small
    cands = [l1_max, 2.0 * gains.k3 * lam - g_star, A - g_star, B / 2.0]
    if c * A <= 1.0:
        r = math.sqrt(1.0 - c * A)
        cands += [A - (1.0 + r) / c, A * r / (1.0 + r)]
    best = EpsilonMax(0.0, None, None, None)
    for l1 in cands:
        if not 0.0 < l1 <= l1_max:
            continue
        l2, gam = _l2_min(l1, A, B, c)
        ratio = l1 / (l1 + l2)
        if ratio > best.epsilon:
            best = EpsilonMax(ratio, l1, l2, gam)
    return best


# -- initial Lyapunov values -------------------------------------------------------------------

def estimator_v0(HB: np.ndarray, F: np.ndarray, vhat0: np.ndarray, xd0: np.ndarray, u: float,
                 variable: str = "disagreement") -> float:
    """V0(0) of (21): Σ_i f_i/(1+u) Σ_l |z_il|^(1+u). ``vhat0`` (N, 2), ``xd0`` (2,)."""
    err = np.asarray(vhat0, dtype=float) - np.asarray(xd0, dtype=float)[None, :]
    if variable == "disagreement":
        z = HB @ err
    elif variable == "error":
        z = err
    else:
        raise ValueError(f"v0_variable must be 'disagreement' or 'error', got {variable!r}")
    return float(np.sum(np.diag(F)[:, None] / (1.0 + u) * np.abs(z) ** (1.0 + u)))


def lyapunov_v0(law, graph, x: np.ndarray, xd: np.ndarray, vhat: np.ndarray, x0: np.ndarray,
                xd0: np.ndarray) -> float:
    """V(0) = eᵀe + sᵀs of (28) at t = 0 (see the module docstring), for states (N, 2).

    s = ẋ − v̂ − φ comes from the per-agent reference law with every link delivering and the
    exact sig (the theory's φ of (16)); ``law`` is a :class:`fts_mj.control.params.LawParams`."""
    from fts_mj.control.runtime import paper_reference
    from fts_mj.errors import LawError
    from fts_mj.network.gate import OPEN

    exact = law._replace(sig_delta=0.0)
    team = paper_reference(exact, graph, graph, OPEN, np.asarray(vhat, dtype=float))
    n, dof = np.shape(x)
    # one tick (M = I, h = 0: s of (18) does not depend on them); s is exchange 1's, computed
    # for every agent before any torque, so a torque that overflows (extreme gains) leaves it
    try:
        team.torque_at(0.0, np.asarray(x, float), np.asarray(xd, float), np.tile(np.eye(dof), (n, 1, 1)),
                       np.zeros((n, dof)), np.asarray(x0, float), np.asarray(xd0, float))
    except LawError:
        pass
    s = team.s
    e = x - x0[None, :]
    return float(np.sum(e * e) + np.sum(s * s))


# -- the bounds ----------------------------------------------------------------------------------

def bound_t1(*, v0: float, c1: float, u: float, eps: float) -> float | None:
    """Theorem 1's bound T1 [s] on the estimator's settling time; None when ε ≥ 1."""
    if not eps < 1.0:
        return None
    return (1.0 + u) * v0 ** ((1.0 - u) / (1.0 + u)) / (c1 * (1.0 - u) * (1.0 - eps))


def bound_t(*, t1: float | None, V0: float, l1: float, l2: float, k_bar: float, lam: float,
            alpha: float, eps: float) -> float | None:
    """(26); None when the denominator l1 − (l1 + l2) ε is not positive or T1 is None."""
    margin = l1 - (l1 + l2) * eps
    if t1 is None or not margin > 0:
        return None
    return t1 + (2.0 / (1.0 - alpha)) * math.log1p(l1 / (k_bar * lam) * V0 ** ((1.0 - alpha) / 2.0)) / margin


def best_bound_t(*, t1: float | None, V0: float, lam: float, gains, eps: float,
                 grid: int = 4001) -> tuple[float | None, float | None, float | None]:
    """The smallest (26) over every feasible (Γ, l1, l2) for this ε: (T, l1, l2).

    For fixed l1 the bound falls as l2 falls, so l2 = the smallest feasible l2(l1) (see
    :func:`epsilon_max`); the remaining 1-D minimum over l1 ∈ (0, l1_max] is found on a
    uniform grid and refined by golden-section search in the bracketing cells."""
    if t1 is None:
        return None, None, None
    A = 2.0 * gains.k1 * lam
    c = 2.0 * (gains.a + gains.y)
    B = 2.0 * gains.k3 * lam + c
    l1_max = l1_upper(lam, gains)
    if not l1_max > 0:
        return None, None, None
    k_bar = k_bar_of(gains)

    def T(l1: float) -> float:
        l2, _ = _l2_min(l1, A, B, c)
        value = bound_t(t1=t1, V0=V0, l1=l1, l2=l2, k_bar=k_bar, lam=lam, alpha=gains.alpha, eps=eps)
        return math.inf if value is None else value

    xs = np.linspace(0.0, l1_max, grid)[1:]
    vals = np.array([T(v) for v in xs])
    k = int(np.argmin(vals))
    if not math.isfinite(vals[k]):
        return None, None, None
    lo, hi = xs[max(k - 1, 0)], xs[min(k + 1, len(xs) - 1)]
    phi = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(80):
        m1, m2 = hi - phi * (hi - lo), lo + phi * (hi - lo)
        if T(m1) <= T(m2):
            hi = m2
        else:
            lo = m1
    l1 = float((lo + hi) / 2.0)
    if T(l1) > vals[k]:
        l1 = float(xs[k])
    return float(T(l1)), l1, float(_l2_min(l1, A, B, c)[0])


def k_bar_of(gains) -> float:
    """k̄ = 2^((1+α)/2) min(k2, k4) of (26)."""
    return 2.0 ** ((1.0 + gains.alpha) / 2.0) * min(gains.k2, gains.k4)


# -- the report of a scenario -------------------------------------------------------------------

@dataclass(frozen=True)
class TheoryReport:
    """The theory of one scenario (:func:`analyse`): λmin, F, U, C1–C5, ε figures, V0(0), V(0), bounds [s]."""

    lambda_min_H: float
    lambda_min_H_B: float
    F: list[float]  # Lemma 2.2's diagonal for H
    U: list[list[float]]
    lambda_min_U: float
    F_B: list[float]  # the same for H_B (what Theorem 1 uses)
    lambda_min_U_B: float
    l1: float
    l2: float
    epsilon: float  # the schedule's largest cycle rest ratio
    epsilon_tolerable: float  # l1 / (l1 + l2): C5 holds for epsilon below it
    gamma_c1_high: float
    gamma_c2_low: float
    gamma_c3_low: float
    gamma_c4_high: float
    gamma_low: float
    gamma_high: float
    conditions_c1_c4_hold: bool  # some Γ meets C1-C4 with these l1, l2
    condition_c5_margin: float  # l1 - (l1 + l2) epsilon
    theorem2_conditions_hold: bool
    epsilon_max_feasible: float
    epsilon_max_l1: float | None
    epsilon_max_l2: float | None
    epsilon_max_gamma: float | None
    v0_variable: str
    V0_estimator: float  # V0(0) of (21)
    c1: float
    k_bar: float
    V_initial: float  # V(0) of (28)
    bound_T1: float | None
    bound_T: float | None  # (26) with the scenario's l1, l2; None when C1-C5 fail
    bound_T_best: float | None  # the smallest (26) over every feasible (Γ, l1, l2)
    bound_T_best_l1: float | None
    bound_T_best_l2: float | None

    def as_dict(self) -> dict:
        """The report as a JSON-ready dict with ``READINGS``; non-finite floats become None."""
        out = asdict(self)
        out["readings"] = dict(READINGS)
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}


def analyse(scenario, *, graph=None, estimator_graph=None, schedule=None, initial=None,
            v0_variable: str = "disagreement") -> TheoryReport:
    """The theory of a scenario. Pieces already built for a run (``Setup``'s graph, G_B,
    schedule, and ``initial = (x, xd, vhat)``) may be passed in; otherwise they are built by
    :mod:`fts_mj.network.build`, as the run builds them (no MuJoCo scene is compiled)."""
    from fts_mj.control.params import LawParams
    from fts_mj.network.build import build_graphs, run_schedule

    if graph is None or estimator_graph is None:
        g_built, gb_built = build_graphs(scenario.network, seed=scenario.sim.seed)
        graph = g_built if graph is None else graph
        estimator_graph = gb_built if estimator_graph is None else estimator_graph
    if schedule is None:
        schedule = run_schedule(scenario)
    if initial is None:
        from fts_mj.simulation import initial_state

        # joints per arm as the leader lists them (the run refuses a leader whose dimension is
        # not the arm's), so that "random" states are drawn as the run draws them without
        # compiling the scene
        lead = scenario.leader
        initial = initial_state(scenario, len(lead.position if lead.kind == "ramp" else lead.offset))
    x, xd, vhat = (np.asarray(a, dtype=float) for a in initial)
    # the report is a function of these values alone (what _analyse reads): both graphs' links
    # and pins (H, and the reference law's links in V(0)), the schedule's largest rest ratio ε
    # (whatever made it: global or per-link schedules, rest ratio, seed), gains, l1, l2, the
    # law's constants, the initial state, the leader and the V0 variable. Keyed by value, a
    # sweep's runs that differ only in what the theory does not read (the seed of the sensors'
    # noise, the loss, a schedule with the same ε...) share one report
    from dataclasses import astuple

    def arrays(*a):
        return tuple((v.dtype.str, v.shape, v.tobytes()) for v in map(np.asarray, a))

    key = (arrays(graph.adjacency, graph.pins, estimator_graph.adjacency, estimator_graph.pins, x, xd, vhat),
           float(schedule.rest_ratio_max), astuple(scenario.gains), scenario.theory.l1, scenario.theory.l2,
           repr(scenario.leader), v0_variable, tuple(LawParams.from_scenario(scenario)))
    if key in _REPORTS:
        return _REPORTS[key]
    report = _analyse(scenario, graph, estimator_graph, schedule, x, xd, vhat, v0_variable)
    _REPORTS[key] = report
    while len(_REPORTS) > 64:
        del _REPORTS[next(iter(_REPORTS))]
    return report


_REPORTS: dict = {}  # analyse's reports by their inputs (a sweep's worker builds each one once)


def _analyse(scenario, graph, estimator_graph, schedule, x, xd, vhat, v0_variable) -> TheoryReport:
    from fts_mj.control.params import LawParams

    g = scenario.gains
    l1, l2 = scenario.theory.l1, scenario.theory.l2
    lam, lam_b = graph.lambda_min_H, estimator_graph.lambda_min_H
    eps = schedule.rest_ratio_max

    F, U = lemma22(graph.H)
    FB, UB = lemma22(estimator_graph.H)
    lam_ub = float(np.linalg.eigvalsh((UB + UB.T) / 2.0)[0])
    rng_ = gamma_range(lam, g, l1, l2)
    margin = l1 - (l1 + l2) * eps
    holds = rng_.feasible and margin > 0
    em = epsilon_max(lam, g)

    from fts_mj.simulation import Leader

    lead = Leader(scenario, x.shape[1])  # the leader at t = 0 (a sine leader is outside the theory)
    lead.at(0.0)
    xd0, x00 = lead.xd0.copy(), lead.x0.copy()
    v0 = estimator_v0(estimator_graph.H, FB, vhat, xd0, g.u, v0_variable)
    f_max = float(np.max(np.diag(FB)))
    c1 = 0.5 * g.y1 * lam_ub * ((1.0 + g.u) / f_max) ** (2.0 * g.u / (1.0 + g.u))
    t1 = bound_t1(v0=v0, c1=c1, u=g.u, eps=eps)
    V = lyapunov_v0(LawParams.from_scenario(scenario), graph, x, xd, vhat, x00, xd0)
    kb = k_bar_of(g)
    t = bound_t(t1=t1, V0=V, l1=l1, l2=l2, k_bar=kb, lam=lam, alpha=g.alpha, eps=eps) if holds else None
    tb, tb_l1, tb_l2 = best_bound_t(t1=t1, V0=V, lam=lam, gains=g, eps=eps)
    return TheoryReport(
        lambda_min_H=lam, lambda_min_H_B=lam_b, F=np.diag(F).tolist(), U=U.tolist(),
        lambda_min_U=float(np.linalg.eigvalsh((U + U.T) / 2.0)[0]), F_B=np.diag(FB).tolist(),
        lambda_min_U_B=lam_ub, l1=l1, l2=l2, epsilon=eps, epsilon_tolerable=l1 / (l1 + l2),
        gamma_c1_high=rng_.c1_high, gamma_c2_low=rng_.c2_low, gamma_c3_low=rng_.c3_low,
        gamma_c4_high=rng_.c4_high, gamma_low=rng_.low, gamma_high=rng_.high,
        conditions_c1_c4_hold=rng_.feasible, condition_c5_margin=margin, theorem2_conditions_hold=holds,
        epsilon_max_feasible=em.epsilon, epsilon_max_l1=em.l1, epsilon_max_l2=em.l2, epsilon_max_gamma=em.gamma,
        v0_variable=v0_variable, V0_estimator=v0, c1=c1, k_bar=kb, V_initial=V, bound_T1=t1, bound_T=t,
        bound_T_best=tb, bound_T_best_l1=tb_l1, bound_T_best_l2=tb_l2)
