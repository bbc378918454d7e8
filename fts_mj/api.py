"""The public entry point: :func:`simulate` = the loop, then metrics and theory, then a Result.

This is the one place where a run meets its analysis: :mod:`fts_mj.simulation` stops at a
Trajectory, :mod:`fts_mj.analysis` reads one, and this module joins them for callers (the
CLI, sweeps, notebooks).
"""
from __future__ import annotations

import warnings as _warnings
from dataclasses import dataclass, field
from typing import Callable

from fts_mj.analysis.metrics import compute_metrics, theory_report, theory_warnings
from fts_mj.analysis.requirements import evaluate as evaluate_requirements
from fts_mj.errors import ReferencePathWarning, ScenarioError, TheoryWarning
from fts_mj.scenario import Scenario
from fts_mj.simulation import controller_path, run, setup
from fts_mj.trajectory import Trajectory


@dataclass
class Result:
    """A finished (or diverged) run: its scenario, trajectory and ``metrics.json`` content."""

    scenario: Scenario
    trajectory: Trajectory
    metrics: dict
    complete: bool = True
    warnings: list[str] = field(default_factory=list)  # MuJoCo's warnings, if it raised any

    @property
    def compile_s(self) -> float:
        """Seconds [s] numba spent compiling this run's loop, or loading it from its cache: 0.1 s
        or less once ``fts-mj warmup`` (or an earlier run) has filled the cache; not part of
        ``metrics["wall_time_s"]``."""
        return float(self.metrics.get("compile_s", 0.0))

    @property
    def requirements(self) -> dict[str, float | None]:
        """Robustness of each of the scenario's requirements (name -> signed margin in its
        signals' unit: > 0 holds, <= 0 fails; None: not judged, e.g. the run diverged)."""
        return dict(self.metrics.get("requirements") or {})

    def __repr__(self) -> str:
        """A few lines: size of the run, settling times, final errors (not the arrays)."""
        m = self.metrics

        def t(k):
            v = m.get(k)
            return "never" if v is None else f"{v:.3f} s"

        def e(k):
            v = m.get(k)
            return "-" if v is None else f"{v:.3e}"

        tr = self.trajectory
        span = f"t = {tr.t[0]:g}..{tr.t[-1]:g} s" if len(tr) else "empty"
        # a law with no velocity estimate (metrics "estimator": false) has nothing to settle
        est = m.get("estimator", True) is not False
        est_t = t("settling_time_estimator") if est else "none (the law has no v̂)"
        est_e = f"{e('final_estimator_error')} rad/s" if est else "none"
        return "\n".join([
            f"Result({'complete' if self.complete else 'INCOMPLETE'}: {tr.n_agents} arms, {len(tr)} logged steps, "
            f"{span}, scenario {self.scenario.source})",
            f"  settling: position {t('settling_time_position')}, velocity {t('settling_time_velocity')}, "
            f"estimator {est_t}",
            f"  final errors: position {e('final_position_error')} rad, velocity {e('final_velocity_error')} rad/s, "
            f"estimator {est_e}",
            "  .trajectory (arrays), .metrics (dict), .scenario" + (f"; {len(self.warnings)} warnings" if self.warnings else ""),
        ])


def simulate(scenario: Scenario, *, progress: Callable[[int, int], None] | None = None) -> Result:
    """Run ``scenario`` to ``sim.t_final`` and measure it.

    Legal runs outside what the paper proves warn once (:class:`~fts_mj.errors.TheoryWarning`).
    Raises :class:`~fts_mj.errors.DivergenceError` if the state or torque stops being finite
    or bounded, :class:`~fts_mj.errors.LawError` if a plug-in law raises, exits or returns a
    non-finite value mid-run; either way the partial result (trajectory up to that step,
    ``complete = False``) is in the error's ``.result``. ``progress(k, steps)`` is called every 1000 steps."""
    if not isinstance(scenario, Scenario):
        raise ScenarioError(f"simulate() takes a Scenario (see fts_mj.load_scenario), got {type(scenario).__name__}")
    st = setup(scenario)
    theory = theory_report(scenario, st)
    for note in theory_warnings(theory, scenario):  # legal, but outside what the paper proves
        _warnings.warn(TheoryWarning(note), stacklevel=2)
    path, why = controller_path(scenario)
    if why is not None:
        _warnings.warn(ReferencePathWarning(why), stacklevel=2)
    out = run(st, progress=progress)
    metrics = compute_metrics(scenario, out.trajectory, st, wall_time_s=out.wall_time_s,
                              steps_done=out.steps_done, theory=theory, constraint_peak=out.constraint_peak,
                              compile_s=out.compile_s)
    metrics["controller_path"] = path
    if why is not None:
        metrics["controller_path_reason"] = why
    if out.complete:
        metrics["max_abs_torque"] = out.max_abs_torque
    metrics["complete"] = out.complete
    metrics["loop"] = out.loop  # "fused" (fts_mj.fused) or "python"; loop_note says why not fused
    if out.loop_note is not None:
        metrics["loop_note"] = out.loop_note
    if scenario.requirements:  # robustness per requirement; None for a run that diverged (it fails them all)
        metrics["requirements"] = (evaluate_requirements(scenario, out.trajectory, st.schedule) if out.complete
                                   else {r.name: None for r in scenario.requirements})
    if out.error is not None:
        metrics["error"] = str(out.error)
    result = Result(scenario, out.trajectory, metrics, complete=out.complete, warnings=out.mujoco_warnings)
    if out.error is not None:
        out.error.result = result
        raise out.error
    return result
