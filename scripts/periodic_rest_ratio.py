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
import math
import sys
from pathlib import Path

import numpy as np

from fts_mj import load_scenario
from fts_mj.errors import FtsMjError, ScenarioError
from fts_mj.scenario import parse_override
from fts_mj.studies.periodic import periodic
from fts_mj.studies.sweep import Vary, plan, results_csv, results_rows, run_sweep, sweep_figures

KEY = "max rest ratio ε (periodic schedule)"
PERIOD = "P [s]"




def parse_periods(text: str) -> list[float]:
    """``--period`` as a list of cycle lengths [s], each finite and > 0 (0 would never end a cycle)."""
    try:
        periods = [float(v) for v in text.split(",")]
    except ValueError:
        periods = []
    if not periods or not all(math.isfinite(v) and v > 0 for v in periods):
        raise ScenarioError(f"--period expects cycle lengths > 0 s, one or a list like 1,2,4, got {text!r}")
    return periods


def parse_eps(text: str) -> list[float]:
    """``--eps start:stop:count`` as the rest ratios, each in (0, 1) (a cycle needs communication and rest)."""
    parts = text.split(":")
    try:
        lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
        if len(parts) != 3:
            raise ValueError
    except (ValueError, IndexError):
        raise ScenarioError(f"--eps expects start:stop:count (e.g. 0.05:0.95:19), got {text!r}") from None
    if n < 1 or not (0 < lo < 1 and 0 < hi < 1):
        raise ScenarioError(f"--eps {text!r}: start and stop must be rest ratios in (0, 1) and count >= 1")
    return [float(f"{v:.12g}") for v in np.linspace(lo, hi, n)]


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
    eps = parse_eps(a.eps)
    periods = parse_periods(a.period)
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
    from fts_mj.cli import one_line_warnings

    one_line_warnings("periodic_rest_ratio")
    try:
        main()
    except FtsMjError as exc:  # a bad option or scenario value: one line, exit status 2
        print(f"periodic_rest_ratio: error: {exc}", file=sys.stderr)
        sys.exit(2)
