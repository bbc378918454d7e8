#!/usr/bin/env python
"""Regenerate every number the README quotes, or check that the README still says them.

The README marks each generated figure: inline spans ``<!-- num:NAME -->6.50 s<!-- /num -->``
and whole tables ``<!-- begin:NAME -->`` ... ``<!-- end:NAME -->``. For each marker this
script computes the text afresh (through fts_mj's API: simulate, the theory, the dynamics
report, the video writer, the sweep machinery, the benchmark) and either rewrites the span
(``--write``) or compares it with what the README says (``--check``, exit 1 naming every
drifted number: the README's text, the fresh value, the tolerance).

Comparison: the span's words must be the same, and each number within its tolerance:

  exact   deterministic physics and theory: relative 1e-3, or one unit in the last digit
          the README prints (a value next to a rounding boundary may flip), or an absolute
          floor for rounding-level quantities (stated per span, e.g. 1e-13 for M differences)
  timing  wall times, steps/s, frames/s, speed-up ratios, and the whole benchmark table
          (its peak memory included): within a factor 2
  size    video file sizes: within +-50%

Groups (``--only``): run (the paper's run, the phi-dot treatments), theory, dynamics, dt
(the dt sweep, 10 runs), video (three renders of the paper's video; the frame count needs none),
sweeps (the 300 + 200 run rest-ratio sweeps, 45 + 5 periodic runs of 60 s, cached under
runs/readme-numbers/ and resumed like any sweep, and two 200 s runs; many minutes), bench
(fts-mj bench and scripts/bench_video.py; minutes), jaco (scripts/jaco_study.py: seven 10 s runs of
four Kinova Jacos).
``--quick`` is every group but sweeps and bench. ``--no-timing`` skips the machine-dependent
spans (timing, size), leaving what any machine must reproduce.

    python scripts/readme_numbers.py --check --quick          # what CI can afford
    python scripts/readme_numbers.py --write                  # everything, then review the diff
    python scripts/readme_numbers.py --write --only sweeps    # one part
"""
from __future__ import annotations

import argparse
import math
import re
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from fractions import Fraction
from functools import cached_property
from pathlib import Path
from typing import Callable

import numpy as np

# fts_mj imports in one block (module paths may move into subpackages)
import fts_mj
from fts_mj.studies.bench import run_benchmark
from fts_mj.studies.dynamics import compute_report
from fts_mj.studies.sweep import Vary, parse_vary, plan, results_rows, run_sweep, sweep_figures
from fts_mj.analysis.plots import paper_figures
from fts_mj.analysis.theory import analyse
from fts_mj.media.video import frame_times, run_span, write_video

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
CACHE = ROOT / "runs" / "readme-numbers"
GROUPS = ("run", "theory", "dynamics", "dt", "video", "sweeps", "bench", "jaco")
QUICK = ("run", "theory", "dynamics", "dt", "video", "jaco")

# -- tolerances -------------------------------------------------------------------------------

EXACT_REL = 1e-3
TIMING_FACTOR = 2.0
SIZE_REL = 0.5


@dataclass(frozen=True)
class Tol:
    kind: str  # "exact" | "timing" | "size"
    abs_floor: float = 0.0  # numbers this close are equal (exact: rounding-level quantities; timing:
    # differences of timings, whose noise is that of the terms, not a fraction of the difference)

    def ok(self, said: str, new: str) -> bool:
        a, b = _value(said), _value(new)
        if a == b:
            return True
        if self.kind == "timing":
            return (a > 0 and b > 0 and max(a, b) / min(a, b) <= TIMING_FACTOR) or abs(a - b) <= self.abs_floor
        if self.kind == "size":
            return abs(a - b) <= SIZE_REL * abs(b)
        return abs(a - b) <= max(EXACT_REL * abs(b), _last_digit(said), _last_digit(new), self.abs_floor)

    def __str__(self) -> str:
        if self.kind == "timing":
            return f"within a factor {TIMING_FACTOR:g}" + (f" or absolute {self.abs_floor:g}" if self.abs_floor else "")
        if self.kind == "size":
            return f"within ±{SIZE_REL:.0%}"
        return f"relative {EXACT_REL:g} or one unit in the last digit" + (
            f" or absolute {self.abs_floor:g}" if self.abs_floor else "")


EXACT, TIMING, SIZE = Tol("exact"), Tol("timing"), Tol("size")

# a number as printed: 6.50, 2.5e-6, −0.170, 93 000 (thin groups of three); not the 0 of x0
NUM = re.compile(r"(?<![\w.])[-−]?(?:\d{1,3}(?: \d{3})+(?![\d.])|\d+(?:\.\d+)?)(?:e[-−+]?\d+)?(?![\w])")


def _value(s: str) -> float:
    return float(s.replace(" ", "").replace("−", "-"))


def _last_digit(s: str) -> float:
    """One unit in the last printed digit: 6.50 -> 0.01, 2.5e-6 -> 1e-7, 665 -> 1."""
    s = s.replace(" ", "").replace("−", "-")
    mant, _, exp = s.lower().partition("e")
    decimals = len(mant.partition(".")[2])
    return 10.0 ** (-decimals + (int(exp) if exp else 0))


# -- formatting ---------------------------------------------------------------------------------

def sci(v: float, digits: int = 1) -> str:
    """2.5e-6, not 2.5e-06."""
    m, _, e = f"{v:.{digits}e}".partition("e")
    return f"{m}e{int(e)}"


def g(v: float, sig: int = 2) -> str:
    """%g with short exponents: 0.0086, 1.2e-10."""
    s = f"{v:.{sig}g}"
    if "e" in s:
        m, _, e = s.partition("e")
        s = f"{m}e{int(e)}"
    return s


def thousands(v: float, sig: int = 3) -> str:
    """97 000: rounded to ``sig`` significant digits, grouped by thin spaces of three."""
    r = int(round(v, -max(0, int(math.floor(math.log10(abs(v)))) + 1 - sig))) if v else 0
    return f"{r:,}".replace(",", " ")


def settle(v, digits: int = 2) -> str:
    return "never" if v is None else f"{v:.{digits}f} s"


def minus(s: str) -> str:
    return s.replace("-", "−")


# -- what is computed (lazily, once) -----------------------------------------------------------

TREATMENTS = [
    ("analytic, floor 1e-3 (default)", {}),
    ("analytic, floor 1e-6", {"controller.phi_dot_floor": 1e-6}),
    ("analytic, floor 1e-2", {"controller.phi_dot_floor": 1e-2}),
    ("backward difference", {"controller.phi_dot": "backward"}),
    ("boundary layer δ = 1e-2 (analytic φ̇)", {"controller.sig_delta": 1e-2}),
]
DTS = (1e-4, 2e-4, 5e-4, 1e-3, 2e-3)
REST_RATIO = "schedule.rest_ratio=0.1:0.8:15"
REST_RATIO_MORE = "schedule.rest_ratio=0.8:0.98:10"
REST_RATIO_COLUMNS = (0.1, 0.3, 0.5, 0.55, 0.6, 0.8)
SEEDS = 20
PERIODS = (1.0, 2.0, 4.0)
PERIODIC_EPS = "0.6:0.95:15"
PERIODIC_EXACT_EPS = (0.8, 0.84, 0.85, 0.9, 0.95)
SYNCHRONIZED = 1e-4  # periodic table: final position error [rad] that counts as synchronized


class Ctx:
    """Every computation a span may need, each done once on first use."""

    def __init__(self, *, workers: int | None = None, progress: bool = False):
        self.workers, self.progress = workers, progress
        self.base = fts_mj.load_scenario()

    def _sim(self, over=None):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", fts_mj.TheoryWarning)
            return fts_mj.simulate(self.base.replace(over or {}))

    @cached_property
    def paper(self):
        return self._sim()

    @cached_property
    def wall(self) -> tuple[float, float]:
        """Best of three: (seconds, steps/s) of the paper's run (the first run compiles the kernel)."""
        self.paper  # noqa: B018
        best = min((self._sim() for _ in range(3)), key=lambda r: r.metrics["wall_time_s"])
        return best.metrics["wall_time_s"], best.metrics["steps_per_second"]

    @cached_property
    def treatments(self) -> dict:
        out = {}
        for name, over in TREATMENTS:
            r = self.paper if not over else self._sim(over)
            late = r.trajectory.t > 12.0
            out[name] = {**r.metrics, "late_velocity_error": float(r.trajectory.velocity_error[late].max()),
                         "late_max_abs_torque": float(np.abs(r.trajectory.tau[late]).max())}
        return out

    @cached_property
    def theory(self):
        return analyse(self.base)

    @cached_property
    def theory_path(self):
        return analyse(self.base.replace({"network.topology": "path"}))

    @cached_property
    def dynamics(self) -> dict:
        return compute_report(self.base)

    @cached_property
    def dt(self) -> dict:
        """(dt, delta) -> figures over the last 3 s of the paper's run."""
        out = {}
        for delta in (0.0, 0.01):
            for dt in DTS:
                r = self._sim({"sim.dt": dt, "controller.sig_delta": delta})
                tr = r.trajectory
                tail = tr.t >= tr.t[-1] - 3.0
                out[dt, delta] = {"tail_velocity_error": float(tr.velocity_error[tail].max()),
                                  "tail_max_abs_torque": float(np.abs(tr.tau[tail]).max()),
                                  "settling_time_velocity": r.metrics["settling_time_velocity"],
                                  "settling_time_position": r.metrics["settling_time_position"]}
        return out

    @cached_property
    def videos(self) -> dict:
        """The paper's video at 1280x720 (4x MSAA), 640x480, and 1280x720 without MSAA."""
        traj = self.paper.trajectory
        out = {}
        with tempfile.TemporaryDirectory(prefix="readme_numbers.") as tmp:
            for name, kw in (("hd", {}), ("vga", {"width": 640, "height": 480}), ("hd_msaa0", {"samples": 0})):
                info = write_video(self.base, traj, Path(tmp) / f"{name}.mp4", progress=self.progress, **kw)
                out[name] = {"frames": info.frames, "bytes": info.size_bytes, "seconds": info.wall_s}
        return out

    @cached_property
    def bench(self) -> dict:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", fts_mj.TheoryWarning)
            return run_benchmark(repeats=5)  # the best of 5: other jobs share this machine

    @cached_property
    def batch_vs_pool(self) -> dict:
        """The JSON of scripts/batch_vs_pool.py: mujoco.batch.Batch against the process pool."""
        import json

        out = subprocess.run([sys.executable, str(ROOT / "scripts" / "batch_vs_pool.py")],
                             check=True, capture_output=True, text=True).stdout
        return json.loads(out)

    @cached_property
    def bench_video(self) -> list[tuple[str, float]]:
        """(variant, frames/s) from scripts/bench_video.py --repeat 3."""
        out = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_video.py"), "--repeat", "3"],
                             check=True, capture_output=True, text=True).stdout
        rows = []
        for line in out.splitlines():
            m = re.match(r"\s+(.+?)\s+([\d.]+) frames/s$", line)
            if m:
                rows.append((m.group(1), float(m.group(2))))
        return rows

    def _sweep(self, name: str, base, varies: list[Vary], seeds: int) -> list[dict]:
        specs = plan(base, varies, seeds)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", fts_mj.TheoryWarning)
            result = run_sweep(specs, CACHE / name, workers=self.workers, progress=self.progress)
        return results_rows(result, varies)

    @cached_property
    def rest_ratio(self) -> list[dict]:
        return self._sweep("rest-ratio", self.base, [parse_vary(REST_RATIO)], SEEDS)

    @cached_property
    def rest_ratio_more(self) -> list[dict]:
        return self._sweep("rest-ratio-more", self.base, [parse_vary(REST_RATIO_MORE)], SEEDS)

    def _periodic_fn(self):
        sys.path.insert(0, str(ROOT / "scripts"))
        from periodic_rest_ratio import periodic

        return periodic

    @cached_property
    def periodic_exact(self) -> dict:
        """eps -> sweep row, periodic schedules of P = 2 s, the exact law, 60 s."""
        periodic = self._periodic_fn()
        base = self.base.replace({"sim.t_final": 60.0})
        cases = {repr(periodic(e, 2.0, 60.0)): e for e in PERIODIC_EXACT_EPS}
        vary = Vary("schedule.rest_intervals", tuple(periodic(e, 2.0, 60.0) for e in PERIODIC_EXACT_EPS))
        rows = self._sweep("periodic-exact", base, [vary], 1)  # sorted by the lists' repr, not by eps
        by_eps = {cases[repr(r["schedule.rest_intervals"])]: r for r in rows}
        return {e: by_eps[e] for e in PERIODIC_EXACT_EPS}

    @cached_property
    def contradiction(self) -> dict:
        """P = 1 s, eps = 0.8, exact law, 200 s (and at dt = 2e-4): the run the theorem mispredicts."""
        periodic = self._periodic_fn()
        over = {"sim.t_final": 200.0, "schedule.rest_intervals": periodic(0.8, 1.0, 200.0)}
        r = self._sim(over)
        fine = self._sim({**over, "sim.dt": 2e-4, "sim.log_every": 50})
        tr = r.trajectory
        e = tr.x - tr.x0[:, None, :]
        V = (e ** 2).sum(axis=(1, 2)) + (tr.s ** 2).sum(axis=(1, 2))
        k = int(np.searchsorted(tr.t, 6.0 - 1e-9))  # first logged step of the communication resuming at 6 s
        th = analyse(self.base.replace(over))
        return {"final": r.metrics["final_position_error"], "final_fine": fine.metrics["final_position_error"],
                "V_before": float(V[k - 1]), "V_after": float(V[k]), "t_jump": float(tr.t[k]), "theory": th}

    @cached_property
    def jaco(self) -> dict:
        """scripts/jaco_study.py's figures (four Jacos, 10 s: compensation, friction, sine leaders, speed)."""
        sys.path.insert(0, str(ROOT / "scripts"))
        import jaco_study

        return jaco_study.compute()

    @cached_property
    def periodic(self) -> dict:
        """(P, eps) -> sweep row of the periodic schedules, boundary layer, 60 s."""
        periodic = self._periodic_fn()
        base = self.base.replace({"sim.t_final": 60.0, "controller.sig_delta": 0.01})
        lo, hi, n = PERIODIC_EPS.split(":")
        eps = [float(f"{v:.12g}") for v in np.linspace(float(lo), float(hi), int(n))]
        cases = {repr(periodic(e, P, 60.0)): (P, e) for P in PERIODS for e in eps}
        vary = Vary("schedule.rest_intervals", tuple(periodic(e, P, 60.0) for P in PERIODS for e in eps))
        t = time.perf_counter()
        rows = self._sweep("periodic", base, [vary], 1)
        out = {cases[repr(r["schedule.rest_intervals"])]: r for r in rows}
        out["_runs"], out["_eps"] = len(rows), eps
        out["_seconds"] = time.perf_counter() - t
        return out


# -- the spans ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Span:
    group: str
    tol: Tol
    make: Callable[[Ctx], str]


SPANS: dict[str, Span] = {}


def span(name: str, group: str, tol: Tol = EXACT):
    def deco(fn):
        SPANS[name] = Span(group, tol, fn)
        return fn
    return deco


# run: the paper's scenario -------------------------------------------------------------------------

@span("phidot_gain_cap", "theory")
def _(c):
    return f"{c.base.controller.phi_dot_floor ** (c.base.gains.alpha - 1):.0f}"


def _metric_span(name: str, key: str, fmt: str, unit: str = "") -> None:
    """A span that prints one number of the paper run's metrics.json, as ``fmt`` plus ``unit``."""
    span(name, "run")(lambda c: f"{c.paper.metrics[key]:{fmt}}{unit}")


def _settling_span(name: str, quantity: str, unit: str) -> None:
    """'from <settling time>; final <error> <unit>' of the paper's run, for position or velocity."""
    span(name, "run")(lambda c: f"from {settle(c.paper.metrics[f'settling_time_{quantity}'])}; "
                                f"final {sci(c.paper.metrics[f'final_{quantity}_error'])} {unit}")


_metric_span("res_lambda", "lambda_min_H", ".5f")
_metric_span("res_eps_tolerable", "epsilon_tolerable", ".4f")
_metric_span("res_torque", "max_abs_torque", ".0f", " N·m")
_settling_span("res_position", "position", "rad")
_settling_span("res_velocity", "velocity", "rad/s")


@span("res_rest_ratios", "run")
def _(c):
    m = c.paper.metrics
    return (", ".join(f"{v:.3g}" for v in m["rest_ratios"]) + f" (max {m['rest_ratio_max']:.3g}; "
            f"ρ = {m['rho']:g} s, μ = {m['mu']:g} s)")


@span("res_estimator", "run")
def _(c):
    m = c.paper.metrics
    return (f"from {settle(m['settling_time_estimator'])} (bound T1 = {m['bound_T1']:.1f} s); "
            f"final {sci(m['final_estimator_error'])} rad/s")


@span("res_steps", "run")
def _(c):
    return f"{thousands(c.paper.metrics['steps'], 6)} steps"


@span("res_wall", "run", TIMING)
def _(c):
    wall, sps = c.wall
    return f"{wall:.2f} s (≈ {thousands(sps, 2)} steps/s"


@span("phidot_table", "run")
def _(c):
    L = ["| treatment | position settles (1e-2 rad) | velocity settles (1e-2 rad/s) | velocity error after 12 s "
         "| max \\|τ\\| after 12 s | max \\|τ\\| |", "|---|---|---|---|---|---|"]
    for name, m in c.treatments.items():
        L.append(f"| {name} | {settle(m['settling_time_position'])} | {settle(m['settling_time_velocity'])} | "
                 f"{g(m['late_velocity_error'])} rad/s | {m['late_max_abs_torque']:.1f} N·m | "
                 f"{m['max_abs_torque']:.0f} N·m |")
    return "\n".join(L)


@span("phidot_backward", "run")
def _(c):
    m = c.treatments["backward difference"]
    return f"{g(m['late_velocity_error'])} rad/s, {m['late_max_abs_torque']:.0f} N·m"


@span("phidot_floor_small", "run")
def _(c):
    return f"{sci(c.treatments['analytic, floor 1e-6']['late_velocity_error'])} rad/s"


@span("phidot_floor_large", "run")
def _(c):
    return settle(c.treatments["analytic, floor 1e-2"]["settling_time_velocity"])


# theory ------------------------------------------------------------------------------------------

@span("readings_lambda", "theory")
def _(c):
    return f"{c.theory.lambda_min_H:.5f}"


@span("theory_table", "theory")
def _(c):
    r, p = c.theory, c.theory_path
    eps = Fraction(r.epsilon).limit_denominator(100)
    eps_txt = f"ε = {eps.numerator}/{eps.denominator} = {r.epsilon:.4f}"
    low = "C2" if r.gamma_c2_low >= r.gamma_c3_low else "C3"
    high = "C1" if r.gamma_c1_high <= r.gamma_c4_high else "C4"
    F = "F = I (H is symmetric, so c = d)" if np.allclose(r.F, 1.0) else "F = diag(" + ", ".join(f"{v:.4g}" for v in r.F) + ")"
    path = (f"none: C1 needs Γ ≤ 2k1·{p.lambda_min_H:.5f} − {p.l1:g} = {minus(f'{p.gamma_c1_high:.3f}')}"
            if not p.conditions_c1_c4_hold else f"[{p.gamma_low:.5f}, {p.gamma_high:.5f}]: feasible")
    if r.theorem2_conditions_hold:
        own = f"{eps_txt} < {r.epsilon_tolerable:.4f}: C1–C5 hold, (26) = {r.bound_T:.4g} s"
    else:
        own = f"{eps_txt} > {r.epsilon_tolerable:.4f}: C5 fails, (26) with the paper's l1, l2 does not exist"
    m = c.paper.metrics
    rows = [
        ("λmin(H) = λmin(H_B)", f"{r.lambda_min_H:.5f}"),
        ("Lemma 2.2: F, λmin(U)", f"{F}, λmin(U) = {r.lambda_min_U:.5f}"),
        (f"Γ admitted by C1–C4 with l1 = {r.l1:g}, l2 = {r.l2:g}",
         f"[{r.gamma_low:.5f}, {r.gamma_high:.5f}] ({low} gives the low end, {high} the high end): feasible"
         if r.conditions_c1_c4_hold else "none"),
        ("the same on the path 1–2–3–4", path),
        ("ε tolerable with l1, l2 = l1/(l1+l2)", f"{r.epsilon_tolerable:.5f}"),
        ("largest ε any (Γ, l1, l2) admits", f"**{r.epsilon_max_feasible:.5f}** (l1 = {r.epsilon_max_l1:.4g}, "
         f"l2 = Γ = {r.epsilon_max_l2:.4g}): closed form, `theory.epsilon_max`"),
        ("the paper's own schedule", own),
        ("V0(0), c1, T1", f"{r.V0_estimator:.5f}, {r.c1:.5f}, **T1 = {r.bound_T1:.2f} s** (measured: the estimator "
         f"is within 1e-6 at {settle(m['settling_time_estimator'])})"),
        ("V(0), k̄", f"{r.V_initial:.1f}, {r.k_bar:.4f}"),
        (f"best (26) over feasible (Γ, l1, l2) at ε = {eps.numerator}/{eps.denominator}",
         f"{r.bound_T_best:.0f} s (measured: positions within 1e-2 rad at {settle(m['settling_time_position'])})"),
    ]
    return "\n".join(["| quantity | value |", "|---|---|"] + [f"| {k} | {v} |" for k, v in rows])


# dynamics ----------------------------------------------------------------------------------------

@span("dynamics_table", "dynamics", Tol("exact", abs_floor=1e-13))
def _(c):
    d = c.dynamics["differences"]
    L = ["| | M | C·q̇ | G |", "|---|---|---|---|"]
    for pair, label in (("mujoco-pinocchio", "MuJoCo − Pinocchio, max"), ("mujoco-consistent", "MuJoCo − consistent, max")):
        L.append(f"| {label} | " + " | ".join(sci(d[pair][t]["max"]) for t in ("M", "Cqd", "G")) + " |")
    p = d["mujoco-paper"]
    L.append(f"| MuJoCo − printed, max (RMS) | {sci(p['M']['max'])} | {p['Cqd']['max']:.3f} ({p['Cqd']['rms']:.3f}) N·m "
             f"| {p['G']['max']:.2f} ({p['G']['rms']:.2f}) N·m |")
    return "\n".join(L)


@span("arm_M_match", "dynamics", Tol("exact", abs_floor=1e-13))
def _(c):
    return f"~{sci(c.dynamics['differences']['mujoco-paper']['M']['max'], 0)}"


def _c_residual(c) -> str:
    return f"{c.dynamics['property_2_1']['paper']['christoffel_max_abs_residual']:.2f} N·m"


span("c_residual", "dynamics")(_c_residual)
span("readings_c_residual", "dynamics")(_c_residual)


@span("property_2_2", "dynamics")
def _(c):
    p = c.dynamics["property_2_2"]
    return (f"k_m = {p['consistent']['k_m']:.3g}, k_M = {p['consistent']['k_M']:.4g} kg·m² (M is exact in both\n  "
            f"models), k_c = {p['consistent']['k_c']:.3g} (consistent) / {p['paper']['k_c']:.2g} (printed), "
            f"k_g = {p['mujoco']['k_g']:.3g} N·m (physical) / {p['paper']['k_g']:.3g} (printed)")


@span("gravity_a4_a5", "dynamics")
def _(c):
    gr = c.dynamics["gravity"]
    return (f"m1 lc1 + m2 l1 = {gr['mjcf_m1_lc1_plus_m2_l1']:.3g} kg·m and m2 lc2 = {gr['mjcf_m2_lc2']:.3g} kg·m.\n"
            f"  Realising a5 = {gr['paper_a5']:g} with a1–a3 forces lc2 ≤ {gr['lc2_max_for_a5']:.3g} m, "
            f"l1 = {gr['l1_forced_by_a5']:.3g} m, m2 ≥ {gr['m2_min_for_a5']:.3g} kg and hence\n"
            f"  m1 lc1 + m2 l1 ≥ {gr['m1_lc1_plus_m2_l1_min_for_a5']:.3g} {'>' if not gr['realisable'] else '≤'} "
            f"a4 = {gr['paper_a4']:g}")


@span("trajectories", "dynamics")
def _(c):
    tr, s = c.dynamics["_trajectory"], c.dynamics["trajectory"]
    above = np.flatnonzero(tr["dx"] > 1e-12)
    t_round = float(tr["t"][above[0]]) if len(above) else float(tr["t"][-1])
    return (f"(≤ 1e-12 rad) until {t_round:.1f} s; rounding differences are amplified by the non-Lipschitz `sig`\n"
            f"  terms at each change of communication, the runs separate by {sci(s['threshold_rad'], 0)} rad at "
            f"{s['separation_time_s']:.2f} s (largest\n  difference {sci(s['max_position_difference_rad'])} rad)")


@span("mismatch_printed", "dynamics")
def _(c):
    runs = c.dynamics["_mismatch"]["runs"]
    tr = runs["printed model"].trajectory
    elbow = float(np.abs(tr.xd[-1, :, 1]).max())
    m = c.dynamics["mismatch"]
    return (f"q̇2 ≈ {g(elbow, 1)} instead of {c.base.leader.velocity[1]:g} rad/s) and the position error grows to "
            f"{m['printed model']['final_position_error']:.1f} rad\n  by {c.base.sim.t_final:g} s (matched: settles in "
            f"{settle(m['matched']['settling_time_position'])}, final error {sci(m['matched']['final_position_error'])} rad)")


@span("mismatch_printed_g", "dynamics")
def _(c):
    m = c.dynamics["mismatch"]
    pg, ma = m["printed model, printed G in plant"], m["matched"]
    return (f"({settle(pg['settling_time_position'])}, final error {sci(pg['final_position_error'])} rad, "
            f"against {sci(ma['final_position_error'])} matched)")


# dt ---------------------------------------------------------------------------------------------

@span("dt_table", "dt", Tol("exact", abs_floor=1e-9))
def _(c):
    def lab(dt):
        return sci(dt, 0)

    L = ["| dt | " + " | ".join(lab(dt) for dt in DTS) + " |", "|---|" + "---|" * len(DTS)]
    for delta, name in ((0.0, "exact sig (δ = 0)"), (0.01, "boundary layer δ = 1e-2")):
        cells, taus = [], []
        for k, dt in enumerate(DTS):
            f = c.dt[dt, delta]
            v = sci(f["tail_velocity_error"]) + (" rad/s" if k == 0 else "")
            if f["settling_time_velocity"] is None:
                v += " (never within 1e-2)"
            cells.append(v)
            taus.append(f"{f['tail_max_abs_torque']:.1f}" + (" N·m" if k == 0 else ""))
        L.append(f"| {name} | " + " | ".join(cells) + " |")
        L.append("| max \\|τ\\| over the last 3 s | " + " | ".join(taus) + " |")
    return "\n".join(L)


@span("dt_ratio", "dt")
def _(c):
    return f"×{c.dt[1e-3, 0.0]['tail_velocity_error'] / c.dt[1e-4, 0.0]['tail_velocity_error']:.1f}"


@span("dt_delta_cost", "dt")
def _(c):
    a = c.treatments["boundary layer δ = 1e-2 (analytic φ̇)"]["settling_time_position"]
    b = c.paper.metrics["settling_time_position"]
    return f"{a - b:.2f} s later position settling ({a:.2f} s against {b:.2f} s)"


# video ------------------------------------------------------------------------------------------

def _mb(n: int) -> str:
    return f"{n / 1e6:.2f} MB"


@span("video_frames", "video")
def _(c):  # the frame count needs no rendering: the video clock follows simulated time
    lo, hi = run_span(c.paper.trajectory)
    return f"{len(frame_times(lo, hi, fps=30.0, speed=1.0))} frames"


def _video_spans(variant: str, suffix: str) -> None:
    """The size and speed spans of one rendered variant (hd, vga, hd_msaa0)."""
    span(f"video{suffix}_size", "video", SIZE)(lambda c: _mb(c.videos[variant]["bytes"]))
    span(f"video{suffix}_speed", "video", TIMING)(
        lambda c: f"{c.videos[variant]['frames'] / c.videos[variant]['seconds']:.0f} frames/s")


@span("video_size", "video", SIZE)
def _(c):
    return _mb(c.videos["hd"]["bytes"])


@span("video_speed", "video", TIMING)
def _(c):  # the paper's video also quotes its wall time
    v = c.videos["hd"]
    return f"{v['seconds']:.0f} s ({v['frames'] / v['seconds']:.1f} frames/s"


_video_spans("vga", "_vga")
_video_spans("hd_msaa0", "_msaa0")


# bench ------------------------------------------------------------------------------------------

@span("bench_table", "bench", TIMING)
def _(c):
    b = c.bench
    sc = b["scaling"]
    ns = list(sc)
    mem, jaco, sw = b["peak_memory"], b["jaco"], b["sweep_efficiency"]
    rows = [
        ("native stepping, paper's 4-arm scene (`mj_step(m, d, nstep)`)", f"{thousands(b['native_steps_per_s'])} steps/s", ""),
        ("closed loop, paper's scenario (fused loop: controller, gate, logging, checks)",
         f"{thousands(b['closed_loop_steps_per_s'], 2)} steps/s", ""),
        ("the same on the Python loop (`run(..., loop=\"python\")`)", f"{thousands(b['python_loop_steps_per_s'], 2)} steps/s", ""),
        ("closed loop / native throughput", f"**{b['closed_over_native']:.2f}**", "≥ 0.7"),
        (f"µs per arm-step, N = {' / '.join(ns)}, native", " / ".join(f"{sc[n]['raw_us_per_arm_step']:.2f}" for n in ns), ""),
        (f"µs per arm-step, N = {' / '.join(ns)}, closed loop",
         " / ".join(f"{sc[n]['closed_loop_us_per_arm_step']:.2f}" for n in ns), ""),
        (f"N = {ns[-1]}: closed loop / native, per arm-step", f"**{sc[ns[-1]]['closed_over_raw']:.2f}**", "≤ 1.3"),
        (f"N = {ns[-1]}: setting the run up (scene composed and compiled, graph, schedule)",
         f"{sc[ns[-1]]['setup_s']:.1f} s", ""),
        (f"Jaco scene ({jaco['n_agents']} arms): µs per arm-step, native replay of the same motion / closed loop",
         f"{jaco['raw_us_per_arm_step']:.2f} / {jaco['closed_loop_us_per_arm_step']:.2f}", ""),
        ("Jaco: native / closed loop", f"**{jaco['raw_over_closed']:.2f}**", "≥ 0.8"),
        (f"sweep: runs/s on {sw['workers']} workers / ({sw['workers']} × one worker)", f"**{sw['efficiency']:.2f}**", "≥ 0.8"),
        (f"paper's closed loop for {b['horizon_s']:g} s: scipy `solve_ivp` RK45 (rtol 1e-6, atol 1e-8, consistent "
         "analytic model, same law)", f"{b['scipy_rk45_s']:.1f} s ({thousands(b['scipy_rk45_rhs_calls'], 6)} right-hand sides)"
         + ("" if b["scipy_rk45_finished"] else ", stopped unfinished"), ""),
        ("the same with fts-mj", f"{b['fts_mj_s']:.2g} s", ""),
        ("scipy / fts-mj", f"**{b['scipy_over_fts_mj']:.0f}×**", "≥ 1000×"),
        (f"N = {mem['n_agents']}, {mem['steps'] * c.base.sim.dt:g} s at dt = {c.base.sim.dt * 1e3:g} ms: peak memory (fresh process)",
         f"**{mem['peak_memory_mb']:.0f} MiB** ({mem['wall_time_s']:.1f} s wall)", "≤ 4 GiB"),
    ]
    return "\n".join(["| figure | value | target |", "|---|---|---|"] + [f"| {a} | {v} | {t} |" for a, v, t in rows])


# "the rest" is closed loop - MuJoCo's step - the law, each measured on its own: a difference of
# three noisy timings, so it is checked to 0.5 µs rather than to a factor of itself
@span("bench_profile", "bench", Tol("timing", abs_floor=0.5))
def _(c):
    b = c.bench
    p, j = b["profile_us_per_step"], b["jaco"]["profile_us_per_step"]
    n = list(b["scaling"])[-1]
    big = b["scaling"][n]
    rows = [
        ("paper's scene, 4 arms, µs per step", p["native_us"], p["law_us"], p["rest_us"], p["closed_us"]),
        (f"ring of {n} arms, µs per arm-step", big["raw_us_per_arm_step"], big["law_us_per_arm_step"],
         big["closed_loop_us_per_arm_step"] - big["raw_us_per_arm_step"] - big["law_us_per_arm_step"],
         big["closed_loop_us_per_arm_step"]),
        (f"Jaco scene, {b['jaco']['n_agents']} arms, µs per step", j["native_us"], j["law_us"], j["rest_us"], j["closed_us"]),
    ]
    return "\n".join(["| scene | MuJoCo's step | the law (`tick` alone) | the rest | closed loop |", "|---|---|---|---|---|"]
                     + [f"| {r[0]} | {r[1]:.2f} | {r[2]:.2f} | {r[3]:.2f} | {r[4]:.2f} |" for r in rows])


@span("batch_table", "bench", TIMING)
def _(c):
    v = c.batch_vs_pool
    k = str(v["cpus"])
    rows = [
        (f"`Batch.step(nstep)`, {v['sims']} simulations, constant controls: µs per simulation-step on 1 / {k} threads",
         f"{v['batch_free_us_per_sim_step']['1']:.2f} / {v['batch_free_us_per_sim_step'][k]:.2f}"),
        (f"`Batch.step(nstep=1, stage=VEL)` once per step (the least a law outside MuJoCo needs): 1 / {k} threads",
         f"{v['batch_closed_us_per_sim_step']['1']:.2f} / {v['batch_closed_us_per_sim_step'][k]:.2f}"),
        ("the fused loop, one process, law included: µs per step", f"{v['fused_us_per_step']:.2f}"),
        (f"process pool: runs/s on 1 / {k} workers (efficiency)",
         f"{v['pool_runs_per_s']['1']:.1f} / {v['pool_runs_per_s'][k]:.1f} ({v['pool_efficiency']:.2f})"),
    ]
    return "\n".join(["| figure | value |", "|---|---|"] + [f"| {a} | {b} |" for a, b in rows])


@span("bench_video_table", "bench", TIMING)
def _(c):
    return "\n".join(["| variant | frames/s |", "|---|---|"] + [f"| {n} | {v:.1f} |" for n, v in c.bench_video])


# sweeps -----------------------------------------------------------------------------------------

def _by_eps(rows, key="schedule.rest_ratio") -> dict[float, list[dict]]:
    out: dict[float, list[dict]] = {}
    for r in rows:
        out.setdefault(r[key], []).append(r)
    return out


def _pos(r) -> float:
    v = r["settling_time_position"]
    return math.inf if v is None else v


def _stat(vals) -> str:
    fin = [v for v in vals if math.isfinite(v)]
    if len(fin) < len(vals) / 2:
        return "never"
    med, lo, hi = statistics.median(vals), min(vals), max(vals)
    return f"{med:.2f} [{lo:.2f}, {'never' if not math.isfinite(hi) else f'{hi:.2f}'}] s"


def _bound(vals) -> str:
    vals = [v for v in vals if v is not None]
    return "none" if not vals else f"{statistics.median(vals):.1f} s"


@span("rest_ratio_table", "sweeps")
def _(c):
    by = _by_eps(c.rest_ratio)
    cols = [e for e in by if any(math.isclose(e, k) for k in REST_RATIO_COLUMNS)]
    L = ["| max rest ratio ε | " + " | ".join(f"{e:g}" for e in cols) + " |", "|---|" + "---|" * len(cols),
         "| measured, median [min, max] | " + " | ".join(_stat([_pos(r) for r in by[e]]) for e in cols) + " |",
         f"| bound (26), l1 = {c.base.theory.l1:g}, l2 = {c.base.theory.l2:g} | "
         + " | ".join(_bound([r["bound_T"] for r in by[e]]) for e in cols) + " |",
         "| bound (26), best (Γ, l1, l2) | " + " | ".join(_bound([r["bound_T_best"] for r in by[e]]) for e in cols) + " |",
         "| share of the run in rest (median) | "
         + " | ".join(f"{statistics.median(r['rest_fraction'] for r in by[e]):.2f}" for e in cols) + " |"]
    return "\n".join(L)


@span("rest_ratio_monotone", "sweeps")
def _(c):
    from scipy.stats import spearmanr

    rows = c.rest_ratio
    by = _by_eps(rows)
    eps = sorted(by)
    med = [statistics.median(_pos(r) for r in by[e]) for e in eps]
    rises = sum(b > a for a, b in zip(med, med[1:]))
    seeds = sorted({r["seed"] for r in rows})
    per_seed = {s: [_pos(next(r for r in by[e] if r["seed"] == s)) for e in eps] for s in seeds}
    down = sum(b < a for v in per_seed.values() for a, b in zip(v, v[1:]))
    monotone = sum(all(b >= a for a, b in zip(v, v[1:])) for v in per_seed.values())
    fastest = [min(_pos(r) for r in by[e]) for e in eps]
    rho = spearmanr([r["schedule.rest_ratio"] for r in rows], [_pos(r) for r in rows]).statistic
    steps = len(eps) - 1
    return (f"The median position settling\n  time rises at {'every one' if rises == steps else rises} of the "
            f"{steps} steps from {eps[0]:g} to {eps[-1]:g} (Spearman ρ = {rho:.3f} over the {len(rows)}\n  runs), but "
            f"{down} of the {steps * len(seeds)} seed-wise steps go down, only {monotone} of {len(seeds)} seeds are "
            f"monotone, and the\n  fastest schedule settles in {min(fastest):.2f}–{max(fastest):.2f} s at every ε from "
            f"{eps[0]:g} to {eps[-1]:g}")


@span("rest_ratio_runs", "sweeps")
def _(c):
    return f"{len(c.rest_ratio)} runs"


@span("rest_ratio_more", "sweeps")
def _(c):
    by = _by_eps(c.rest_ratio_more)
    eps = sorted(by)  # all of them: the tail (0.96, 0.98) rises again, which the first five hide
    return (", ".join(f"{statistics.median(_pos(r) for r in by[e]):.2f}" for e in eps)
            + f" s at {eps[0]:.2f}–{eps[-1]:.2f}")


# jaco: four Kinova Jacos (scripts/jaco_study.py) ------------------------------------------------------

def _s(v) -> str:
    return "never" if v is None else f"{v:.2f} s"


@span("jaco_table", "jaco")
def _(c):
    j = c.jaco
    L = ["| case | settling x | settling ẋ | settling v̂ | final max abs e | last 1 s max abs e |", "|---|---|---|---|---|---|"]
    for name, d in (("h = qfrc_bias (compensate = \"bias\")", j["bias"]),
                    ("h = qfrc_bias − qfrc_passive (\"bias+passive\")", j["passive"]),
                    ("\"bias+passive\", friction loss zeroed", j["frictionless"])):
        L.append(f"| {name} | {_s(d['settle_x'])} | {_s(d['settle_xd'])} | {_s(d['settle_vhat'])} | "
                 f"{sci(d['final_e'])} rad | {sci(d['last_1s_e'])} rad |")
    return "\n".join(L)


@span("jaco_torque", "jaco")
def _(c):
    j = c.jaco
    return (f"{', '.join(f'{p:.0f}' for p in j['tau_peak'])} N m on joints 1-6, at t = {j['tau_peak_time']:.0f} s; "
            f"after the first second at most {max(j['tau_peak_after_1s']):.0f} N m, RMS {j['tau_rms']:.0f} N m")


@span("jaco_limits", "jaco")
def _(c):
    j = c.jaco
    (a, b), (e, f) = j["x_span"][1], j["x_span"][2]
    return (f"{sum(j['limit_hits'])} joint-limit hits (joint 2 stays in [{a:.2f}, {b:.2f}] rad, limits "
            f"[{j['limits'][1][0]:.2f}, {j['limits'][1][1]:.2f}]; joint 3 in [{e:.2f}, {f:.2f}], limits "
            f"[{j['limits'][2][0]:.2f}, {j['limits'][2][1]:.2f}]); largest constraint force {max(j['constraint_force']):.2f} N m "
            "per arm, the friction loss")


@span("jaco_sine", "jaco")
def _(c):
    L = ["| sine leader (every joint) | peak ẋ0 | peak ẍ0 | max abs (v̂ − ẋ0), t ≥ 7 s | final | "
         "max abs (x − x0), t ≥ 7 s | final |", "|---|---|---|---|---|---|---|"]
    for d in c.jaco["sines"]:
        L.append(f"| {d['amplitude']:g} rad at {d['frequency']:g} Hz | {d['speed']:.2f} rad/s | {d['acceleration']:.2f} rad/s² | "
                 f"{sci(d['est_late'])} rad/s | {sci(d['est_final'])} rad/s | {sci(d['pos_late'])} rad | {sci(d['pos_final'])} rad |")
    return "\n".join(L)


@span("jaco_speed", "jaco", TIMING)
def _(c):
    j = c.jaco
    return (f"{j['us_run']:.0f} µs per step for the four arms, against {j['us_raw']:.0f} µs of plain mj_step replaying "
            f"the same torques ({j['us_run'] / j['us_raw']:.1f}×)")


def _distinct(c) -> list[dict]:
    return list({r["run"]: r for r in c.rest_ratio + c.rest_ratio_more}.values())


@span("rest_ratio_bound", "sweeps")
def _(c):
    rows = _distinct(c)
    held = [r for r in rows if all(r[b] is None or _pos(r) <= r[b] for b in ("bound_T", "bound_T_best"))
            and (r["bound_T1"] is None or r["settling_time_estimator"] is None or r["settling_time_estimator"] <= r["bound_T1"])]
    ratio = {b: max((_pos(r) / r[b] for r in rows if r[b] is not None), default=math.nan)
             for b in ("bound_T", "bound_T_best")}
    est = max((r["settling_time_estimator"] / r["bound_T1"] for r in rows
               if r["bound_T1"] is not None and r["settling_time_estimator"] is not None), default=math.nan)
    head = f"in all {len(rows)}" if len(held) == len(rows) else f"in {len(held)} of the {len(rows)}"
    return (f"{head} distinct generated-schedule runs wherever it exists: the position\n  settles within at most "
            f"{ratio['bound_T']:.3f} of (26) with the paper's l1, l2 and {ratio['bound_T_best']:.3f} of the best (26), "
            f"the\n  estimator (1e-6) within at most {est:.3f} of T1")


@span("rest_ratio_fails", "sweeps")
def _(c):
    rows = _distinct(c)
    top = max(r["schedule.rest_ratio"] for r in rows)
    settled = sum(r["settling_time_position"] is not None for r in rows)
    at_top = [r for r in rows if r["schedule.rest_ratio"] == top]
    est = sum(r["settling_time_estimator"] is not None for r in at_top)
    where = (f"nowhere up to ε = {top:g} (all {len(rows)} runs\n  within 1e-2 rad by {c.base.sim.t_final:g} s"
             if settled == len(rows) else f"in {len(rows) - settled} of {len(rows)} runs up to ε = {top:g} ("
             f"the others\n  within 1e-2 rad by {c.base.sim.t_final:g} s")
    return (f"{where}; the estimator reaches 1e-6 in {est} of {len(at_top)} at {top:g}), because only one cycle\n"
            f"  needs to rest that much: the share of rest stays ≤ {max(r['rest_fraction'] for r in rows):.2f}")


@span("periodic_table", "sweeps")
def _(c):
    pr, th = c.periodic, c.theory
    L = ["| cycle P | synchronizes up to | not synchronized at | theory, any (Γ, l1, l2) | "
         f"theory, l1 = {th.l1:g}, l2 = {th.l2:g} |", "|---|---|---|---|---|"]
    for P in PERIODS:
        eps = pr["_eps"]
        ok = [e for e in eps if pr[P, e]["complete"] and (pr[P, e]["final_position_error"] or math.inf) <= SYNCHRONIZED]
        first_bad = next((e for e in eps if e not in ok), None)
        up_to = max((e for e in ok if first_bad is None or e < first_bad), default=None)
        if first_bad is None:
            bad = "—"
        else:
            r = pr[P, first_bad]
            diverges = next((e for e in eps if e >= first_bad and not pr[P, e]["complete"]), None)
            bad = (f"{first_bad:g} (" + (f"{g(r['final_position_error'])} rad at 60 s" if r["complete"] else "diverges")
                   + (f"; diverges from {diverges:g}" if diverges is not None and diverges != first_bad else "") + ")")
        L.append(f"| {P:g} s | {'none' if up_to is None else f'{up_to:g}'} | {bad} | {th.epsilon_max_feasible:.3f} | "
                 f"{th.epsilon_tolerable:.3f} |")
    return "\n".join(L)


def _stopped_at(err: str | None) -> str:
    m = re.search(r"t = ([\d.]+) ?s", err or "")
    return f" at {float(m.group(1)):.1f} s" if m else ""


@span("periodic_exact", "sweeps")
def _(c):
    pe = c.periodic_exact
    parts = []
    for e, r in pe.items():
        if r["complete"] and r["settling_time_position"] is not None:
            parts.append(f"at {e:.2f} positions settle in {r['settling_time_position']:.1f} s")
        elif r["complete"]:
            parts.append(f"at {e:.2f} the error is {g(r['final_position_error'], 1)} rad at 60 s")
        else:
            parts.append(f"at {e:.2f} the run diverges{_stopped_at(r['error'])}")
    return "; ".join(parts)


@span("contradiction", "sweeps")
def _(c):
    k = c.contradiction
    th = k["theory"]
    return (f"ε = 0.8 < {th.epsilon_max_feasible:.3f} meets C1–C5\nwith l1 = {th.bound_T_best_l1:.3g}, "
            f"l2 = {th.bound_T_best_l2:.2g} and (26) promises synchronization by {th.bound_T_best:.1f} s, yet the "
            f"position\nerror is still {k['final']:.3g} rad at 200 s ({k['final_fine']:.3g} rad at dt = 2e-4: not a "
            f"discretization effect)")


@span("contradiction_jump", "sweeps")
def _(c):
    k = c.contradiction
    return (f"×{k['V_after'] / k['V_before']:.0f} at t = {k['t_jump']:.0f} s: {k['V_before']:.2g} → "
            f"{k['V_after']:.0f}")


@span("periodic_summary", "sweeps")
def _(c):
    th, pe, pr = c.theory, c.periodic_exact, c.periodic

    def bracket(ok_of, eps):
        bad = next((e for e in eps if not ok_of(e)), None)
        ok = [e for e in eps if ok_of(e) and (bad is None or e < bad)]
        return f"between {max(ok):g} and {bad:g}" if ok and bad is not None else "?"

    exact = bracket(lambda e: pe[e]["complete"] and pe[e]["settling_time_position"] is not None, list(pe))
    layer = bracket(lambda e: pr[2.0, e]["complete"] and (pr[2.0, e]["final_position_error"] or math.inf) <= SYNCHRONIZED,
                    pr["_eps"])
    return (f"{th.epsilon_max_feasible:.3f} ({exact} with the\nexact law, {layer} with the boundary layer), and the "
            f"paper's own {th.epsilon_tolerable:.3f}")


@span("periodic_runs", "sweeps")
def _(c):
    return f"{c.periodic['_runs']} runs"


# -- markers --------------------------------------------------------------------------------------

INLINE = re.compile(r"<!-- num:([\w]+) -->(.*?)<!-- /num -->", re.S)
BLOCK = re.compile(r"<!-- begin:([\w]+) -->\n(.*?)\n?<!-- end:\1 -->", re.S)


@dataclass(frozen=True)
class Drift:
    name: str
    said: str
    new: str
    tol: str

    def __str__(self) -> str:
        return f"{self.name}: README says {self.said!r}, now {self.new!r} (allowed: {self.tol})"


def markers(text: str) -> list[tuple[str, str, re.Match]]:
    """(name, content, match) of every marked span in ``text``."""
    out = [(m.group(1), m.group(2), m) for m in INLINE.finditer(text)]
    out += [(m.group(1), m.group(2), m) for m in BLOCK.finditer(text)]
    return out


# -- the figures in docs/ that the README shows, regenerated with --write -------------------------

def _paper_figure(name: str):
    def make(c: Ctx, out: Path) -> Path:
        paper_figures(c.paper.trajectory, c.paper.metrics["rest_intervals"], out)
        return out / name
    return make


def _rest_ratio_figure(c: Ctx, out: Path) -> Path:
    sweep_figures(c.rest_ratio, [parse_vary(REST_RATIO)], out)
    return out / "settling_time.png"


# docs/<file> -> (group, function writing it into a folder and returning its path there)
def _bench_json(ctx: Ctx, tmp: Path) -> Path:
    """docs/bench.json: the whole `fts-mj bench` object the bench tables were made from."""
    import json

    out = tmp / "bench.json"
    out.write_text(json.dumps(ctx.bench, indent=2) + "\n", encoding="utf-8")
    return out


FIGURES: dict[str, tuple[str, Callable[[Ctx, Path], Path]]] = {
    "bench.json": ("bench", _bench_json),
    "fig3_estimator.png": ("run", _paper_figure("fig3_estimator.png")),
    "fig4_position.png": ("run", _paper_figure("fig4_position.png")),
    "fig5_velocity.png": ("run", _paper_figure("fig5_velocity.png")),
    "rest_ratio_settling.png": ("sweeps", _rest_ratio_figure),
}


def write_figures(ctx: Ctx, groups) -> list[Path]:
    """Regenerate the docs/ figures of ``groups`` from the same runs as the numbers."""
    import shutil

    from fts_mj.atomic import atomic_path

    written = []
    with tempfile.TemporaryDirectory(prefix="readme_figures.") as tmp:
        for name, (group, make) in FIGURES.items():
            if group in groups:
                made = make(ctx, Path(tmp))
                with atomic_path(ROOT / "docs" / name) as part:
                    shutil.copyfile(made, part)
                written.append(ROOT / "docs" / name)
    return written


def selected(groups, *, timing: bool = True) -> list[str]:
    return [n for n, s in SPANS.items() if s.group in groups and (timing or s.tol.kind == "exact")]


def compare(name: str, said: str, new: str) -> list[Drift]:
    """The drifts between the README's text of span ``name`` and the fresh one."""
    tol = SPANS[name].tol
    if NUM.sub("#", said).split() != NUM.sub("#", new).split():
        return [Drift(name, said.strip(), new.strip(), "the words differ")]
    out = []
    for a, b in zip(NUM.findall(said), NUM.findall(new)):
        if not tol.ok(a, b):
            out.append(Drift(name, a, b, str(tol)))
    return out


def check(text: str, ctx: Ctx, groups, *, timing: bool = True) -> list[Drift | str]:
    """Every drift of the README ``text`` (and every span missing or unknown) for ``groups``."""
    found = markers(text)
    problems: list[Drift | str] = [f"unknown marker {n!r}" for n, _, _ in found if n not in SPANS]
    names = selected(groups, timing=timing)
    seen = {n for n, _, _ in found}
    problems += [f"{n}: no marker in the README" for n in names if n not in seen]
    for name, said, _ in found:
        if name in names:
            try:
                new = SPANS[name].make(ctx)
            except fts_mj.FtsMjError as exc:  # e.g. no OpenGL library for the video group
                problems.append(f"{name}: not computed: {exc}")
                continue
            problems += compare(name, said, new)
    return problems


def rewrite(text: str, ctx: Ctx, groups, *, timing: bool = True) -> str:
    names = set(selected(groups, timing=timing))

    def make(name):
        try:
            return SPANS[name].make(ctx)
        except fts_mj.FtsMjError as exc:  # e.g. no OpenGL library for the video group
            print(f"{name}: not computed, left as it was: {exc}", file=sys.stderr)
            return None

    def inline(m):
        new = make(m.group(1)) if m.group(1) in names else None
        return m.group(0) if new is None else f"<!-- num:{m.group(1)} -->{new}<!-- /num -->"

    def block(m):
        n = m.group(1)
        new = make(n) if n in names else None
        return m.group(0) if new is None else f"<!-- begin:{n} -->\n{new}\n<!-- end:{n} -->"

    return BLOCK.sub(block, INLINE.sub(inline, text))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--check", action="store_true", help="compare the README's numbers with fresh ones; exit 1 on drift")
    mode.add_argument("--write", action="store_true", help="rewrite the README's marked spans with fresh numbers")
    ap.add_argument("--only", help=f"comma-separated groups of {','.join(GROUPS)} (default: all)")
    ap.add_argument("--quick", action="store_true", help=f"the groups {','.join(QUICK)} (no sweeps, no bench)")
    ap.add_argument("--no-timing", action="store_true", help="skip the machine-dependent spans (timings, sizes)")
    ap.add_argument("--readme", type=Path, default=README, help="the README to check or rewrite (default: the repo's)")
    ap.add_argument("--workers", type=int, default=None, help="sweep processes (default: all cores)")
    ap.add_argument("--progress", action="store_true", help="progress bars for sweeps and videos")
    a = ap.parse_args(argv)
    if a.only and a.quick:
        ap.error("--only and --quick exclude each other")
    groups = QUICK if a.quick else tuple(GROUPS if not a.only else a.only.split(","))
    bad = [x for x in groups if x not in GROUPS]
    if bad:
        ap.error(f"--only: unknown group(s) {', '.join(bad)}; the groups are {', '.join(GROUPS)}")
    warnings.simplefilter("ignore", fts_mj.TheoryWarning)  # the paper's schedule is outside Theorem 2: known
    ctx = Ctx(workers=a.workers, progress=a.progress)
    text = a.readme.read_text(encoding="utf-8")
    t0 = time.perf_counter()
    if a.write:
        rewrite(text, ctx, groups, timing=not a.no_timing)  # computes (and caches) every value: minutes
        # the README may have been edited meanwhile: rewrite the spans of what it says now
        text = a.readme.read_text(encoding="utf-8")
        new = rewrite(text, ctx, groups, timing=not a.no_timing)
        if new != text:
            a.readme.write_text(new, encoding="utf-8")
        figures = write_figures(ctx, groups) if a.readme == README else []
        print(f"{a.readme}: {'rewritten' if new != text else 'unchanged'} ({', '.join(groups)}; "
              f"{time.perf_counter() - t0:.0f} s); {len(figures)} figures in docs/ regenerated")
        return 0
    problems = check(text, ctx, groups, timing=not a.no_timing)
    for p in problems:
        print(p)
    n = len(selected(groups, timing=not a.no_timing))
    print(f"{n} spans of {', '.join(groups)} checked in {time.perf_counter() - t0:.0f} s: "
          + ("all within tolerance" if not problems else f"{len(problems)} drifted"))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
