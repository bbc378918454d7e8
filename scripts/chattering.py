"""Chattering against dt: print the study of fts_mj/studies/chattering.py (and draw its figure).

    python scripts/chattering.py [--figure runs/chattering.png] [--json out.json]

The figures the docs quote come from ``python -m fts_mj.studies.numbers --write --only
chattering --out DIR`` (the same runs, stored as results/chattering.json).
"""
from __future__ import annotations

import argparse
import json

from fts_mj.studies.chattering import compute, figure, table


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dts", default="0.25,0.5,1,2,4", help="steps [ms], comma-separated")
    ap.add_argument("--figure", default=None)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    data = compute(dts=tuple(float(v) * 1e-3 for v in a.dts.split(",")))
    print(table(data))
    o = data["orbit"]
    print(f"implicit, dt = {o['dt'] * 1e3:g} ms, {o['t_final']:g} s: velocity error "
          + ", ".join(f"{e:.3g} rad/s at {t:g} s" for t, e in o["at"])
          + f"; x_1 - x_2 changes sign {o['flips']} times in the last {o['steps']} steps, "
          f"|x_1 - x_2| up to {o['amplitude']:.2g} rad")
    for name, d in data["elsewhere"].items():
        cells = []
        for disc in ("explicit", "implicit"):
            st = d[disc]["settling"]
            cells.append(f"{disc}: settles {'never' if st is None else f'{st:.2f} s'}, "
                         f"final position error {d[disc]['final']:.2g} rad")
        print(f"{name}: " + "; ".join(cells))
    if a.figure:
        figure(data, a.figure)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(data, f, indent=1)


if __name__ == "__main__":
    main()
