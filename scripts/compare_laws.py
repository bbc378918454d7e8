"""The paper's law against the baselines: settling time against the rest ratio, and the torque it costs.

Runs ``fts-mj compare`` on the paper's scenario (its initial state, gains and graph) with a
generated aperiodic schedule of maximum rest ratio ε (``schedule.rest_ratio``; cycles of at
most ``schedule.mu`` = 2 s, the default), seeds 0..K-1 drawing the schedules, for the laws
paper, linear, mei_ren_ma and the example examples/pd_consensus.py, at the scenario's gains
(OUT/paper_gains/); then linear and mei_ren_ma again with a faster leader-velocity estimator,
gains.y1 = controller.params.gamma = --tuned-gain (OUT/<law>_gain_<g>/). Each folder gets
compare.csv, compare.md, compare.png; OUT/compare_laws.png draws all six. Prints, per law:

* the median position settling time [s] at each ε ("never": the median run does not settle
  within metrics.tol_position before sim.t_final);
* the largest ε at which every seed settles, and at which the median settles;
* the median largest |τ| [N m] over the run, the median RMS τ [N m] (over the run, joints and
  arms) at the smallest and the largest ε, and the median largest |τ| over the run's last 3 s.

    python scripts/compare_laws.py [--values 0.1:0.8:8] [--seeds 5] [--out runs/compare_laws] [--workers 2]

The full default run is 6 laws x 8 values x 5 seeds = 240 runs of 15 s: about 10 min on 2 shared
cores (the two plug-in laws run on the per-agent reference runtime, ~4 s a run; paper and linear
on the compiled kernel). A rerun reuses OUT/*/runs.
"""
from __future__ import annotations

import argparse
import math
import warnings
from pathlib import Path

import fts_mj
from fts_mj.studies.compare import plan_compare, write_compare
from fts_mj.studies.sweep import _stats, parse_vary, run_sweep

ROOT = Path(__file__).resolve().parent.parent
LAWS = ("paper", "linear", "mei_ren_ma", f"{ROOT / 'examples' / 'pd_consensus.py'}:PDConsensus")


def short(law: str) -> str:
    """A law's name for the printed table (a file law by its class)."""
    return law.rpartition(":")[2] if ":" in law else law


def compare(laws, overrides: dict, vary, seeds: int, out: Path, workers: int) -> list[dict]:
    """One ``fts-mj compare`` (library calls) into ``out``; its compare.csv rows."""
    from fts_mj.studies.compare import compare_rows

    base = fts_mj.load_scenario(None, {"schedule.rest_ratio": vary.values[0], **overrides})
    axes, specs = plan_compare(base, laws, [vary], seeds)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fts_mj.TheoryWarning)
        result = run_sweep(specs, out, workers=workers)
    write_compare(result, axes)
    print(f"# {out}: {len(specs)} runs, {result.computed} computed, {result.reused} reused", flush=True)
    return compare_rows(result, axes)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--values", default="0.1:0.8:8", help="schedule.rest_ratio values, start:stop:count or a list")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--out", default="runs/compare_laws")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--laws", default=",".join(LAWS))
    ap.add_argument("--tuned-gain", type=float, default=5.0,
                    help="also run linear and mei_ren_ma with this leader-velocity estimator gain [1/s] "
                         "(gains.y1, controller.params.gamma); 0: skip")
    ap.add_argument("--figure", default=None,
                    help="the figure of all laws (default OUT/compare_laws.png: never the committed docs/ copy)")
    a = ap.parse_args(argv)
    from fts_mj.studies.compare import compare_figure
    from fts_mj.studies.sweep import Vary

    vary = parse_vary(f"schedule.rest_ratio={a.values}")
    laws = [s for s in a.laws.split(",") if s]
    out = Path(a.out)
    rows = compare(laws, {}, vary, a.seeds, out / "paper_gains", a.workers)
    names = {law: short(law) for law in laws}
    g = a.tuned_gain
    if g > 0:
        for law, over in (("linear", {"gains.y1": g}), ("mei_ren_ma", {"controller.params.gamma": g})):
            tuned = compare([law], over, vary, a.seeds, out / f"{law}_gain_{g:g}", a.workers)
            label = f"{law}, estimator gain {g:g}"
            for r in tuned:
                r["law"] = label
            rows += tuned
            names[label] = label
    a.figure = a.figure or str(out / "compare_laws.png")  # in the run's own folder, not docs/
    compare_figure(rows, [Vary("law", tuple(names)), vary], Path(a.figure))
    eps = list(vary.values)
    print(f"median position settling time [s] per rest ratio ε; seeds 0-{a.seeds - 1}; figure {a.figure}")
    print("law | " + " | ".join(f"ε={e:g}" for e in eps) + " | largest ε: all seeds settle / median settles"
          " | median max|τ| [N m] | median RMS τ [N m] | median tail max|τ| [N m]")
    for law, name in names.items():
        mine = [r for r in rows if r["law"] in (law, name)]
        cells, all_ok, med_ok = [], None, None
        for e in eps:
            grp = [r for r in mine if r["schedule.rest_ratio"] == e]
            med = _stats([r["settling_time_position"] for r in grp])[0]
            cells.append("never" if not math.isfinite(med) else f"{med:.2f}")
            if all(r["settling_time_position"] is not None for r in grp):
                all_ok = e
            if math.isfinite(med):
                med_ok = e
        tau = _stats([r["max_abs_torque"] for r in mine])[0]
        tail = _stats([r["tail_max_abs_torque"] for r in mine])[0]
        rms = " / ".join(f"{_stats([r['rms_torque'] for r in mine if r['schedule.rest_ratio'] == e])[0]:.2f}"
                         for e in (eps[0], eps[-1]))
        print(f"{name} | " + " | ".join(cells) + f" | {all_ok} / {med_ok} | {tau:.1f} | {rms} | {tail:.2f}")


if __name__ == "__main__":
    main()
