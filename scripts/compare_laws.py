"""The paper's law against the baselines: print the study of fts_mj/studies/compare_laws.py.

    python scripts/compare_laws.py [--values 0.1:0.8:8] [--seeds 5] [--out runs/compare_laws] [--workers 2]

Each part's folder under OUT gets compare.csv and compare.md; OUT/compare_laws.png draws all six
laws. A rerun reuses OUT/*/runs. The figures the docs quote come from ``python -m
fts_mj.studies.numbers --write --only compare --out DIR`` (the same runs, stored as
results/compare.json).
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

from fts_mj.studies.compare_laws import SEEDS, TUNED_GAIN, VALUES, compute, summary


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--values", default=VALUES, help="schedule.rest_ratio values, start:stop:count or a list")
    ap.add_argument("--seeds", type=int, default=SEEDS)
    ap.add_argument("--out", default="runs/compare_laws")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tuned-gain", type=float, default=TUNED_GAIN,
                    help="also run linear and mei_ren_ma with this leader-velocity estimator gain [1/s]; 0: skip")
    a = ap.parse_args(argv)
    out = Path(a.out)
    data = compute(out, values=a.values, seeds=a.seeds, workers=a.workers, tuned_gain=a.tuned_gain,
                   progress=True, figure=out / "compare_laws.png")
    eps = data["values"]
    print(f"median position settling time [s] per rest ratio ε; seeds 0-{a.seeds - 1}; figure {out / 'compare_laws.png'}")
    print("law | " + " | ".join(f"ε={e:g}" for e in eps) + " | largest ε where every seed settles"
          " | median max|τ| [N m] | median RMS τ at the first / last ε [N m] | median tail max|τ| [N m]")
    for law, s in summary(data).items():
        cells = ["never" if not math.isfinite(v) else f"{v:.2f}" for v in s["settling"]]
        print(f"{law} | " + " | ".join(cells) + f" | {s['all_settle']} | {s['max_tau']:.1f} | "
              f"{s['rms'][0]:.2f} / {s['rms'][-1]:.2f} | {s['tail_tau']:.2f}")
    print(data["extras"])


if __name__ == "__main__":
    main()
