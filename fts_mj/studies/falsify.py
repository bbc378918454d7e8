"""Falsification: search a declared space of scenarios for the run that minimises a
requirement's robustness (:mod:`fts_mj.stl`), as S-TaLiRo, Breach and Psi-TaLiRo do.

A *space* maps a point z of the unit cube [0, 1]^d to scenario overrides; every point is a
legal scenario (feasible by construction), so no evaluation is wasted:

- ``rest``: rest schedules of the paper's class. K cycles (``cycles``), each a length L_k in
  [rho + 1 step, mu] and a rest r_k in [1 step, min(eps L_k, L_k - rho)], whole steps of
  ``sim.dt``, repeated in turn until the end of the run. Every cycle then has rest ratio <= eps,
  communication >= rho and length <= mu, and K = 1 spans the periodic schedules. (Drawing the
  length rather than the communication c_k puts the rest ratio eps within reach of every length;
  with c_k uniform in [rho, mu] only c_k <= (1 - eps) mu can reach it, a ninth of the range at
  eps = 0.8.)
- ``loss``: outage windows of single links (``[links.rest_intervals]``): ``count`` windows, each
  on a link of G chosen by z, at a time chosen by z, of a length such that the lost fraction of
  link-time stays within ``rate``.
- ``delay``: a constant delivery delay (``links.delay_min``) in a range, whole steps.
- ``initial``, ``payload``, ``leader``: initial angles, the payload [kg] of each arm, the leader's
  velocity per joint, each uniform in a range.

Two optimisers at the same budget and seed: uniform random search (the baseline every
falsification paper reports) and CMA-ES (the ``cma`` package), bounded to the cube. Points are
evaluated as runs of :mod:`fts_mj.studies.sweep` (process pool or Dask); each finished run is a
record on disk keyed by its scenario, and both optimisers are deterministic given the seed and
the values they are told, so a killed search run again recomputes nothing it had finished and
ends at the same result.

A run that diverged counts as a violation worse than any finite robustness (:data:`DIVERGED`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fts_mj.errors import ScenarioError

DIVERGED = -1e9  # robustness given to a run that diverged or failed: below any real margin
OPTIMISERS = ("random", "cma")
_STREAM = 0xFA151F  # word of the random search's Philox key: its own stream of the seed
_GRID_TOL = 1e-9  # relative, as in fts_mj.network.generator: 200.00000000000003 steps is 200


# -- spaces ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RestSpace:
    """Rest schedules with max rest ratio <= ``eps``, communication >= ``rho`` [s], cycle <= ``mu`` [s],
    on the grid of ``dt`` [s] over [0, ``t_final``] [s]: ``cycles`` cycles repeated in turn."""

    eps: float
    rho: float
    mu: float
    dt: float
    t_final: float
    cycles: int = 2
    name: str = "rest"

    def __post_init__(self):
        if not (0 < self.eps < 1):
            raise ScenarioError(f"--eps must lie in (0, 1) (a rest ratio), got {self.eps!r}")
        if self.cycles < 1:
            raise ScenarioError(f"--cycles must be >= 1, got {self.cycles}")
        if not (0 < self.rho < self.mu):
            raise ScenarioError(f"--rho ({self.rho!r} s) must be > 0 and shorter than --mu ({self.mu!r} s)")
        lo, hi = self.length_range
        if lo > hi:
            raise ScenarioError(
                f"no cycle fits: with --rho {self.rho:g} s, --mu {self.mu:g} s and --eps {self.eps:g} on the grid of "
                f"sim.dt = {self.dt:g} s no cycle can rest one step; raise --mu or --eps")

    @property
    def dim(self) -> int:
        """Coordinates of a point: (communication, rest) per cycle."""
        return 2 * self.cycles

    @property
    def steps(self) -> tuple[int, int, int]:
        """(run, rho, mu) in whole steps: communication >= rho steps, cycle <= mu steps."""
        n = round(self.t_final / self.dt)
        return n, max(1, math.ceil(self.rho / self.dt * (1 - _GRID_TOL))), math.floor(self.mu / self.dt * (1 + _GRID_TOL))

    def max_rest(self, length: int) -> int:
        """The longest rest [steps] of a cycle of ``length`` steps: ratio <= eps, communication >= rho."""
        _, rho_k, _ = self.steps
        return min(math.floor(self.eps * length * (1 + _GRID_TOL)), length - rho_k)

    @property
    def length_range(self) -> tuple[int, int]:
        """Cycle lengths [steps] that can rest at least one step: (shortest, min(mu, the run)).
        A first cycle longer than the run would rest after its end, a sample with no rest at all
        (hypothesis found one: mu = 3.3 s on a 3 s run)."""
        n, rho_k, mu_k = self.steps
        lo = rho_k + 1
        while lo <= mu_k and self.max_rest(lo) < 1:
            lo += 1
        return lo, max(lo, min(mu_k, n))

    def cycle_steps(self, z) -> list[tuple[int, int]]:
        """(communication, rest) [steps] of each of the K cycles of the point ``z`` (dim,) in [0, 1]:
        per cycle, its length L in [shortest, mu] and its rest in [1, max_rest(L)]; so z = (., 1) is a
        cycle at the largest ratio its length allows (eps once L >= rho / (1 - eps))."""
        lo, hi = self.length_range
        out = []
        for k in range(self.cycles):
            u, v = (min(max(float(q), 0.0), 1.0) for q in z[2 * k: 2 * k + 2])
            length = min(hi, lo + int(u * (hi - lo + 1)))
            rmax = self.max_rest(length)
            r = min(rmax, 1 + int(v * rmax))
            out.append((length - r, r))
        return out

    def intervals(self, z) -> list[list[float]]:
        """The rest intervals [s] of ``z``: the K cycles in turn from t = 0 until the run ends (a
        rest reaching past the end is cut there; one the end leaves shorter than a step is dropped)."""
        n, _, _ = self.steps
        cyc = self.cycle_steps(z)
        rest, k, j = [], 0, 0
        while True:
            c, r = cyc[j % len(cyc)]
            s, e = k + c, min(k + c + r, n)
            if e - s < 1:
                break
            rest.append([s * self.dt, self.t_final if e == n else e * self.dt])
            if e == n:
                break
            k, j = e, j + 1
        return rest

    def overrides(self, z) -> dict:
        """Scenario overrides of ``z``: explicit rest intervals (no generated schedule)."""
        return {"schedule.rest_intervals": self.intervals(z), "schedule.rest_ratio": "off"}

    def describe(self) -> dict:
        """The space as JSON-ready fields."""
        return {"space": self.name, "eps": self.eps, "rho": self.rho, "mu": self.mu, "cycles": self.cycles,
                "dt": self.dt, "t_final": self.t_final}


@dataclass(frozen=True)
class LossSpace:
    """Outage windows of single links: ``count`` windows over the ``links`` ("i-j" keys of G, 0
    the leader), their total length at most ``rate`` of the link-time ``len(links) * t_final`` [s]."""

    links: tuple[str, ...]
    count: int
    rate: float
    dt: float
    t_final: float
    name: str = "loss"

    def __post_init__(self):
        if self.count < 1:
            raise ScenarioError(f"--loss-count must be >= 1, got {self.count}")
        if not (0 < self.rate < 1):
            raise ScenarioError(f"--loss-rate must lie in (0, 1) (the lost share of link-time), got {self.rate!r}")

    @property
    def dim(self) -> int:
        """Coordinates: (link, start, length) per window."""
        return 3 * self.count

    def windows(self, z) -> dict[str, list[list[float]]]:
        """Per link, its merged outage windows [s] (whole steps; sorted, disjoint, separated by a step)."""
        n = round(self.t_final / self.dt)
        # each window gets at most its share of the budget, so the total never exceeds it
        budget = int(math.floor(self.rate * len(self.links) * n / self.count))
        per: dict[str, list[list[int]]] = {}
        for k in range(self.count):
            a, b, c = (min(max(float(q), 0.0), 1.0) for q in z[3 * k: 3 * k + 3])
            link = self.links[min(len(self.links) - 1, int(a * len(self.links)))]
            length = max(1, min(budget, n - 1, 1 + int(c * budget)))
            start = 1 + min(n - 1 - length, int(b * (n - length)))
            per.setdefault(link, []).append([start, start + length])
        out = {}
        for link, wins in per.items():
            wins.sort()
            merged = [wins[0]]
            for s, e in wins[1:]:
                if s <= merged[-1][1]:  # overlapping or touching: one window (lost time only shrinks)
                    merged[-1][1] = max(merged[-1][1], e)
                else:
                    merged.append([s, e])
            out[link] = [[s * self.dt, self.t_final if e >= n else e * self.dt] for s, e in merged]
        return out

    def overrides(self, z) -> dict:
        """Scenario overrides of ``z``: the links' own rest intervals."""
        return {"links.rest_intervals": self.windows(z)}

    def describe(self) -> dict:
        """The space as JSON-ready fields."""
        return {"space": self.name, "links": list(self.links), "count": self.count, "rate": self.rate}


@dataclass(frozen=True)
class BoxSpace:
    """One scenario key, every entry of it uniform in [low, high] (``shape``: the key's nesting, e.g.
    (N, dof) for initial.x; ``steps`` [s]: round to whole steps of it, e.g. a delay)."""

    name: str
    key: str
    low: float
    high: float
    shape: tuple[int, ...]
    steps: float | None = None
    extra: tuple = ()  # fixed overrides, e.g. links.delay = "constant"

    def __post_init__(self):
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low <= self.high):
            raise ScenarioError(f"--{self.name} range {self.low!r}:{self.high!r} must be finite with low <= high")

    @property
    def dim(self) -> int:
        """One coordinate per entry."""
        return int(np.prod(self.shape))

    def overrides(self, z) -> dict:
        """Scenario overrides of ``z``."""
        v = self.low + np.clip(np.asarray(z, dtype=float), 0.0, 1.0) * (self.high - self.low)
        if self.steps:
            v = np.round(v / self.steps) * self.steps
        vals = [float(f"{x:.12g}") for x in v]
        value = vals[0] if self.shape == () or self.shape == (1,) else np.array(vals).reshape(self.shape).tolist()
        return {self.key: value, **dict(self.extra)}

    def describe(self) -> dict:
        """The space as JSON-ready fields."""
        return {"space": self.name, "key": self.key, "low": self.low, "high": self.high, "shape": list(self.shape)}


@dataclass(frozen=True)
class Product:
    """Several spaces searched at once: z is their coordinates one after another."""

    parts: tuple

    @property
    def dim(self) -> int:
        """Coordinates of all parts."""
        return sum(p.dim for p in self.parts)

    def overrides(self, z) -> dict:
        """The parts' overrides, merged."""
        out, k = {}, 0
        for p in self.parts:
            out.update(p.overrides(z[k:k + p.dim]))
            k += p.dim
        return out

    def describe(self) -> list[dict]:
        """Each part's description."""
        return [p.describe() for p in self.parts]


SPACES = ("rest", "loss", "delay", "initial", "payload", "leader")


def parse_range(text: str, what: str) -> tuple[float, float]:
    """``"a:b"`` as (a, b), finite, a <= b."""
    try:
        a, b = (float(v) for v in str(text).split(":"))
    except ValueError:
        raise ScenarioError(f"--{what} expects low:high (e.g. 0:2.5), got {text!r}") from None
    if not (math.isfinite(a) and math.isfinite(b) and a <= b):
        raise ScenarioError(f"--{what} {text!r}: low and high must be finite, low <= high")
    return a, b


def build_space(base, names, *, eps=None, rho=None, mu=None, cycles=2, loss_count=4, loss_rate=0.1,
                delay="0:0.1", initial="0:2.5", payload="0:2", leader="0.1:0.5") -> Product:
    """The search space ``names`` (any of :data:`SPACES`) over the scenario ``base``; the options
    are those of ``fts-mj falsify`` (ranges as "low:high")."""
    from fts_mj.network.generator import default_targets
    from fts_mj.network.build import build_graphs

    names = list(dict.fromkeys(names))
    if not names:
        raise ScenarioError(f"--space: name one or more of {', '.join(SPACES)}")
    dt, t_final = base.sim.dt, base.sim.t_final
    n, dof = base.network.n_agents, _dof(base)
    parts = []
    for name in names:
        if name == "rest":
            if eps is None:
                raise ScenarioError("--space rest needs --eps, the largest rest ratio of its schedules (e.g. 0.8)")
            r, m = default_targets(float(eps), rho, mu)
            parts.append(RestSpace(float(eps), r, m, dt, t_final, cycles))
        elif name == "loss":
            g, _ = build_graphs(base.network, seed=base.sim.seed)
            links = sorted({f"{min(a, b)}-{max(a, b)}" for a, b in zip(g.edges.send.tolist(), g.edges.recv.tolist())},
                           key=lambda k: tuple(int(v) for v in k.split("-")))
            parts.append(LossSpace(tuple(links), int(loss_count), float(loss_rate), dt, t_final))
        elif name == "delay":
            lo, hi = parse_range(delay, "delay")
            if lo < 0:
                raise ScenarioError(f"--delay {delay!r}: a delay is >= 0 s")
            parts.append(BoxSpace("delay", "links.delay_min", lo, hi, (1,), steps=dt,
                                  extra=(("links.delay", "constant"), ("links.delay_max", "same"))))
        elif name == "initial":
            lo, hi = parse_range(initial, "initial")
            parts.append(BoxSpace("initial", "initial.x", lo, hi, (n, dof)))
        elif name == "payload":
            lo, hi = parse_range(payload, "payload")
            if lo < 0:
                raise ScenarioError(f"--payload {payload!r}: a payload is a mass >= 0 kg")
            parts.append(BoxSpace("payload", "plant.payload", lo, hi, (n,)))
        elif name == "leader":
            lo, hi = parse_range(leader, "leader")
            parts.append(BoxSpace("leader", "leader.velocity", lo, hi, (dof,)))
        else:
            raise ScenarioError(f"--space {name!r} is not a search space; spaces: {', '.join(SPACES)}")
    return Product(tuple(parts))


def _dof(base) -> int:
    """Joints per arm of the scenario (from its initial state, else the leader's velocity)."""
    if not isinstance(base.initial.x, str):
        return len(base.initial.x[0])
    return len(base.leader.velocity)


# -- optimisers -----------------------------------------------------------------------------------

class RandomSearch:
    """Uniform points of the cube from a Philox stream keyed by (seed, stream word)."""

    name = "random"

    def __init__(self, dim: int, seed: int, budget: int):
        self.rng = np.random.Generator(np.random.Philox(key=np.array([seed, _STREAM], dtype=np.uint64)))
        self.dim, self.left, self.batch = dim, budget, 16

    def ask(self) -> list[np.ndarray]:
        """The next batch of points (fewer at the end of the budget, none after it)."""
        k = min(self.batch, self.left)
        self.left -= k
        return [self.rng.random(self.dim) for _ in range(k)]

    def tell(self, points, values) -> None:
        """Random search learns nothing."""


class CMAES:
    """CMA-ES (``cma``) on the cube: mean 0.5, step 0.3, bounds [0, 1], its default population.
    Its draws come from numpy's global generator, seeded by cma; that state is kept here and
    restored around each ask, so nothing else in the process can change the search."""

    name = "cma"

    def __init__(self, dim: int, seed: int, budget: int):
        import cma

        self.pad = dim < 2  # cma needs two coordinates: a 1-D space gets one that nothing reads
        saved = np.random.get_state()
        self.es = cma.CMAEvolutionStrategy(np.full(max(dim, 2), 0.5), 0.3,
                                           {"bounds": [0.0, 1.0], "seed": int(seed) + 1,  # cma: seed 0 = clock
                                            "verbose": -9, "maxfevals": budget})
        self.state = np.random.get_state()
        np.random.set_state(saved)
        self.dim, self.left, self.asked = dim, budget, None

    def ask(self) -> list[np.ndarray]:
        """The next generation (cut to what is left of the budget)."""
        if self.left <= 0:
            return []
        saved = np.random.get_state()
        np.random.set_state(self.state)
        try:
            pop = self.es.ask()
        finally:
            self.state = np.random.get_state()
            np.random.set_state(saved)
        pop = pop[:self.left]
        self.left -= len(pop)
        self.asked = pop
        return [np.asarray(p[:self.dim], dtype=float) for p in pop]

    def tell(self, points, values) -> None:
        """Update the distribution with a whole generation (a cut last one ends the search)."""
        if len(self.asked) == self.es.popsize:
            self.es.tell(self.asked, [float(v) for v in values])


def make_optimiser(name: str, dim: int, seed: int, budget: int):
    """``random`` or ``cma`` (:data:`OPTIMISERS`)."""
    if name == "random":
        return RandomSearch(dim, seed, budget)
    if name == "cma":
        return CMAES(dim, seed, budget)
    raise ScenarioError(f"--optimizer {name!r} is not an optimiser; choose from {', '.join(OPTIMISERS)}")


# -- the search -----------------------------------------------------------------------------------

@dataclass
class Evaluation:
    """One evaluated point: optimiser, its index (1-based), the point, the run key, the robustness."""

    optimiser: str
    index: int
    z: list
    key: str
    robustness: float  # DIVERGED for a run that failed
    error: str | None = None


@dataclass
class Search:
    """A finished search: every evaluation, the best per optimiser, the scenario TOML of each run."""

    requirement: str
    formula: str
    space: list
    budget: int
    seed: int
    evaluations: list[Evaluation]
    tomls: dict[str, str]  # run key -> resolved scenario TOML
    wall_s: dict[str, float] = field(default_factory=dict)  # optimiser -> seconds (0 when all reused)
    computed: int = 0
    reused: int = 0

    def best(self, optimiser: str | None = None) -> Evaluation:
        """The lowest robustness (the first of equals), of one optimiser or of all."""
        pool = [e for e in self.evaluations if optimiser in (None, e.optimiser)]
        return min(pool, key=lambda e: (e.robustness, OPTIMISERS.index(e.optimiser) if e.optimiser in OPTIMISERS
                                        else 0, e.index))

    def first_violation(self, optimiser: str) -> int | None:
        """Index of the optimiser's first evaluation with robustness <= 0 (None if none)."""
        return next((e.index for e in self.evaluations if e.optimiser == optimiser and e.robustness <= 0), None)


def robustness_of(record: dict, name: str) -> tuple[float, str | None]:
    """(robustness, error) of a run record: :data:`DIVERGED` when it failed or was not judged."""
    err = record.get("error")
    value = (record.get("metrics", {}).get("requirements") or {}).get(name)
    if err is not None or value is None:
        return DIVERGED, err or "requirement not judged"
    return float(value), None


def select_requirement(base, name: str | None):
    """The requirement to falsify: ``name``, or the scenario's only one."""
    reqs = {r.name: r for r in base.requirements}
    if not reqs:
        raise ScenarioError("nothing to falsify: give a requirement with --require 'NAME: FORMULA' or in the "
                            "scenario's [[requirements]]")
    if name is None:
        if len(reqs) > 1:
            raise ScenarioError(f"the scenario has {len(reqs)} requirements ({', '.join(reqs)}): choose one with "
                                "--requirement NAME")
        return next(iter(reqs.values()))
    if name not in reqs:
        raise ScenarioError(f"--requirement {name!r} is not a requirement of the scenario; it has: {', '.join(reqs)}")
    return reqs[name]


def falsify(base, space, requirement: str, out, *, optimisers=OPTIMISERS, budget: int = 300, seed: int = 0,
            workers: int | None = None, dask=None, progress: bool = True, stop_at_violation: bool = False,
            backend=None) -> Search:
    """Minimise the robustness of the requirement named ``requirement`` of ``base`` over ``space``
    with each of ``optimisers``, ``budget`` evaluations each, from ``seed``. Runs go through
    :func:`fts_mj.studies.sweep.run_sweep` into ``out/runs`` (resumable). ``stop_at_violation``:
    an optimiser stops at its first violating run (the study's bisection needs no more).
    ``backend``: an open pool or Dask backend of :mod:`~fts_mj.studies.sweep` to use and leave open."""
    from fts_mj.studies.sweep import DaskBackend, LocalPool

    if budget < 1:
        raise ScenarioError(f"--budget must be >= 1 evaluation, got {budget}")
    req = select_requirement(base, requirement)
    if backend is not None:
        return _search(base, space, req, out, optimisers, budget, seed, backend, progress, stop_at_violation)
    # one pool (or client) for every generation: a spawned worker takes seconds to start
    backend = DaskBackend(dask, workers) if dask is not None else LocalPool(workers)
    finished = False
    try:
        search = _search(base, space, req, out, optimisers, budget, seed, backend, progress, stop_at_violation)
        finished = True
    finally:
        backend.close() if finished else backend.abort()
    return search


def _search(base, space, req, out, optimisers, budget, seed, backend, progress, stop_at_violation) -> Search:
    from fts_mj.studies.sweep import RunSpec, run_sweep, scenario_key

    evaluations, tomls, wall = [], {}, {}
    computed = reused = 0
    for name in optimisers:
        opt = make_optimiser(name, space.dim, seed, budget)
        t0, index, n_computed = time.perf_counter(), 0, 0
        while True:
            points = opt.ask()
            if not points:
                break
            specs = []
            for z in points:
                toml = base.replace(space.overrides(z)).to_toml()
                specs.append(RunSpec((name,), base.sim.seed, toml, scenario_key(toml)))
            result = run_sweep(specs, out, progress=progress, backend=backend)
            computed, reused, n_computed = computed + result.computed, reused + result.reused, n_computed + result.computed
            values = []
            for z, spec in zip(points, specs):
                index += 1
                rob, err = robustness_of(result.records[spec.key], req.name)
                values.append(rob)
                tomls[spec.key] = spec.toml
                evaluations.append(Evaluation(name, index, [float(v) for v in z], spec.key, rob, err))
            opt.tell(points, values)
            if stop_at_violation and min(values) <= 0:
                break
        wall[name] = time.perf_counter() - t0 if n_computed else 0.0
    return Search(req.name, req.formula, _describe(space), budget, seed, evaluations, tomls, wall, computed, reused)


def _describe(space):
    d = space.describe()
    return d if isinstance(d, list) else [d]


# -- outputs --------------------------------------------------------------------------------------

TRACE_COLUMNS = ("optimiser", "evaluation", "robustness", "best_so_far", "violates", "run", "error")


def trace_rows(search: Search) -> list[dict]:
    """One row per evaluation, in order: optimiser, index, robustness, best so far, violation (<= 0),
    run key, error, then the point's coordinates z0, z1, ..."""
    rows, best = [], {}
    for e in search.evaluations:
        best[e.optimiser] = min(best.get(e.optimiser, math.inf), e.robustness)
        row = {"optimiser": e.optimiser, "evaluation": e.index, "robustness": e.robustness,
               "best_so_far": best[e.optimiser], "violates": e.robustness <= 0, "run": e.key, "error": e.error}
        row.update({f"z{k}": v for k, v in enumerate(e.z)})
        rows.append(row)
    return rows


def trace_figure(search: Search, path: Path, *, formats=("png",), dpi: int = 110) -> list[Path]:
    """Robustness against evaluations, per optimiser (points; best so far as a step line), with
    the violation threshold 0; diverged runs are marked at the bottom."""
    import matplotlib

    from fts_mj.analysis.figures import new_figure, outside_legend, save_figure

    colours = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    fig = new_figure(figsize=(8.6, 4.2))
    ax = fig.subplots()
    finite = [e.robustness for e in search.evaluations if e.robustness > DIVERGED]
    floor = min(finite, default=-1.0)
    span = max((abs(v) for v in finite), default=1.0) or 1.0
    bottom = floor - 0.1 * span
    for n, name in enumerate(dict.fromkeys(e.optimiser for e in search.evaluations)):
        ev = [e for e in search.evaluations if e.optimiser == name]
        x = np.array([e.index for e in ev])
        y = np.array([e.robustness if e.robustness > DIVERGED else bottom for e in ev])
        best = np.minimum.accumulate(y)
        col = colours[n % len(colours)]
        ax.plot(x, y, "o", ms=3, alpha=0.45, color=col, label=f"{name}: each run")
        ax.step(x, best, where="post", color=col, lw=1.8, label=f"{name}: best so far ({best[-1]:.3g})")
    ax.axhline(0.0, color="0.2", lw=1, ls="--", label="violation below 0")
    ax.set_yscale("symlog", linthresh=max(1e-4, 1e-3 * span))
    ax.set_xlabel("evaluation (runs of each optimiser)")
    ax.set_ylabel(f"robustness of {search.requirement!r}")
    ax.grid(True, which="both", alpha=0.3)
    outside_legend(ax, fontsize=8)
    ax.set_title(f"falsifying {search.formula}\nbudget {search.budget} runs per optimiser, seed {search.seed}",
                 fontsize=9)
    return save_figure(fig, path, formats=formats, dpi=dpi)


def summary(search: Search) -> dict:
    """The search in figures: requirement, space, budget, seed, per optimiser its best robustness,
    the evaluation that found it, the first violating evaluation, its wall time [s]; the best run."""
    per = {}
    for name in dict.fromkeys(e.optimiser for e in search.evaluations):
        b = search.best(name)
        per[name] = {"best_robustness": None if b.robustness <= DIVERGED else b.robustness,
                     "best_diverged": b.robustness <= DIVERGED, "best_evaluation": b.index, "best_run": b.key,
                     "first_violation": search.first_violation(name),
                     "evaluations": sum(e.optimiser == name for e in search.evaluations),
                     "wall_s": search.wall_s.get(name)}
    b = search.best()
    return {"requirement": search.requirement, "formula": search.formula, "space": search.space,
            "budget": search.budget, "seed": search.seed, "optimisers": per,
            "best": {"optimiser": b.optimiser, "evaluation": b.index, "run": b.key,
                     "robustness": None if b.robustness <= DIVERGED else b.robustness,
                     "diverged": b.robustness <= DIVERGED, "violates": b.robustness <= 0, "error": b.error},
            "runs_computed": search.computed, "runs_reused": search.reused}


def best_toml(search: Search, optimiser: str | None = None) -> str:
    """The best run's complete scenario TOML, with a header saying what it is; ``fts-mj run
    --config`` on it reproduces the run bit for bit (the header is a comment)."""
    b = search.best(optimiser)
    value = "diverged" if b.robustness <= DIVERGED else f"{b.robustness!r}"
    head = (f"# fts-mj falsify: the run of lowest robustness found for {search.requirement!r} = {search.formula!r}\n"
            f"# by {b.optimiser}, evaluation {b.index} of {search.budget} (seed {search.seed}): robustness {value}\n")
    return head + search.tomls[b.key]


def write_search(search: Search, out, *, formats=("png",), dpi: int = 110) -> list[Path]:
    """trace.csv, trace.png (robustness against evaluations), summary.json, best.toml (the lowest
    robustness found) and best_<optimiser>.toml into ``out``; returns the paths."""
    from fts_mj.atomic import write_json, write_text
    from fts_mj.studies.sweep import results_csv

    out = Path(out)
    written = [out / "trace.csv", out / "summary.json", out / "best.toml"]
    write_text(written[0], results_csv(trace_rows(search)))
    write_json(written[1], summary(search))
    write_text(written[2], best_toml(search))
    for name in dict.fromkeys(e.optimiser for e in search.evaluations):
        p = out / f"best_{name}.toml"
        write_text(p, best_toml(search, name))
        written.append(p)
    written += trace_figure(search, out / "trace.png", formats=formats, dpi=dpi)
    return written
