"""The tolerable rest ratio, searched: per law, the smallest ε at which a schedule of the paper's
class breaks "synchronized by T and stays so" (``eventually[0, T] always (e_x <= tol)``, runs
of T + HOLD seconds), found by bisection over ε with a fixed budget per point.

Per law, one row each for: Theorem 2's bound l1/(l1+l2), the feasibility bound (the largest ε
for which some l1, l2 meet Theorem 2's conditions), and four ways of looking for a violating
schedule at each ε: the generator's random schedules (``schedule.rest_ratio``, seeds), uniform
random search and CMA-ES over :class:`fts_mj.studies.falsify.RestSpace`, and periodic schedules
(every cycle at ratio ε, period P over a grid, worst P). A found ε is an *upper bound* on the
tolerable rest ratio (a counterexample exists there), not a proof that smaller ε are safe.

    python -m fts_mj.studies.tolerable_rest --out runs/tolerable [--quick] [--laws paper,linear]
    python -m fts_mj.studies.tolerable_rest --table results/falsify.json   (the Markdown table)

Every run is a record of :mod:`fts_mj.studies.sweep` under OUT/<law>/runs, so a killed study
run again resumes. Writes OUT/falsify.json (budget, seeds, wall time per entry, the git revision
and dependency versions), OUT/table.md, OUT/worst_<law>.toml (the violating run found at the
smallest ε) and OUT/worst.png (its position error per law, rests shaded).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

LAWS = {  # name in the table -> scenario overrides
    "paper": {},
    "linear": {"controller.law": "linear"},
    "mei_ren_ma": {"controller.law": "mei_ren_ma"},
    "implicit": {"controller.discretization": "implicit"},
}
METHODS = ("generator", "random", "cma", "periodic")
T_SYNC, HOLD, TOL = 15.0, 5.0, 0.01  # [s], [s], [rad]
CYCLES = 2  # cycles of the searched schedules, repeated in turn (2: alternations as well as periodic)
# sized for ~30 minutes of two shared cores: a 20 s run of the paper's law takes ~1 s of one idle core
FULL = {"budget": 16, "seeds": 6, "steps": 3, "lo": 0.3, "hi": 0.95, "periods": (0.5, 1.0, 1.5, 2.0)}
QUICK = {"budget": 4, "seeds": 2, "steps": 2, "lo": 0.3, "hi": 0.95, "periods": (1.0, 2.0)}


def requirement() -> dict:
    """The requirement every run is judged by."""
    return {"name": "sync", "formula": f"eventually[0, {T_SYNC:g}] always (e_x <= {TOL:g})"}


def base_scenario(law: str, t_sync: float = T_SYNC, hold: float = HOLD):
    """The paper's scenario with ``law``, run to t_sync + hold [s], judged by :func:`requirement`."""
    from fts_mj.scenario import load_scenario

    over = {"sim.t_final": t_sync + hold, "schedule.clip_to_run": True, **LAWS[law]}
    return load_scenario(None, over).replace({"requirements": [requirement()]})


def periodic(eps: float, period: float, dt: float, t_final: float, rho: float, mu: float) -> list[list[float]] | None:
    """Rest intervals [s] of the periodic schedule of ratio ``eps``: communication (1 - eps) P, rest
    eps P, in whole steps (rest rounded down so the ratio stays <= eps); None when a cycle would
    break communication >= rho or cycle <= mu."""
    n, p = round(t_final / dt), round(period / dt)
    c = math.ceil((1 - eps) * p * (1 - 1e-9))
    r = p - c
    if c * dt < rho * (1 - 1e-9) or p * dt > mu * (1 + 1e-9) or r < 1:
        return None
    out, k = [], 0
    while k + c < n:
        e = min(k + p, n)
        out.append([(k + c) * dt, t_final if e == n else e * dt])
        k += p
    return out


def _check(method: str, law: str, eps: float, cfg: dict, out: Path, backend):
    """Whether ``method`` finds a violating run at ``eps``: (violates, lowest robustness, runs, wall
    [s], TOML of the lowest run)."""
    from fts_mj.network.generator import default_targets
    from fts_mj.studies.falsify import DIVERGED, RestSpace, falsify, robustness_of
    from fts_mj.studies.sweep import RunSpec, plan, run_sweep, scenario_key

    base = base_scenario(law)
    rho, mu = default_targets(eps, None, None)
    budget, seeds = cfg["budget"], cfg["seeds"]
    folder = out / law
    t0 = time.perf_counter()
    if method in ("random", "cma"):
        space = RestSpace(eps, rho, mu, base.sim.dt, base.sim.t_final, cycles=CYCLES)
        s = falsify(base, space, "sync", folder, optimisers=(method,), budget=budget, seed=0, backend=backend,
                    progress=False, stop_at_violation=True)
        b = s.best()
        return b.robustness <= 0, b.robustness, len(s.evaluations), time.perf_counter() - t0, s.tomls[b.key], budget
    if method == "generator":
        specs = plan(base.replace({"schedule.rest_ratio": eps}), [], seeds)
        n = seeds
    else:
        specs = []
        for P in cfg["periods"]:
            iv = periodic(eps, P, base.sim.dt, base.sim.t_final, rho, mu)
            if iv is not None:
                toml = base.replace({"schedule.rest_intervals": iv}).to_toml()
                specs.append(RunSpec((P,), base.sim.seed, toml, scenario_key(toml)))
        n = len(specs)
        if not specs:
            return False, None, 0, 0.0, None, 0
    result = run_sweep(specs, folder, progress=False, backend=backend)
    robs = [(robustness_of(result.records[sp.key], "sync")[0], sp.toml) for sp in specs]
    low = min(robs, key=lambda r: r[0])
    return low[0] <= 0, low[0] if low[0] > DIVERGED else None, n, time.perf_counter() - t0, low[1], n


def bisect(method: str, law: str, cfg: dict, out: Path, backend, log) -> dict:
    """The smallest violating ε ``method`` finds, by bisection on [lo, hi] (``cfg``): the upper end
    first (no violation there: the answer is "> hi"), then ``steps`` halvings."""
    lo, hi = cfg["lo"], cfg["hi"]
    checks, worst = [], None

    def one(eps):
        nonlocal worst
        v, rob, n, wall, toml, budget = _check(method, law, eps, cfg, out, backend)
        checks.append({"eps": eps, "violates": v, "lowest_robustness": rob, "runs": n, "budget": budget,
                       "wall_s": round(wall, 2)})
        log(f"{law:<10} {method:<9} eps {eps:.4f}: {'VIOLATED' if v else 'holds'} (lowest robustness "
            f"{'diverged' if rob is None and v else rob}, {n} runs, {wall:.0f} s)")
        if v:
            worst = (eps, toml)
        return v

    if not one(hi):
        return {"eps_violating": None, "bracket": [hi, None], "checks": checks, "worst": None}
    for _ in range(cfg["steps"]):
        mid = float(f"{(lo + hi) / 2:.6g}")
        if one(mid):
            hi = mid
        else:
            lo = mid
    return {"eps_violating": hi, "bracket": [lo, hi], "checks": checks, "worst": worst}


def bounds(law: str) -> dict:
    """Theorem 2's bound and the feasibility bound of the law's scenario (the paper's theory: it
    speaks of the paper's law; for the others it is a reference line, not a statement)."""
    from fts_mj.analysis.theory import analyse

    th = analyse(base_scenario(law))
    return {"theorem2": th.epsilon_tolerable, "feasibility": th.epsilon_max_feasible}


def provenance() -> dict:
    """The code's git revision (with a dirty flag) and the versions of the dependencies that matter."""
    import importlib.metadata as md
    import platform
    import subprocess

    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                             check=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--", "."], cwd=here.parent, capture_output=True,
                                    text=True).stdout.strip())
    except (OSError, subprocess.CalledProcessError):
        rev, dirty = None, None
    versions = {}
    for pkg in ("numpy", "mujoco", "numba", "rtamt", "cma"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    return {"git_revision": rev, "git_dirty": dirty, "python": platform.python_version(), "versions": versions}


def table(results: dict) -> str:
    """The study as Markdown: one table per law, one row per bound or method (ε found, bracket,
    runs, wall time)."""
    cfg = results["config"]
    lines = [f"Requirement `{results['requirement']['formula']}` on runs of {cfg['t_final']:g} s; bisection over "
             f"ε in [{cfg['lo']:g}, {cfg['hi']:g}] (the upper end first, then halvings); random search and CMA-ES "
             f"with seed {cfg['seed']} over {cfg['cycles']} repeated cycles, stopping at the first violation; "
             f"periods P = {', '.join(f'{p:g}' for p in cfg['periods'])} s.", ""]
    names = {"generator": "random schedules (the generator)", "random": "random search", "cma": "CMA-ES",
             "periodic": "periodic schedules (worst P)"}
    for law, r in results["laws"].items():
        own = r.get("config", cfg)
        rev = (r.get("provenance", results["provenance"])["git_revision"] or "unknown")[:10]
        lines += [f"**{law}** (budget {own['budget']} runs per point, {own['seeds']} generator seeds, {own['steps']} "
                  f"halvings; revision {rev})", "", "| | smallest violating ε | bracket | runs | wall [s] |", "|---|---|---|---|---|",
                  f"| Theorem 2's bound l1/(l1+l2) | {r['bounds']['theorem2']:.4f} | | | |",
                  f"| feasibility bound | {r['bounds']['feasibility']:.4f} | | | |"]
        for m in METHODS:
            e = r["methods"].get(m)
            if e is None:
                continue
            found = "none up to " + f"{cfg['hi']:g}" if e["eps_violating"] is None else f"{e['eps_violating']:.4f}"
            lo, hi = e["bracket"]
            checked = any(c["eps"] == lo for c in e["checks"])  # the bisection never runs the lower end itself
            br = (f"> {lo:.4f}" if hi is None else f"({lo:.4f}, {hi:.4f}]" if checked
                  else f"<= {hi:.4f} ({lo:g} not run)")
            runs = sum(c["runs"] for c in e["checks"])
            wall = sum(c["wall_s"] for c in e["checks"])
            lines.append(f"| {names[m]} | {found} | {br} | {runs} | {wall:.0f} |")
        lines.append("")
    return "\n".join(lines)


def worst_figure(results: dict, out: Path) -> list[Path]:
    """Position error max |x_i - x0| [rad] of each law's worst run (the violating schedule found at
    the smallest ε), rests shaded, the tolerance and T marked; OUT/worst.png."""
    import warnings

    import numpy as np

    from fts_mj.analysis.figures import new_figure, save_figure
    from fts_mj.api import simulate
    from fts_mj.errors import DivergenceError
    from fts_mj.scenario import load_scenario

    laws = [law for law, r in results["laws"].items() if r.get("worst_file")]
    if not laws:
        return []
    fig = new_figure(figsize=(8.6, 2.3 * len(laws)))
    axes = np.atleast_1d(fig.subplots(len(laws), 1, sharex=True))
    for ax, law in zip(axes, laws):
        r = results["laws"][law]
        s = load_scenario(out / r["worst_file"])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                tr = simulate(s).trajectory
            except DivergenceError as exc:
                tr = exc.result.trajectory
        from fts_mj.network.build import run_schedule

        sched = run_schedule(s)  # the schedule the run used: generated or listed
        for a, b in sched.rest:
            ax.axvspan(a, b, color="0.85", lw=0)
        ax.semilogy(tr.t, np.maximum(tr.position_error, 1e-12), lw=1)
        ax.axhline(TOL, color="C3", ls="--", lw=1)
        ax.axvline(T_SYNC, color="0.3", ls=":", lw=1)
        ax.set_ylabel("max |x_i - x0| [rad]", fontsize=8)
        ax.set_title(f"{law}: worst schedule found, ε = {r['worst_eps']:g} (rests shaded; tolerance {TOL:g} rad, "
                     f"T = {T_SYNC:g} s)", fontsize=9)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    return save_figure(fig, out / "worst.png", dpi=110)


def run_study(out, *, quick: bool = False, laws=tuple(LAWS), methods=METHODS, workers=None, log=print) -> dict:
    """The whole study into ``out`` (see the module docstring); returns the results."""
    from fts_mj.atomic import write_json, write_text

    out = Path(out)
    cfg = dict(QUICK if quick else FULL, quick=quick)
    results = {"study": "tolerable rest ratio by falsification", "requirement": requirement(),
               "config": {**cfg, "periods": list(cfg["periods"]), "t_final": T_SYNC + HOLD, "seed": 0, "cycles": CYCLES},
               "note": "each eps found is an upper bound on the tolerable rest ratio (a counterexample exists "
                       "there), not a proof that smaller eps are safe",
               "provenance": provenance(), "laws": {}}
    _keep_other_laws(results, out / "falsify.json", laws, log)
    t_start = time.perf_counter()
    from fts_mj.studies.sweep import LocalPool

    backend = LocalPool(workers)  # one pool for the whole study: a spawned worker takes seconds to start
    try:
        _laws(results, laws, methods, cfg, out, backend, log, t_start)
    except BaseException:
        backend.abort()
        raise
    backend.close()
    write_text(out / "table.md", table(results) + "\n")
    worst_figure(results, out)
    return results


def _keep_other_laws(results: dict, path: Path, laws, log) -> None:
    """A study run for some laws adds to an earlier OUT/falsify.json of the same configuration:
    the laws it does not run keep their entries, each with the revision that computed it (its
    ``provenance``). An earlier file of another configuration is replaced, and the log says so."""
    if not path.is_file():
        return
    try:
        old = json.loads(path.read_text())
        same = {k: v for k, v in old["config"].items() if k != "slow_laws"} == results["config"]
        if not same:
            log(f"{path}: another configuration ({old['config']}); its laws are not kept")
            return
        for law, r in old["laws"].items():
            if law not in laws:
                r.setdefault("provenance", old["provenance"])
                results["laws"][law] = r
    except (ValueError, KeyError, TypeError) as exc:
        log(f"{path}: unreadable ({exc}); its laws are not kept")


def _laws(results, laws, methods, cfg, out, backend, log, t_start) -> None:
    from fts_mj.atomic import write_json, write_text

    for law in laws:
        r = {"bounds": bounds(law), "methods": {}, "provenance": results["provenance"]}
        best = None
        own = cfg
        r["config"] = {k: own[k] for k in ("budget", "seeds", "steps")}
        for m in methods:
            e = bisect(m, law, own, out, backend, log)
            worst = e.pop("worst")
            r["methods"][m] = e
            if worst is not None and (best is None or worst[0] < best[0]):
                best = worst
        if best is not None:
            name = f"worst_{law}.toml"
            write_text(out / name, f"# fts_mj.studies.tolerable_rest: the violating run found at the smallest eps "
                                   f"({best[0]:g}) for law {law!r}\n" + best[1])
            r["worst_file"], r["worst_eps"] = name, best[0]
        results["laws"][law] = r
        results["wall_s"] = round(time.perf_counter() - t_start, 1)
        write_json(out / "falsify.json", results)  # after each law: a killed study keeps what it finished


def main(argv=None) -> int:
    """``python -m fts_mj.studies.tolerable_rest``."""
    from fts_mj.errors import FtsMjError

    p = argparse.ArgumentParser(prog="python -m fts_mj.studies.tolerable_rest", description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="example:\n  python -m fts_mj.studies.tolerable_rest --quick --laws paper "
                                       "--out runs/tolerable-quick")
    p.add_argument("--out", help="output folder (its <law>/runs hold the runs, so a rerun resumes)")
    p.add_argument("--quick", action="store_true", help="a small budget (minutes, not half an hour)")
    p.add_argument("--laws", default=",".join(LAWS), help=f"laws, any of {', '.join(LAWS)} (default: all)")
    p.add_argument("--workers", type=int, help="runs at once (default: all cores)")
    p.add_argument("--table", metavar="FALSIFY_JSON", help="print the Markdown table of a results file and exit")
    a = p.parse_args(argv)
    try:
        if a.table:
            print(table(json.loads(Path(a.table).read_text())))
            return 0
        if not a.out:
            p.error("--out is required (or --table FILE)")
        laws = [s.strip() for s in a.laws.split(",") if s.strip()]
        bad = [law for law in laws if law not in LAWS]
        if bad or not laws:
            raise FtsMjError(f"--laws {a.laws!r}: choose from {', '.join(LAWS)}")

        def log(msg):
            print(msg, flush=True)

        res = run_study(a.out, quick=a.quick, laws=laws, workers=a.workers, log=log)
        print(table(res))
        return 0
    except (FtsMjError, OSError) as exc:
        print(f"tolerable_rest: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    import warnings

    warnings.simplefilter("ignore")  # each run's theory notes are in its record
    sys.exit(main())
