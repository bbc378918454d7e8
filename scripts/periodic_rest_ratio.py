"""The worst case of a maximum rest ratio: every cycle rests for the fraction eps.

A generated schedule (``schedule.rest_ratio``) has one cycle at eps and the others below it,
so its share of rest is much lower than eps. This sweep gives every cycle the same ratio:
period P, communication (1 - eps) P then rest eps P, from t = 0 to the end of the run (the
last rest is cut there). Runs go through fts_mj.studies.sweep (resumable, the same records and
plots as ``fts-mj sweep``), with the rest intervals as the varied scenario value.

    python scripts/periodic_rest_ratio.py --out runs/periodic [--period 2 | --period 1,2,4] [--seeds 1]
        [--set initial.x=\\"random\\" ...]

Seeds change the initial state only when the scenario draws it (initial.x = "random").
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from fts_mj import load_scenario
from fts_mj.scenario import parse_override
from fts_mj.studies.sweep import Vary, plan, results_csv, results_rows, run_sweep, sweep_figures

KEY = "max rest ratio ε (periodic schedule)"
PERIOD = "P [s]"


def periodic(eps: float, period: float, t_final: float) -> list[list[float]]:
    out, t = [], 0.0
    while t + (1 - eps) * period < t_final:
        s = t + (1 - eps) * period
        out.append([round(s, 12), round(min(t + period, t_final), 12)])
        t += period
    return out


def main() -> None:
    from fts_mj.cli import add_figure_args

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="example:\n  python scripts/periodic_rest_ratio.py --out runs/periodic --period 1,2,4")
    p.add_argument("--out", required=True, help="output folder (its runs/ holds finished runs, so a rerun resumes)")
    p.add_argument("--period", default="2", help="cycle length P [s], or a list 1,2,4 (one curve each; "
                                                 "default: the paper's mu, 2 s)")
    p.add_argument("--eps", default="0.05:0.95:19", help="start:stop:count of rest ratios (default 0.05:0.95:19)")
    p.add_argument("--seeds", type=int, default=1, help="seeds per point: sim.seed + 0 .. K-1 (default 1)")
    p.add_argument("--workers", type=int, default=1, help="runs at once (default 1)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. --set gains.k1=10 (repeatable)")
    add_figure_args(p, dpi=110)
    a = p.parse_args()
    base = load_scenario(None, dict(parse_override(s) for s in a.overrides))
    lo, hi, n = a.eps.split(":")
    eps = [float(f"{v:.12g}") for v in np.linspace(float(lo), float(hi), int(n))]
    periods = [float(v) for v in a.period.split(",")]
    cases = [(e, P, periodic(e, P, base.sim.t_final)) for P in periods for e in eps]
    vary = Vary("schedule.rest_intervals", tuple(iv for _, _, iv in cases))
    specs = plan(base, [vary], a.seeds)
    result = run_sweep(specs, a.out, workers=a.workers)
    rows = results_rows(result, [vary])
    by_intervals = {repr(iv): (e, P) for e, P, iv in cases}
    for row in rows:  # the x axis: eps instead of the interval list; one curve per period
        row[KEY], row[PERIOD] = by_intervals[repr(row.pop("schedule.rest_intervals"))]
    lead = [KEY, PERIOD] if len(periods) > 1 else [KEY]
    rows = sorted(({**{k: r[k] for k in lead}, **{k: v for k, v in r.items() if k not in (KEY, PERIOD)}}
                   for r in rows), key=lambda r: (r.get(PERIOD, 0), r[KEY], r["seed"]))
    from fts_mj.atomic import write_text

    write_text(f"{a.out}/results.csv", results_csv(rows))
    varies = [Vary(KEY, tuple(eps))] + ([Vary(PERIOD, tuple(periods))] if len(periods) > 1 else [])
    tail = {rec.get("tail_s") for rec in result.records.values()}
    sweep_figures(rows, varies, Path(a.out), formats=a.figure_formats, dpi=a.dpi,
                  tail=tail.pop() if len(tail) == 1 else None)
    print(f"{len(specs)} runs: {result.reused} reused, {result.computed} computed; outputs in {a.out}/")


if __name__ == "__main__":
    main()
