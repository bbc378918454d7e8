"""The paper's law against the baselines: settling time against the rest ratio, and the torque it costs.

The study behind the laws results page. It runs :func:`fts_mj.studies.compare` machinery
(a sweep with ``controller.law`` first) on the paper's scenario (its initial state, gains and
graph) with a generated aperiodic schedule of maximum rest ratio ε (``schedule.rest_ratio``;
cycles of at most ``schedule.mu`` = 2 s), seeds 0..K-1 drawing the schedules, for the laws
:data:`LAWS` at the scenario's gains, then linear and mei_ren_ma again with a faster
leader-velocity estimator (``gains.y1`` = ``controller.params.gamma`` = :data:`TUNED_GAIN`).
Beside it (:func:`extras`): the two baselines under continuous communication over 30 s, and
where the torque of linear and of the paper's law goes in one run (ε = 0.1, seed 0).

:func:`compute` returns all of it, JSON-ready; ``python -m fts_mj.studies.numbers --write
--only compare --out DIR`` stores it with the spans the pages quote; ``python
scripts/compare_laws.py`` prints the table and draws the figure.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent.parent  # the repository (examples/)
PD = "examples/pd_consensus.py:PDConsensus"
LAWS = ("paper", "linear", "mei_ren_ma", PD)
LABELS = {"paper": "paper", "linear": "linear", "mei_ren_ma": "mei_ren_ma", PD: "PD example"}
VALUES = "0.1:0.8:8"  # schedule.rest_ratio
SEEDS = 5
TUNED_GAIN = 5.0  # [1/s] the faster estimator of the baselines
TUNED = (("linear", "gains.y1"), ("mei_ren_ma", "controller.params.gamma"))
CONTINUOUS_T_FINAL = 30.0  # [s]
EARLY = 0.1  # [s] the start whose share of Σ τ² is measured
LATE = 1.0  # [s] the RMS torque from here on


def _law_path(law: str) -> str:
    """A file law of the repository's examples/ by its absolute path (runs from any folder)."""
    return str(ROOT / law) if law.startswith("examples/") else law


def compute(out: Path, *, values: str = VALUES, seeds: int = SEEDS, workers: int | None = None,
            tuned_gain: float = TUNED_GAIN, progress: bool = False, figure: Path | None = None) -> dict:
    """The comparison, its runs kept (and resumed) under ``out/<part>/``.

    Returns {"values": [ε...], "seeds", "tuned_gain", "rows": [one per run: law (its label),
    schedule.rest_ratio, seed, settling_time_position [s] or None, max_abs_torque,
    tail_max_abs_torque, rms_torque [N m], complete], "extras": :func:`extras`}; ``figure``:
    also draw every law's settling time and RMS torque there."""
    from fts_mj.errors import TheoryWarning
    from fts_mj.scenario import load_scenario
    from fts_mj.studies.compare import compare_figure, compare_rows, plan_compare, write_compare
    from fts_mj.studies.sweep import Vary, parse_vary, run_sweep

    vary = parse_vary(f"schedule.rest_ratio={values}")
    parts = [("paper_gains", [_law_path(x) for x in LAWS], {}, None)]
    if tuned_gain > 0:
        parts += [(f"{law}_gain_{tuned_gain:g}", [law], {key: tuned_gain}, f"{law}, estimator gain {tuned_gain:g}")
                  for law, key in TUNED]
    rows = []
    for name, laws, over, label in parts:
        base = load_scenario(None, {"schedule.rest_ratio": vary.values[0], **over})
        axes, specs = plan_compare(base, laws, [vary], seeds)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TheoryWarning)
            result = run_sweep(specs, Path(out) / name, workers=workers, progress=progress)
        write_compare(result, axes, plots=False)
        for r in compare_rows(result, axes, {_law_path(x): LABELS[x] for x in LAWS}):
            rows.append({"law": label or r["law"], "schedule.rest_ratio": r["schedule.rest_ratio"], "seed": r["seed"],
                         **{k: r[k] for k in ("settling_time_position", "max_abs_torque", "tail_max_abs_torque",
                                              "rms_torque", "complete")}})
    if figure is not None:
        compare_figure(rows, [Vary("law", tuple(dict.fromkeys(r["law"] for r in rows))), vary], Path(figure))
    return {"values": list(vary.values), "seeds": seeds, "tuned_gain": tuned_gain, "rows": rows, "extras": extras()}


def extras() -> dict:
    """Beside the comparison: ``continuous``, linear and mei_ren_ma with continuous communication
    over :data:`CONTINUOUS_T_FINAL` s (position settling [s], final position [rad] and velocity
    [rad/s] errors); ``torque``, for the paper's law and linear at ε = 0.1, seed 0: the share of
    Σ τ² in the first :data:`EARLY` s and the RMS τ [N m] from :data:`LATE` s on; ``lambda_LB``,
    λmin(L + B) of the paper's graph and ``y1``, the estimator gain, whose product is the rate
    [1/s] of the baselines' linear estimator."""
    from fts_mj.analysis.theory import analyse
    from fts_mj.api import simulate
    from fts_mj.errors import TheoryWarning
    from fts_mj.scenario import load_scenario

    base = load_scenario()
    out = {"continuous": {}, "torque": {}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TheoryWarning)
        for law in ("linear", "mei_ren_ma"):
            m = simulate(base.replace({"controller.law": law, "schedule.rest_intervals": [],
                                              "sim.t_final": CONTINUOUS_T_FINAL})).metrics
            out["continuous"][law] = {k: m[k] for k in ("settling_time_position", "final_position_error",
                                                         "final_velocity_error")}
        for law in ("paper", "linear"):
            tr = simulate(base.replace({"controller.law": law, "schedule.rest_ratio": 0.1,
                                               "sim.seed": 0})).trajectory
            e = (tr.tau ** 2).sum(axis=(1, 2))
            late = tr.t >= LATE
            out["torque"][law] = {"early_share": float(e[tr.t < EARLY].sum() / e.sum()),
                                  "late_rms": float(np.sqrt((tr.tau[late] ** 2).mean()))}
    out["lambda_LB"] = float(analyse(base).lambda_min_H)
    out["y1"] = float(base.gains.y1)
    return out


def median(values) -> float:
    """The median over seeds, a run that never settled (None) counting as +inf."""
    from fts_mj.studies.sweep import _stats

    return _stats(values)[0]


def summary(data: dict) -> dict:
    """law -> {"settling": [median per ε] (inf: never), "all_settle": largest ε at which every seed
    settles (None: none), "max_tau", "tail_tau": medians over every run [N m], "rms": [median RMS
    τ per ε] [N m]}, in the order of the rows."""
    out = {}
    eps = data["values"]
    for law in dict.fromkeys(r["law"] for r in data["rows"]):
        mine = [r for r in data["rows"] if r["law"] == law]
        at = {e: [r for r in mine if r["schedule.rest_ratio"] == e] for e in eps}
        out[law] = {"settling": [median([r["settling_time_position"] for r in at[e]]) for e in eps],
                    "all_settle": max((e for e in eps if all(r["settling_time_position"] is not None for r in at[e])),
                                      default=None),
                    "max_tau": median([r["max_abs_torque"] for r in mine]),
                    "tail_tau": median([r["tail_max_abs_torque"] for r in mine]),
                    "rms": [median([r["rms_torque"] for r in at[e]]) for e in eps]}
    return out

