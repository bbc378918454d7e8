#!/usr/bin/env python
"""The paper's scenario with one assumption of its law broken at a time: print the runs of
fts_mj/studies/robustness.py (and draw its figure).

    python scripts/robustness.py [--figure runs/robustness.png] [--t-final 15]
"""
from __future__ import annotations

import argparse

import fts_mj
from fts_mj.studies.robustness import FACTORS, figure, one


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figure", default=None, help="write the figure there (e.g. runs/robustness.png)")
    ap.add_argument("--t-final", type=float, default=15.0, help="run length [s] (the paper's 15 s by default)")
    args = ap.parse_args()
    from fts_mj.cli import one_line_warnings

    one_line_warnings("robustness.py")  # each warning once, one line, no source path
    base = fts_mj.load_scenario().replace({"sim.t_final": args.t_final})
    tol = base.metrics.tol_position
    results = {}
    print(f"{'factor':28s} {'value':>12s} {'seed':>4s} {'settling [s]':>12s} {'residual [rad]':>15s}  note")
    for key, (values, extra, seeds, _) in FACTORS.items():
        rows = []
        for v in values:
            for seed in seeds:
                out = one(base, key, v, extra, seed)
                rows.append((v, seed, out))
                st = "never" if out["settling"] is None else f"{out['settling']:.3f}"
                print(f"{key:28s} {v:12.4g} {seed:4d} {st:>12s} {out['residual']:15.3e}  {out['note']}", flush=True)
        results[key] = rows
    print("\nwhere synchronization is lost (position never within "
          f"{tol:g} rad to the end, or divergence):")
    for key, rows in results.items():
        lost = sorted({v for v, _, o in rows if o["settling"] is None})
        kept = sorted({v for v, _, o in rows if o["settling"] is not None})
        print(f"  {key}: settles at {', '.join(f'{v:.4g}' for v in kept) or 'none'}; "
              f"never at {', '.join(f'{v:.4g}' for v in lost) or 'none'}")
    if args.figure:
        figure(results, args.figure, tol)


if __name__ == "__main__":
    main()
