"""Networks as they are: print the runs of fts_mj/studies/links.py as tables (and draw its figure).

    python scripts/links_study.py --quick            # one seed, fewer points: a few minutes
    python scripts/links_study.py                    # 3 seeds, the paper's 15 s: about 10 minutes
        [--seeds 0,1,2] [--t-final 15] [--burst 5] [--workers 2] [--only loss,delay,...] [--figure PATH]

The figures the docs quote come from ``python -m fts_mj.studies.numbers --write --only links
--out DIR`` (the same runs, stored as results/links.json).
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from fts_mj.studies.links import BURST, STUDIES, compute, figure, summary


def fmt(v) -> str:
    return "never" if v is None else f"{v:.3f}"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one seed and fewer points (a few minutes)")
    ap.add_argument("--seeds", default=None, help="comma-separated seeds (default 0,1,2; --quick: 0)")
    ap.add_argument("--t-final", type=float, default=15.0)
    ap.add_argument("--burst", type=float, default=BURST)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", default=",".join(STUDIES), help=f"studies to run, of {', '.join(STUDIES)}")
    ap.add_argument("--figure", default="runs/links_study.png",
                    help="the figure (default runs/links_study.png: never the committed docs/ copy)")
    ap.add_argument("--json", default=None, help="also write every run's numbers here")
    ap.add_argument("--from-json", default=None, help="redraw the figure from a --json file, running nothing")
    ap.add_argument("--delays", default=None, help="comma-separated delays [s] instead of the mode's")
    a = ap.parse_args(argv)
    if a.from_json:
        figure(json.loads(Path(a.from_json).read_text()), Path(a.figure), 1e-2)
        print(f"wrote {a.figure}")
        return
    only = [s for s in a.only.split(",") if s]
    seeds = [int(v) for v in (a.seeds or ("0" if a.quick else "0,1,2")).split(",")]
    delays = [float(v) for v in a.delays.split(",")] if a.delays else None
    results = compute(seeds=seeds, t_final=a.t_final, burst=a.burst, only=only, quick=a.quick,
                      workers=a.workers, delays=delays)
    for study in only:
        rows = [r for r in results if r["study"] == study]
        print(f"\n## {study}: position settling [s] (residual over the last second [rad])")
        extra = " | links' rest fraction" if study == "schedules" else ""
        print("case | runs | mean settling (settled/runs)" + extra)
        for label in dict.fromkeys(r["label"] for r in rows):
            rs = [r for r in rows if r["label"] == label]
            m, k, n = summary(rs)
            per = ", ".join(f"{fmt(r['settling'])} ({r['residual']:.1e})" for r in rs)
            rest = (" | " + ", ".join(f"{r.get('rest_fraction', math.nan):.3f}" for r in rs)) if extra else ""
            print(f"{label} | {per} | {fmt(m)} ({k}/{n}){rest}", flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))
    figure(results, Path(a.figure), 1e-2)
    print(f"\nwrote {a.figure}")


if __name__ == "__main__":
    main()
