"""Every number the documentation quotes, as results files, and the checker that keeps them true.

The documentation quotes no measured figure by hand: each is a *span* (a phrase, or a whole
Markdown table) that a study computes here through fts_mj's API (simulate, the theory, the
dynamics report, the video writer, the sweep machinery, the benchmark) and stores in a results
file ``<group>.json`` (:mod:`fts_mj.studies.results`); the pages render it with the ``{res}``
role or the ``{results-table}`` directive (``docs/_ext/fts_docs.py``).

    python -m fts_mj.studies.numbers --check                     # from the stored results: no rerun
    python -m fts_mj.studies.numbers --check --rerun --quick     # recompute, compare with the stored
    python -m fts_mj.studies.numbers --write --only run --out DIR  # compute, write DIR/run.json

``--check`` alone reads ``results/`` and the pages: every span a page names exists, every stored
span is quoted somewhere, and no page quotes a measured-looking number outside a span (exit 1
naming each). ``--rerun`` also recomputes the selected groups and compares each span with its
stored text: the words must be the same (a "never" where a time was is a drift) and each
number within its tolerance:

  exact   deterministic physics and theory: relative 1e-3, or one unit in the last digit
          printed (a value next to a rounding boundary may flip), or an absolute floor for
          rounding-level quantities (stated per span, e.g. 1e-13 for M differences)
  timing  wall times, steps/s, frames/s, speed-up ratios, and the whole benchmark table
          (its peak memory included): within a factor 2
  size    video file sizes: within +-50%

``--write`` writes into its own ``--out`` folder, never into the repository's ``results/``
unless that folder is named (a maintainer refreshing the committed results, then reviewing the
diff; the README's span blocks are then rewritten from them, as ``--render`` does). Groups
(``--only``): run (the paper's run, the phi-dot treatments, the implicit law's peak), theory,
dynamics, dt (the dt sweep, 10 runs), video (four renders of the paper's video and a profile of its frames), sweeps (the
300 + 200 run rest-ratio sweeps, 45 + 5 periodic runs of 60 s and two 200 s runs, cached under
``--cache`` and resumed like any sweep; many minutes), bench (fts-mj bench, its feature table,
scripts/bench_video.py, scripts/batch_vs_pool.py; minutes), jaco (fts_mj/studies/jaco.py),
robustness (fts_mj/studies/robustness.py, about 40 runs), links (fts_mj/studies/links.py,
about 150 runs; the longest after sweeps and compare), compare
(fts_mj/studies/compare_laws.py, 240 runs cached under ``--cache`` and 6 more; two thirds of them
on the per-agent law runtime, the longest of all), chattering
(fts_mj/studies/chattering.py, 19 runs), profile (``fts-mj bench --profile``, fts_mj/studies/profile.py:
where a closed-loop step's time goes in three scenes; minutes). ``--quick`` is every group but sweeps, bench, links and
compare; ``--no-timing`` leaves out the machine-dependent spans (timing, size).

The studies whose runs take long store their figures as the data of their results file
(:data:`STORED`): ``--from-data DIR`` renders their spans from DIR's files instead of rerunning
them (after rewording a span, or to check one against the stored data), keeping each file's
stamp. While such a study runs, its figures are also kept in ``<cache>/data/`` as soon as they
are computed, so that a span that fails to render loses no run.

``--render`` rewrites the README's span blocks (``<!-- numbers: results/FILE span=NAME -->``,
:data:`SPAN_BLOCK`) from the stored results: the README is read on GitHub, where no role is
rendered, so it carries the span's text itself, and ``--check`` fails when that text is not the
stored one.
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
from fts_mj.api import simulate
from fts_mj.errors import FtsMjError, OutputError, TheoryWarning
from fts_mj.scenario import load_scenario
from fts_mj.studies.bench import run_benchmark
from fts_mj.studies.jaco import compute as jaco_compute
from fts_mj.studies.periodic import periodic
from fts_mj.studies import chattering as chattering_study
from fts_mj.studies import compare_laws as compare_study
from fts_mj.studies import links as links_study
from fts_mj.studies.robustness import FACTORS as ROBUSTNESS_FACTORS
from fts_mj.studies.robustness import compute as robustness_compute
from fts_mj.studies.robustness import compute_variants as robustness_variants
from fts_mj.studies.results import load_results, load_spans, repository_results, write_results
from fts_mj.studies.dynamics import compute_report
from fts_mj.studies.sweep import Vary, parse_vary, plan, results_rows, run_sweep, sweep_figures
from fts_mj.analysis.plots import paper_figures
from fts_mj.analysis.theory import analyse
from fts_mj.media.video import frame_times, run_span, write_video

ROOT = Path(__file__).resolve().parent.parent.parent  # the repository (scripts/, docs/, results/)
GROUPS = ("run", "theory", "dynamics", "dt", "video", "sweeps", "bench", "jaco", "robustness", "links", "compare",
          "chattering", "profile")
QUICK = ("run", "theory", "dynamics", "dt", "video", "jaco", "robustness", "chattering")
# group -> the Ctx figures stored as its results file's data (what --from-data renders the spans from)
STORED = {"video": ("videos", "video_profile"), "bench": ("bench", "batch_vs_pool", "bench_video"), "robustness": ("robustness", "robustness_variants"), "links": ("links",),
          "compare": ("compare",), "chattering": ("chattering",), "profile": ("profile", "compile_profile")}

# -- tolerances -------------------------------------------------------------------------------

EXACT_REL = 1e-3
TIMING_FACTOR = 2.0
SIZE_REL = 0.5


@dataclass(frozen=True)
class Tol:
    """The tolerance of a span: its kind (exact, timing, size) and an optional absolute floor."""

    kind: str  # "exact" | "timing" | "size"
    abs_floor: float = 0.0  # numbers this close are equal (exact: rounding-level quantities; timing:
    # differences of timings, whose noise is that of the terms, not a fraction of the difference)

    def ok(self, said: str, new: str) -> bool:
        """Whether the number ``new`` (as printed) is within this tolerance of the stored ``said``."""
        a, b = _value(said), _value(new)
        if a == b:
            return True
        if self.kind == "timing":
            return (a > 0 and b > 0 and max(a, b) / min(a, b) <= TIMING_FACTOR) or abs(a - b) <= self.abs_floor
        if self.kind == "size":
            return abs(a - b) <= SIZE_REL * abs(b)
        # one unit in the last printed digit absorbs a rounding flip, but not where that unit is
        # a tenth of the value or more: "joint 1" against "joint 2" is not rounding
        digit = max((d for d in (_last_digit(said), _last_digit(new)) if d < 0.1 * max(abs(a), abs(b))), default=0.0)
        return abs(a - b) <= max(EXACT_REL * abs(b), digit, self.abs_floor)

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
    """A settling time [s] as printed: '6.50 s', or 'never' for None (the word, not 'never s')."""
    return "never" if v is None else f"{v:.{digits}f} s"


def minus(s: str) -> str:
    """``s`` with hyphens as minus signs (−0.170)."""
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


def _script(name: str, *args: str) -> str:
    """The stdout of ``scripts/<name>``; a failed script is an OutputError naming its last line of
    stderr (so that one benchmark script without, say, an OpenGL library costs its own spans only)."""
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / name), *args], capture_output=True, text=True)
    if done.returncode != 0:
        why = (done.stderr.strip().splitlines() or [f"exit status {done.returncode}"])[-1]
        raise OutputError(f"scripts/{name} failed: {why}")
    return done.stdout


class Ctx:
    """Every computation a span may need, each done once on first use."""

    def __init__(self, *, workers: int | None = None, progress: bool = False, cache: Path | None = None,
                 bench: dict | None = None, stored: dict | None = None):
        self.workers, self.progress = workers, progress
        self.cache = Path("runs/numbers-cache") if cache is None else Path(cache)  # the sweeps' resumable runs
        self.base = load_scenario()
        # figures computed before (name -> value, as a results file's data holds them): each stands
        # in for its cached property, so the spans are rendered from it and nothing is rerun
        for name, value in (stored or {}).items():
            self.__dict__[name] = value
        if bench is not None:  # a stored `fts-mj bench` object instead of a fresh benchmark
            self.__dict__["bench"] = bench

    def _sim(self, over=None):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TheoryWarning)
            return simulate(self.base.replace(over or {}))

    @cached_property
    def paper(self):
        """The paper's run (a Result)."""
        return self._sim()

    @cached_property
    def wall(self) -> tuple[float, float]:
        """Best of three: (seconds, steps/s) of the paper's run (the first run compiles the kernel)."""
        self.paper  # noqa: B018
        best = min((self._sim() for _ in range(3)), key=lambda r: r.metrics["wall_time_s"])
        return best.metrics["wall_time_s"], best.metrics["steps_per_second"]

    @cached_property
    def implicit(self):
        """The paper's run with the implicit discretization (a Result)."""
        return self._sim({"controller.discretization": "implicit"})

    @cached_property
    def treatments(self) -> dict:
        """Treatment name -> the metrics of the paper's run under that φ̇ treatment, plus the
        largest velocity error [rad/s] and |τ| [N m] after 12 s."""
        out = {}
        for name, over in TREATMENTS:
            r = self.paper if not over else self._sim(over)
            late = r.trajectory.t > 12.0
            out[name] = {**r.metrics, "late_velocity_error": float(r.trajectory.velocity_error[late].max()),
                         "late_max_abs_torque": float(np.abs(r.trajectory.tau[late]).max())}
        return out

    @cached_property
    def theory(self):
        """The paper's theory (a TheoryReport)."""
        return analyse(self.base)

    @cached_property
    def theory_path(self):
        """The theory on the path 1-2-3-4 instead of the ring."""
        return analyse(self.base.replace({"network.topology": "path"}))

    @cached_property
    def dynamics(self) -> dict:
        """The dynamics audit's report (fts_mj.studies.dynamics.compute_report)."""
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
        """The paper's whole video made by ``write_video``: at 640x480 with the tuned renderer and
        then the reference one (MuJoCo's defaults, each frame written before the next), at
        1280x720 (``fts-mj video``'s default, 4x MSAA) and at 1280x720 without MSAA. Each:
        frames, bytes, wall seconds, CPU seconds of this process and of ffmpeg (its child), and
        the 1-minute load average before and after (the machine is shared)."""
        import os

        traj = self.paper.trajectory
        out = {}
        with tempfile.TemporaryDirectory(prefix="readme_numbers.") as tmp:
            for name, kw in (("vga", {"width": 640, "height": 480}),
                             ("vga_reference", {"width": 640, "height": 480, "reference": True}),
                             ("hd", {}), ("hd_msaa0", {"samples": 0})):
                load, before = os.getloadavg()[0], os.times()
                info = write_video(self.base, traj, Path(tmp) / f"{name}.mp4", progress=self.progress, **kw)
                after = os.times()
                out[name] = {"frames": info.frames, "bytes": info.size_bytes, "seconds": info.wall_s,
                             "cpu_s": after.user - before.user + after.system - before.system,
                             "ffmpeg_cpu_s": (after.children_user - before.children_user
                                              + after.children_system - before.children_system),
                             "load": [load, os.getloadavg()[0]]}
        return out

    @cached_property
    def video_profile(self) -> dict:
        """The JSON of scripts/profile_video.py --frames 150: ms of CPU per frame in each stage,
        tuned and reference (fts_mj/media/profile.py)."""
        import json

        return json.loads(_script("profile_video.py", "--json", "--frames", "150"))

    @cached_property
    def bench(self) -> dict:
        """The `fts-mj bench` object, best of 5 (or the stored one given to Ctx)."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TheoryWarning)
            return run_benchmark(repeats=5)  # the best of 5: other jobs share this machine

    @cached_property
    def profile(self) -> dict:
        """The per-step profiles of `fts-mj bench --profile` (fts_mj.studies.profile.profile_cases)."""
        from fts_mj.studies.profile import profile_cases

        return profile_cases(repeats=3)

    @cached_property
    def compile_profile(self) -> dict:
        """Where a cold first run's compile goes (fts_mj.studies.compile_profile: the paper's chunk
        compiled on an empty cache in a child process, at numba's default level and at NUMBA_OPT=0)."""
        from fts_mj.studies.compile_profile import compile_profile

        return compile_profile()

    @cached_property
    def batch_vs_pool(self) -> dict:
        """The JSON of scripts/batch_vs_pool.py: mujoco.batch.Batch against the process pool."""
        import json

        return json.loads(_script("batch_vs_pool.py"))

    @cached_property
    def bench_video(self) -> list[tuple[str, float]]:
        """(variant, frames/s) from scripts/bench_video.py --repeat 3."""
        out = _script("bench_video.py", "--repeat", "3")
        rows = []
        for line in out.splitlines():
            m = re.match(r"\s+(.+?)\s+([\d.]+) frames/s$", line)
            if m:
                rows.append((m.group(1), float(m.group(2))))
        return rows

    def _sweep(self, name: str, base, varies: list[Vary], seeds: int) -> list[dict]:
        specs = plan(base, varies, seeds)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TheoryWarning)
            result = run_sweep(specs, self.cache / name, workers=self.workers, progress=self.progress)
        return results_rows(result, varies)

    @cached_property
    def rest_ratio(self) -> list[dict]:
        """The rows of the rest-ratio sweep (300 runs, cached under the cache folder)."""
        return self._sweep("rest-ratio", self.base, [parse_vary(REST_RATIO)], SEEDS)

    @cached_property
    def rest_ratio_more(self) -> list[dict]:
        """The rows of the rest-ratio sweep continued to 0.98 (200 runs)."""
        return self._sweep("rest-ratio-more", self.base, [parse_vary(REST_RATIO_MORE)], SEEDS)

    @cached_property
    def periodic_exact(self) -> dict:
        """eps -> sweep row, periodic schedules of P = 2 s, the exact law, 60 s."""
        base = self.base.replace({"sim.t_final": 60.0})
        cases = {repr(periodic(e, 2.0, 60.0)): e for e in PERIODIC_EXACT_EPS}
        vary = Vary("schedule.rest_intervals", tuple(periodic(e, 2.0, 60.0) for e in PERIODIC_EXACT_EPS))
        rows = self._sweep("periodic-exact", base, [vary], 1)  # sorted by the lists' repr, not by eps
        by_eps = {cases[repr(r["schedule.rest_intervals"])]: r for r in rows}
        return {e: by_eps[e] for e in PERIODIC_EXACT_EPS}

    @cached_property
    def contradiction(self) -> dict:
        """P = 1 s, eps = 0.8, exact law, 200 s (and at dt = 2e-4): the run the theorem mispredicts."""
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
        """fts_mj/studies/jaco.py's figures (four Jacos, 10 s: compensation, friction, sine leaders, speed)."""
        return jaco_compute()

    @cached_property
    def robustness(self) -> dict:
        """fts_mj/studies/robustness.py's runs: factor -> [(value, seed, outcome), ...]."""
        return robustness_compute(self.base)

    @cached_property
    def robustness_variants(self) -> dict:
        """fts_mj/studies/robustness.py's two payload variants: name -> outcome."""
        return robustness_variants(self.base)

    def _kept(self, group: str, name: str, value):
        """``value``, also kept as the data of ``<cache>/data/<group>.json`` (a results file with
        no spans): a long study's figures survive a span that fails to render (``--from-data``)."""
        write_results(self.cache / "data", group, {}, data={name: _plain(value)})
        return value

    @cached_property
    def links(self) -> list[dict]:
        """fts_mj/studies/links.py's runs (3 seeds, 15 s): one row per (case, seed)."""
        return self._kept("links", "links", links_study.compute(workers=self.workers or 2))

    @cached_property
    def compare(self) -> dict:
        """fts_mj/studies/compare_laws.py's comparison (240 runs, resumed under the cache folder)."""
        return self._kept("compare", "compare", compare_study.compute(self.cache / "compare", workers=self.workers,
                                                                      progress=self.progress))

    @cached_property
    def chattering(self) -> dict:
        """fts_mj/studies/chattering.py's runs: dt x treatment, the implicit orbit, where it fails."""
        return self._kept("chattering", "chattering", chattering_study.compute(self.base))

    @cached_property
    def periodic(self) -> dict:
        """(P, eps) -> sweep row of the periodic schedules, boundary layer, 60 s."""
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
    """How a span is made: its study group, its tolerance, the function of a Ctx that prints it."""

    group: str
    tol: Tol
    make: Callable[[Ctx], str]


SPANS: dict[str, Span] = {}


def span(name: str, group: str, tol: Tol = EXACT):
    """Decorator: register the function as the maker of span ``name`` of ``group``."""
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


def _peak(r) -> str:
    """Where a run's largest |τ| is: 't = 0.111 s (agent 4, joint 1, ...)', 1-based as in the paper."""
    tau = np.abs(r.trajectory.tau)
    k, i, j = np.unravel_index(int(tau.argmax()), tau.shape)
    t = float(r.trajectory.t[k])
    rests = r.metrics["rest_intervals"]
    where = ("inside the first communication interval" if rests and t < rests[0][0] else
             "during a rest" if any(a <= t < b for a, b in rests) else "while communicating")
    return f"t = {t:.3f} s (agent {i + 1}, joint {j + 1}, {where})"


@span("res_torque_peak", "run")
def _(c):
    return f"{c.paper.metrics['max_abs_torque']:.1f} N·m at {_peak(c.paper)}"


@span("res_first_tick_torque", "run")
def _(c):  # the law's first commands (log_every = 1: row 0 is the first tick)
    return f"{float(np.abs(c.paper.trajectory.tau[0]).max()):.1f} N·m"


@span("implicit_peak", "run")
def _(c):
    return f"{c.implicit.metrics['max_abs_torque']:.0f} N·m at {_peak(c.implicit)}"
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


@span("readings_lambda_path", "theory")
def _(c):
    return f"{c.theory_path.lambda_min_H:.5f}"


@span("readings_cycle_ratios", "theory")
def _(c):
    return ", ".join(f"{v:.4g}" for v in c.paper.metrics["rest_ratios"])


@span("readings_limsup", "theory")
def _(c):  # the lim sup read literally: the schedule communicates for good after 6.3 s, so epsilon = 0
    r = analyse(c.base.replace({"schedule.rest_intervals": []}))
    return f"T1 = {r.bound_T1:.2f} s and (26) = {r.bound_T:.2f} s"


@span("readings_T1", "theory")
def _(c):
    return f"T1 = {c.theory.bound_T1:.2f} s"


@span("readings_T1_error", "theory")
def _(c):
    return f"T1 = {analyse(c.base, v0_variable='error').bound_T1:.1f} s"


@span("readings_eps_max", "theory")
def _(c):
    return f"{c.theory.epsilon_max_feasible:.5f}"


@span("readings_periodic_l1_l2", "theory")
def _(c):  # the theory of the P = 1 s, eps = 0.8 periodic schedule of the sweeps group (nothing simulated)
    th = analyse(c.base.replace({"sim.t_final": 200.0, "schedule.rest_intervals": periodic(0.8, 1.0, 200.0)}))
    return f"l1 = {th.bound_T_best_l1:.3g}, l2 = {th.bound_T_best_l2:.2g}"


@span("implicit_residual", "run")
def _(c):  # the implicit law's velocity error over the last 3 s of the paper's run (dt = 1 ms)
    tr = c.implicit.trajectory
    return f"{sci(float(tr.velocity_error[tr.t >= tr.t[-1] - 3.0].max()))} rad/s"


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


# The separation of the two runs is rounding amplified by the non-Lipschitz sig: its size moved
# from 1.6e-3 to 6.3e-4 rad between machines and builds, and whether it crosses 1e-3 rad at all
# with it. What is stable is the order of magnitude, so the span states the largest difference
# and is checked against a bound (absolute 5e-3 rad), not to its digits.
@span("trajectories_rounding", "dynamics", Tol("exact", abs_floor=0.5))
def _(c):
    tr = c.dynamics["_trajectory"]
    above = np.flatnonzero(tr["dx"] > 1e-12)
    t_round = float(tr["t"][above[0]]) if len(above) else float(tr["t"][-1])
    return f"until {t_round:.1f} s"


@span("trajectories_separation", "dynamics", Tol("exact", abs_floor=5e-3))
def _(c):
    s = c.dynamics["trajectory"]
    return f"{sci(s['max_position_difference_rad'])} rad"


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
_video_spans("vga_reference", "_vga_reference")
_video_spans("hd_msaa0", "_msaa0")


def _cpu_ms(v: dict) -> float:
    """[ms] CPU per frame of a made video: this process's and ffmpeg's."""
    return 1e3 * (v["cpu_s"] + v["ffmpeg_cpu_s"]) / v["frames"]


@span("video_vga_cpu", "video", TIMING)
def _(c):
    v, r = c.videos["vga"], c.videos["vga_reference"]
    return (f"{_cpu_ms(v):.0f} ms of CPU a frame ({1e3 * v['ffmpeg_cpu_s'] / v['frames']:.0f} ms of it in ffmpeg), "
            f"against {_cpu_ms(r):.0f} ms")


@span("video_vga_load", "video", TIMING)
def _(c):
    loads = [x for k in ("vga", "vga_reference") for x in c.videos[k]["load"]]
    return f"{min(loads):.1f} to {max(loads):.1f}"


@span("video_vga_limit", "video", TIMING)
def _(c):  # two cores and nothing else running: the CPU a frame costs, spread over both
    return f"{2000 / _cpu_ms(c.videos['vga']):.0f} frames/s"


@span("video_vga_speedup", "video", TIMING)
def _(c):
    v, r = c.videos["vga"], c.videos["vga_reference"]
    return f"{(v['frames'] / v['seconds']) / (r['frames'] / r['seconds']):.1f}×"


@span("video_profile_table", "video", TIMING)
def _(c):
    p = c.video_profile
    t, r = p["tuned"], p["reference"]
    what = {"scene": "scene update: `mj_forward`, `mjv_updateScene`, ghost, links",
            "submit": "`mjr_render`: MuJoCo's OpenGL calls, llvmpipe's vertex work and binning",
            "rasterise": "`glFinish`: llvmpipe rasterising and shading, 4 samples a pixel",
            "read": "`mjr_readPixels`: multisample resolve and read-back",
            "compose": "the part drawn pasted into the baked background",
            "hud": "HUD and labels (numpy)",
            "encode": "ffmpeg: RGB to YUV 4:2:0 and x264 (veryfast, CRF 23)"}
    rows = [f"| {what[k]} | {t['ms'][k]:.1f} | {r['ms'][k]:.1f} |" for k in what]
    return "\n".join([f"| stage of a {t['width']}x{t['height']} frame | tuned [ms of CPU] | reference [ms of CPU] |",
                       "|---|---|---|", *rows, f"| **all** | **{t['total_ms']:.1f}** | **{r['total_ms']:.1f}** |"])


@span("video_profile_rect", "video", TIMING)
def _(c):  # the moving rectangle: a fixed fraction of the frame for a given scene and size
    return f"{c.video_profile['tuned']['rect']:.0%}"


# bench ------------------------------------------------------------------------------------------

# The benchmark's rows, each a function of (the bench object, the Ctx) giving (figure, value,
# target). A row whose figures the object lacks (an older bench, or one another change has not
# added yet) raises KeyError and is left out: the table shows what the object has. Top-level
# figures no row names are listed after them under their own keys (BENCH_SHOWN says which are named).
def _bench_rows(b: dict, c) -> list:
    sc = b["scaling"] if "scaling" in b else {}
    ns = list(sc)
    dt = c.base.sim.dt

    def scipy_row():
        return (f"paper's closed loop for {b['horizon_s']:g} s: scipy `solve_ivp` RK45 (rtol 1e-6, atol 1e-8, consistent "
                "analytic model, same law)", f"{b['scipy_rk45_s']:.1f} s ({thousands(b['scipy_rk45_rhs_calls'], 6)} right-hand sides)"
                + ("" if b["scipy_rk45_finished"] else ", stopped unfinished"), "")

    def memory_row():
        mem = b["peak_memory"]
        return (f"N = {mem['n_agents']}, {mem['steps'] * dt:g} s at dt = {dt * 1e3:g} ms: peak memory (fresh process)",
                f"**{mem['peak_memory_mb']:.0f} MiB** ({mem['wall_time_s']:.1f} s wall)", "≤ 4 GiB")

    def video_row():
        v = b["video"]  # a KeyError (no figure in an older bench object) leaves the row out
        return (f"the paper's video, {v['frames']} frames at {v['width']}x{v['height']}, render + encode: "
                "frames/s before the renderer was tuned / now", f"{v['reference_frames_per_s']:.1f} / "
                f"**{v['frames_per_s']:.1f}**", "≥ 30")

    def sweep_row():
        sw = b["sweep_efficiency"]
        return (f"sweep of {sw['runs']} runs on {sw['workers']} workers: the runs' loop time / (wall time × workers)"
                if "loop_s" in sw else f"sweep: runs/s on {sw['workers']} workers / ({sw['workers']} × one worker)",
                f"**{sw['efficiency']:.2f}**", "≥ 0.8")

    def first_run_rows():
        f = b["first_run"]  # a KeyError (an older bench object) leaves the rows out
        return [("first `fts-mj run --no-video`, empty numba cache: end to end (of which compiling)",
                 f"**{f['cold_s']:.1f} s** ({f['cold_compile_s']:.1f} s)", "≤ 10 s"),
                ("the same, warm cache (second process)", f"**{f['warm_s']:.1f} s**", "≤ 3 s"),
                # the floor no split of the warm run's work over the cores goes below
                (f"its CPU time, its own process's and its figure worker's (/ the {b['machine']['cpus']} cores: "
                 "the least wall time any split of that work could take)",
                 f"{f['warm_cpu_s']:.1f} s ({f['warm_cpu_s'] / b['machine']['cpus']:.2f} s)", ""),
                ("`fts-mj warmup`, empty cache", f"{f['warmup_s']:.1f} s", "")]

    return [
        lambda: ("native stepping, paper's 4-arm scene (`mj_step(m, d, nstep)`)", f"{thousands(b['native_steps_per_s'])} steps/s", ""),
        lambda: ("closed loop, paper's scenario (fused loop: controller, gate, logging, checks)",
                 f"{thousands(b['closed_loop_steps_per_s'], 2)} steps/s", ""),
        lambda: ("the same on the Python loop (`run(..., loop=\"python\")`)", f"{thousands(b['python_loop_steps_per_s'], 2)} steps/s", ""),
        lambda: ("closed loop / native throughput", f"**{b['closed_over_native']:.2f}**", "≥ 0.7"),
        lambda: ("the same against MuJoCo with its profiling timers off too, as the closed loop steps it",
                 f"{b['closed_over_native_timers_off']:.2f}", ""),
        lambda: (f"µs per arm-step, N = {' / '.join(ns)}, native", " / ".join(f"{sc[n]['raw_us_per_arm_step']:.2f}" for n in ns), ""),
        lambda: (f"µs per arm-step, N = {' / '.join(ns)}, closed loop",
                 " / ".join(f"{sc[n]['closed_loop_us_per_arm_step']:.2f}" for n in ns), ""),
        lambda: (f"N = {ns[-1]}: closed loop / native, per arm-step", f"**{sc[ns[-1]]['closed_over_raw']:.2f}**", "≤ 1.3"),
        lambda: (f"N = {ns[-1]}: the same against MuJoCo with its profiling timers off too",
                 f"{sc[ns[-1]]['closed_over_raw_timers_off']:.2f}", ""),
        lambda: (f"N = {ns[-1]}: of the closed loop's time, the kernel's (zeroing the fresh pages of the run's "
                 f"{sc[ns[-1]]['log_mb']:.0f} MB log), µs per arm-step", f"{sc[ns[-1]]['closed_kernel_us_per_arm_step']:.2f}", ""),
        lambda: (f"N = {ns[-1]}: the closed loop on a run of {sc[ns[-1]]['short_run_s']:g} s, whose log the allocator "
                 "recycles from run to run: µs per arm-step (of which the kernel's)",
                 f"{sc[ns[-1]]['closed_short_run_us_per_arm_step']:.2f} "
                 f"({sc[ns[-1]]['closed_short_run_kernel_us_per_arm_step']:.2f})", ""),
        lambda: (f"N = {ns[-1]}: setting the run up (scene composed and compiled, graph, schedule)",
                 f"{sc[ns[-1]]['setup_s']:.1f} s", ""),
        lambda: (f"Jaco scene ({b['jaco']['n_agents']} arms): µs per arm-step, native replay of the same motion / closed loop",
                 f"{b['jaco']['raw_us_per_arm_step']:.2f} / {b['jaco']['closed_loop_us_per_arm_step']:.2f}", ""),
        lambda: ("Jaco: native / closed loop", f"**{b['jaco']['raw_over_closed']:.2f}**", "≥ 0.8"),
        lambda: ("Jaco: the same against MuJoCo with its profiling timers off too",
                 f"{b['jaco']['raw_timers_off_over_closed']:.2f}", ""),
        sweep_row,
        *(lambda r=r: first_run_rows()[r] for r in range(4)),
        scipy_row,
        lambda: ("the same with fts-mj", f"{b['fts_mj_s']:.2g} s", ""),
        lambda: ("scipy / fts-mj", f"**{b['scipy_over_fts_mj']:.0f}×**", "≥ 1000×"),
        memory_row,
        video_row,
        lambda: (f"PettingZoo environment, {b['envs']['n_agents']} arms: env steps/s (share of a step outside the physics)",
                 f"**{thousands(b['envs']['env_steps_per_s'])}** ({b['envs']['share_outside_physics']:.2f})", "≥ 10 000"),
    ]


# the top-level keys of the bench object the rows above (or other spans) print, or that are not figures
BENCH_SHOWN = {"machine", "paper_steps", "native_steps_per_s", "closed_loop_steps_per_s", "closed_over_native",
               "native_timers_off_steps_per_s", "closed_over_native_timers_off",
               "python_loop_steps_per_s", "loop", "profile_us_per_step", "scaling",
               "closed_us_per_arm_step_ratio_largest_to_smallest", "jaco", "sweep_efficiency", "horizon_s", "fts_mj_s",
               "scipy_rk45_s", "scipy_rk45_finished", "scipy_rk45_rhs_calls", "scipy_over_fts_mj", "peak_memory",
               "features", "video", "envs", "first_run"}


def _figures(key: str, v) -> list[tuple[str, str, str]]:
    """Rows for a bench figure no row names: a number under its key, a table of numbers one row
    per entry (``key.entry``), nested as deep as it goes; anything else is left out."""
    if isinstance(v, bool) or v is None:
        return []
    if isinstance(v, (int, float)):
        return [(f"`{key}`", g(float(v), 3), "")]
    if isinstance(v, dict):
        return [row for k, x in v.items() for row in _figures(f"{key}.{k}", x)]
    return []


@span("bench_table", "bench", TIMING)
def _(c):
    b = c.bench
    rows = _present(_bench_rows(b, c)) + [r for k, v in b.items() if k not in BENCH_SHOWN for r in _figures(k, v)]
    return "\n".join(["| figure | value | target |", "|---|---|---|"] + [f"| {a} | {v} | {t} |" for a, v, t in rows])


@span("bench_features", "bench", TIMING)
def _(c):
    """`fts-mj bench --features`: each feature's closed-loop time per step over the paper run's, side by side."""
    rows = c.bench.get("features") or []
    L = ["| the paper's scenario with | loop | time per step / the paper's run |", "|---|---|---|"]
    L += [f"| {r['run']} | {r['loop']} | {r['x_paper']:.2f} |" for r in rows]
    return "\n".join(L)


@span("bench_first_run_phases", "bench", Tol("timing", abs_floor=0.05))
def _(c):
    """Where a warm `fts-mj run --no-video` goes (`fts-mj bench --first-run`'s warm_phases, from
    scripts/first_run_profile.py): each phase's wall and CPU seconds in the run's own process, the
    figures drawn by the worker as the CLI draws them (their row is the wait for it)."""
    prof = (c.bench.get("first_run") or {}).get("warm_phases")
    if prof is None:  # an older bench object, or a benchmark run from an installed package (no script)
        return "(this benchmark object has no profile of the warm run: `fts-mj bench --first-run` from a checkout)"
    rows = [(name, p["wall_s"], p.get("cpu_s")) for name, p in prof["phases"].items()]
    total = prof["total_in_this_process"]
    L = ["| phase | wall [s] | CPU [s] |", "|---|---|---|"]
    L += [f"| {n} | {w:.2f} | {'' if cpu is None else f'{cpu:.2f}'} |" for n, w, cpu in rows]
    L.append(f"| **the run's process in all** (load average {prof['load_average']:.1f} on {prof['cpus']} cores) | "
             f"**{total['wall_s']:.2f}** | {total['cpu_s']:.2f} |")
    return "\n".join(L)


# "the rest" is closed loop - MuJoCo's step - the law, each measured on its own: a difference of
# three noisy timings, so it is checked to 0.5 µs rather than to a factor of itself
def _present(rows) -> list:
    """The rows (functions giving a row) whose figures the bench object has: a missing one is left out."""
    out = []
    for row in rows:
        try:
            out.append(row())
        except (KeyError, IndexError, TypeError):
            continue  # a figure this bench object does not have
    return out


@span("bench_profile", "bench", Tol("timing", abs_floor=0.5))
def _(c):
    b = c.bench

    def ring():
        n = list(b["scaling"])[-1]
        big = b["scaling"][n]
        return (f"ring of {n} arms, µs per arm-step", big["raw_us_per_arm_step"], big["law_us_per_arm_step"],
                big["closed_loop_us_per_arm_step"] - big["raw_us_per_arm_step"] - big["law_us_per_arm_step"],
                big["closed_loop_us_per_arm_step"])

    def scene(label, p):
        return (label, p["native_us"], p["law_us"], p["rest_us"], p["closed_us"])

    rows = _present([lambda: scene("paper's scene, 4 arms, µs per step", b["profile_us_per_step"]), ring,
                     lambda: scene(f"Jaco scene, {b['jaco']['n_agents']} arms, µs per step", b["jaco"]["profile_us_per_step"])])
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


# profile: where a closed-loop step's time goes (fts_mj/studies/profile.py) ----------------------

PROFILE_CASES = (("paper", "paper's scene, 4 arms", "closed / native"), ("ring_1024", "ring of 1024 arms", "closed / raw"),
                 ("jaco", "four Jacos", "native replay / closed"))


def _profile_row(label: str, target: str, p: dict) -> str:
    st, law, lim, mj = p["stages"]["per_step_us"], p["law"], p["limit"], p["mujoco"]
    hold = p["stages"]["physics_steps_per_tick"]
    n = p["n_agents"] if target == "closed / raw" else 1  # the ring's figures per arm-step
    inverse = target == "closed / raw"
    rest = st["physics_first_rest"] + st["physics_second_rest"] + st["sources"] + st["actuate"]
    measured, bound = (1 / lim["measured"], 1 / lim["bound"]) if inverse else (lim["measured"], lim["bound"])
    cells = [mj["mj_step"], mj["mj_step1_step2"], st["mj_step1"] + st["mj_step2"], st["law_tick"], law["powers_us"] / hold,
             st["deliver"],
             st["log"], rest, st["loop"], p["stages"]["step_us"]]
    return (f"| {label} | " + " | ".join(f"{v / n:.3g}" for v in cells)
            + f" | {target} {measured:.2f} (bound {bound:.2f}) |")


@span("profile_table", "profile", Tol("timing", abs_floor=0.05))
def _(c):
    """`fts-mj bench --profile`: per step [us] (the ring's per arm-step), each stage's median in the run."""
    head = ("| scene | MuJoCo `mj_step` | `mj_step1` + `mj_step2` alone | the same in the loop | the law's tick "
            "| of it, powers | channel | log | physics halves' rest, actuator | loop | closed-loop step | measured (bound) |")
    L = [head, "|" + "---|" * 12]
    L += [_profile_row(label, target, c.profile[key]) for key, label, target in PROFILE_CASES if key in c.profile]
    return "\n".join(L)


@span("profile_paper_limit", "profile", Tol("timing", abs_floor=0.05))
def _(c):
    p = c.profile["paper"]
    lim, law = p["limit"], p["law"]
    return (f"MuJoCo's split step {lim['split_us']:.3g} µs + the law's tick {lim['law_per_step_us']:.3g} µs (of which "
            f"{law['powers_per_tick']} fractional powers, {law['powers_us']:.3g} µs) against MuJoCo's whole step "
            f"{lim['native_us']:.3g} µs ⇒ closed / native ≤ {lim['bound']:.2f} (measured {lim['measured']:.2f}; "
            f"{lim['without_powers']:.2f} if the powers cost nothing)")


@span("profile_paper_limit_timers_off", "profile", Tol("timing", abs_floor=0.05))
def _(c):
    lim = c.profile["paper"]["limit"]
    return (f"closed / native ≤ {lim['bound_timers_off']:.2f} against MuJoCo's step with its timers off "
            f"({lim['native_timers_off_us']:.3g} µs)")


@span("profile_compile_table", "profile", Tol("timing", abs_floor=0.5))
def _(c):
    """The cold compile of the paper's chunk [s], numba's passes over it grouped, at numba's
    default optimization level and at NUMBA_OPT=0 (fts_mj/studies/compile_profile.py)."""
    p = c.compile_profile
    d, z = p["default"], p["opt0"]
    rows = [("numba inlining the law's kernel into the chunk (its untyped pipeline, and copies of its IR)", "inline"),
            ("type inference (it compiles the stages the chunk calls)", "typing"),
            ("lowering: numba's LLVM IR, then LLVM's optimization and machine code", "lowering"),
            ("numba's other passes (bytecode, SSA, rewrites)", "other")]
    L = ["| the cold compile of the paper's chunk | default level | `NUMBA_OPT=0` |", "|---|---|---|"]
    L += [f"| {label} [s] | {d['phases'][k]:.1f} | {z['phases'][k]:.1f} |" for label, k in rows]
    L.append(f"| of these, the {d['nested']} stages compiled as the chunk is typed [s] | "
             f"{d['nested_s']:.1f} | {z['nested_s']:.1f} |")
    L.append(f"| of these, inside LLVM's own code [s] | {d['llvm_s']:.1f} | {z['llvm_s']:.1f} |")
    L.append(f"| **the run's `compile_s`** [s] (load average {p['load_average']:.1f} on {p['cpus']} cores, numba "
             f"{p['numba']}) | **{d['compile_s']:.1f}** | **{z['compile_s']:.1f}** |")
    L.append(f"| the paper's closed-loop step afterwards [µs] | {d['step_us']:.1f} | {z['step_us']:.1f} |")
    return "\n".join(L)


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


# jaco: four Kinova Jacos (fts_mj/studies/jaco.py) ------------------------------------------------------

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


@span("robustness_table", "robustness")
def _(c):
    L = ["| factor | value | position settles | residual, last 1 s | note |", "|---|---|---|---|---|"]
    for key, rows in c.robustness.items():
        label = ROBUSTNESS_FACTORS[key][3]
        for v in dict.fromkeys(v for v, _, _ in rows):
            outs = [o for v2, _, o in rows if v2 == v]
            st = [o["settling"] for o in outs]
            if any(x is None for x in st):
                settles = "never" if all(x is None for x in st) else f"{sum(x is not None for x in st)} of {len(st)} seeds"
            else:
                lo, hi = min(st), max(st)
                settles = f"{lo:.2f} s" if lo == hi else f"{lo:.2f}–{hi:.2f} s"
            res = max(o["residual"] for o in outs)
            shown = "off" if math.isinf(v) else f"{v:.3g}"
            L.append(f"| {label} | {shown} | {settles} | {'diverged' if math.isinf(res) else sci(res) + ' rad'} | "
                     f"{outs[0]['note']} |")
    return "\n".join(L)


# links: networks as they are (fts_mj/studies/links.py) -------------------------------------------

def _settled_mean(rows) -> float | None:
    return links_study.summary(rows)[0]


def _mean_s(v, digits: int = 3) -> str:
    return "never" if v is None else f"{v:.{digits}f}"


def _pct(v: float) -> str:
    return f"{100 * v:.0f}%"


def _x_label(study: str, x: float) -> str:
    if study == "delay":
        return "0" if x == 0 else f"{x * 1e3:g} ms"
    return f"{x:g}"


def _links_table(c, study: str, series: list[tuple[str, str]], value, head: str) -> str:
    """A table of the links study: one column per varied value, one line per (series, label);
    ``value(rows)`` prints a cell from the rows of one series at one value."""
    rows = [r for r in c.links if r["study"] == study]
    xs = sorted({r["x"] for r in rows})
    L = [f"| {head} | " + " | ".join(_x_label(study, x) for x in xs) + " |", "| --- |" + " --- |" * len(xs)]
    for name, label in series:
        L.append(f"| {label} | " + " | ".join(value(links_study.select(rows, study, name, x)) for x in xs) + " |")
    return "\n".join(L)


@span("links_loss_table", "links")
def _(c):
    return _links_table(c, "loss", [("Bernoulli", "Bernoulli [s]"), ("Gilbert-Elliott", "Gilbert-Elliott [s]")],
                        lambda rs: _mean_s(_settled_mean(rs)), "loss rate")


@span("links_delay_table", "links")
def _(c):
    return _links_table(c, "delay", [("constant, drop", "constant d"),
                                     ("uniform [0, d], drop", "uniform [0, d], mean of 3 seeds")],
                        lambda rs: sci(float(np.mean([r["residual"] for r in rs])), 1), "delay d")


@span("links_schedules_table", "links")
def _(c):
    return _links_table(c, "schedules", [("global", "global [s]"), ("per_link", "per_link [s]")],
                        lambda rs: _mean_s(_settled_mean(rs)), "ε")


def _stale_cell(rs) -> str:
    """A drop/hold cell: the mean settling [s] when every seed settles, else how many did and the
    residual (range over seeds) [rad]."""
    settled = [r for r in rs if r["settling"] is not None]
    if len(settled) == len(rs):
        return f"{_settled_mean(rs):.3f}"
    lo, hi = min(r["residual"] for r in rs), max(r["residual"] for r in rs)
    res = g(lo) if g(lo) == g(hi) else f"{g(lo)} to {g(hi)}"
    head = "never" if not settled else f"{len(settled)} of {len(rs)} seeds settle"
    return f"{head} ({res} rad)"


@span("links_stale_table", "links")
def _(c):
    rows = [r for r in c.links if r["study"] == "stale"]
    L = ["| case | drop | hold |", "| --- | --- | --- |"]
    for x in sorted({r["x"] for r in rows}):
        at = [r for r in rows if r["x"] == x]
        L.append(f"| {at[0]['variant']} | " + " | ".join(_stale_cell([r for r in at if r["series"] == s])
                                                         for s in ("drop", "hold")) + " |")
    return "\n".join(L)


def _loss_break(c, series: str) -> tuple[float | None, float | None]:
    """(the largest loss rate up to which every seed settles, the next rate; None where there is none)."""
    rows = links_study.select(c.links, "loss", series)
    xs = sorted({r["x"] for r in rows})
    for k, x in enumerate(xs):
        if not all(r["settling"] is not None for r in links_study.select(rows, "loss", series, x)):
            return (xs[k - 1] if k else None), x
    return xs[-1], None


def _loss_break_span(name: str, series: str) -> None:
    """Where a loss series loses synchronization ('between 0.6 and 0.7'), and what happens at the two rates."""
    def bracket(c):
        a, b = _loss_break(c, series)
        return "beyond every rate measured" if b is None else f"already at {b:g}" if a is None else f"between {a:g} and {b:g}"
    span(name, "links")(bracket)

    def detail(c):
        a, b = _loss_break(c, series)
        if b is None or a is None:
            return "every seed settles at every rate" if b is None else "no rate measured keeps every seed"
        at_a = [r["settling"] for r in links_study.select(c.links, "loss", series, a)]
        at_b = links_study.select(c.links, "loss", series, b)
        k = sum(r["settling"] is not None for r in at_b)
        res = [r["residual"] for r in at_b if r["settling"] is None]
        spread = g(min(res)) if g(min(res)) == g(max(res)) else f"{g(min(res))} to {g(max(res))}"
        return (f"at {a:g} the seeds settle in {_range(at_a)}; at {b:g} "
                + ("no seed settles" if k == 0 else f"{k} of {len(at_b)} seeds settle")
                + f" and the residual is {spread} rad")
    span(name + "_detail", "links")(detail)


_loss_break_span("links_break_bernoulli", "Bernoulli")
_loss_break_span("links_break_ge", "Gilbert-Elliott")


@span("links_lossless", "links")
def _(c):
    return f"{_settled_mean(links_study.select(c.links, 'loss', 'Bernoulli', 0.0)):.3f} s"


@span("links_loss_small", "links")
def _(c):  # the largest change of the mean settling time up to a loss rate of 0.2, either series
    ref = _settled_mean(links_study.select(c.links, "loss", "Bernoulli", 0.0))
    dev = [abs(m - ref) for r in ("Bernoulli", "Gilbert-Elliott") for x in (0.1, 0.2)
           for m in [_settled_mean(links_study.select(c.links, "loss", r, x))] if m is not None]
    return f"{max(dev):.2f} s"


@span("links_loss_half", "links")
def _(c):
    b, ge = (_settled_mean(links_study.select(c.links, "loss", r, 0.5)) for r in ("Bernoulli", "Gilbert-Elliott"))
    return f"{_mean_s(b, 2)} s (independent) against {_mean_s(ge, 2)} s (bursts)"


def _delay_one_step(c) -> dict:
    return links_study.select(c.links, "delay", "constant, drop", c.base.sim.dt)[0]


@span("links_delay_lag", "links")
def _(c):
    lag = _delay_one_step(c)["lag"]
    return f"{min(lag):.3f} to {max(lag):.3f} rad"


@span("links_delay_lag_ratio", "links")
def _(c):  # the lag over the leader's motion during one step's delay, Q d (its fastest joint)
    q = max(abs(v) for v in c.base.leader.velocity) * c.base.sim.dt
    lag = _delay_one_step(c)["lag"]
    return f"{min(lag) / q:.0f} to {max(lag) / q:.0f}"


@span("links_delay_drift", "links")
def _(c):  # a rounding-level change is stated as its bound, not its digits
    return f"less than 1e{math.ceil(math.log10(max(_delay_one_step(c)['drift'], 1e-300)))} rad"


@span("links_delay_chatter", "links")
def _(c):
    return f"{sci(_delay_one_step(c)['chatter'], 0)} rad/s"


@span("links_constant_settles", "links")
def _(c):
    rows = [r for r in links_study.select(c.links, "delay", "constant, drop") if r["x"] > 0]
    k = sum(r["settling"] is not None for r in rows)
    return "no constant delay settles" if k == 0 else f"{k} of the {len(rows)} constant delays settle"


@span("links_uniform", "links")
def _(c):
    rows = links_study.select(c.links, "delay", "uniform [0, d], drop")
    xs = sorted({r["x"] for r in rows if r["x"] > 0})
    ok = [x for x in xs if all(r["settling"] is not None for r in links_study.select(rows, "delay", None, x))]
    none = [x for x in xs if all(r["settling"] is None for r in links_study.select(rows, "delay", None, x))]
    up = [x for x in xs if x in ok and (not none or x < none[0])]
    text = (f"settle up to d = {up[-1] * 1e3:g} ms (" + ", ".join(
        f"{_settled_mean(links_study.select(rows, 'delay', None, x)):.2f} s at {x * 1e3:g} ms" for x in up)
        + ", all seeds)") if up else "settle at no d measured"
    if none and all(x in none for x in xs if x >= none[0]):
        text += f"; from {none[0] * 1e3:g} ms on nothing settles"
    return text


@span("links_hold_same", "links")
def _(c):  # constant delays: hold against drop, the largest relative difference of the residuals
    d = [(links_study.select(c.links, "delay", "constant, drop", x)[0]["residual"],
          links_study.select(c.links, "delay", "constant, hold", x)[0]["residual"]) for x in links_study.DELAYS if x > 0]
    return f"{sci(max(abs(a - b) / a for a, b in d), 0)}"


@span("links_discarded", "links")
def _(c):
    rows = links_study.select(c.links, "delay", "uniform [0, d], drop")
    parts = []
    for x in (0.002, 0.005, 0.02):
        share = [r["discarded_share"] for r in links_study.select(rows, "delay", None, x)]
        parts.append(f"{_pct(float(np.mean(share)))} at [0, {x * 1e3:g} ms]")
    return parts[0].replace(" at", " of the messages that got through at", 1) + ", " + ", ".join(parts[1:])


@span("links_rest_fraction", "links")
def _(c):
    rows = links_study.select(c.links, "schedules")
    xs = sorted({r["x"] for r in rows})
    mean = {(x, s): float(np.mean([r["rest_fraction"] for r in links_study.select(rows, "schedules", s, x)]))
            for x in xs for s in ("global", "per_link")}
    diff = max(abs(mean[x, "global"] - mean[x, "per_link"]) for x in xs)
    at = [r["rest_fraction"] for r in links_study.select(rows, "schedules", None, 0.3)]
    return f"the same within {diff:.2f} for both, e.g. {min(at):.2f}–{max(at):.2f} at ε = 0.3"


@span("links_per_link_cost", "links")
def _(c):
    rows = links_study.select(c.links, "schedules")
    xs = sorted({r["x"] for r in rows})
    d = [(_settled_mean(links_study.select(rows, "schedules", "per_link", x)) or math.inf)
         - (_settled_mean(links_study.select(rows, "schedules", "global", x)) or math.inf) for x in xs]
    slower = sum(v > 0 for v in d)
    head = "slower at every ε" if slower == len(xs) else f"slower at {slower} of the {len(xs)} ε"
    return (f"{head} (by {d[0]:.2f} s at {xs[0]:g}, by {min(d[2:]):.1f} to {max(d[2:]):.1f} s from {xs[2]:g} "
            f"to {xs[-1]:g})")


@span("links_schedules_settle", "links")
def _(c):
    rows = links_study.select(c.links, "schedules")
    k = sum(r["settling"] is not None for r in rows)
    top = max(r["x"] for r in rows)
    return f"every run settles, up to ε = {top:g}" if k == len(rows) else f"{k} of the {len(rows)} runs settle"


@span("links_hold_delay", "links")
def _(c):
    drop, hold = (_settled_mean(links_study.select(c.links, "stale", s, 0.0)) for s in ("drop", "hold"))
    return f"{hold - drop:.1f} s"


# compare: the paper's law against the baselines (fts_mj/studies/compare_laws.py) ------------------

@span("compare_table", "compare")
def _(c):
    d, summ = c.compare, compare_study.summary(c.compare)
    eps = d["values"]
    head = (["law"] + [f"ε = {eps[0]:g}"] + [f"{e:g}" for e in eps[1:]]
            + ["largest ε where every seed settles", "median max \\|τ\\| [N m]",
               f"median RMS τ at ε = {eps[0]:g} / {eps[-1]:g} [N m]", "median max \\|τ\\|, last 3 s [N m]"])
    L = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    best = [min(s["settling"][k] for s in summ.values()) for k in range(len(eps))]
    for law, s in summ.items():
        cells = []
        for k, v in enumerate(s["settling"]):
            txt = "never" if not math.isfinite(v) else f"{v:.2f}"
            cells.append(f"**{txt}**" if math.isfinite(v) and v == best[k] else txt)
        label = {f"linear, estimator gain {d['tuned_gain']:g}": f"linear, y1 = {d['tuned_gain']:g}",
                 f"mei_ren_ma, estimator gain {d['tuned_gain']:g}": f"mei_ren_ma, γ = {d['tuned_gain']:g}"}.get(law, law)
        top = "none" if s["all_settle"] is None else f"{s['all_settle']:g}"
        L.append(f"| {label} | " + " | ".join(cells) + f" | {top} | "
                 f"{s['max_tau']:.1f} | {s['rms'][0]:.2f} / {s['rms'][-1]:.2f} | {s['tail_tau']:.2f} |")
    return "\n".join(L)


def _laws(c) -> tuple[dict, list[float], float]:
    """(compare_laws.summary, the ε values, the tuned estimator gain) of the comparison."""
    return compare_study.summary(c.compare), c.compare["values"], c.compare["tuned_gain"]


def _tuned(law: str, gain: float) -> str:
    return f"{law}, estimator gain {gain:g}"


def _range(vals, digits: int = 1, unit: str = " s") -> str:
    lo, hi = min(vals), max(vals)
    return f"{lo:.{digits}f}{unit}" if f"{lo:.{digits}f}" == f"{hi:.{digits}f}" else f"{lo:.{digits}f}–{hi:.{digits}f}{unit}"


@span("compare_paper_fastest", "compare")
def _(c):
    summ, eps, _ = _laws(c)
    p = summ["paper"]["settling"]
    fastest = sum(all(p[k] <= s["settling"][k] for s in summ.values()) for k in range(len(eps)))
    k7 = eps.index(min(eps, key=lambda e: abs(e - 0.7)))
    head = "settles fastest at every rest ratio" if fastest == len(eps) else f"settles fastest at {fastest} of the {len(eps)} rest ratios"
    return f"{head}: {p[0]:.1f} s at ε = {eps[0]:g}, {p[k7]:.1f} s at ε = {eps[k7]:g}"


@span("compare_paper_top", "compare")
def _(c):
    summ, eps, _ = _laws(c)
    top = summ["paper"]["all_settle"]
    if top is None:
        return "none (at no ε measured does every seed settle)"
    return f"{top:g} (every seed settles, median {summ['paper']['settling'][eps.index(top)]:.2f} s)"


def _median_settles(s: dict, eps) -> str:
    at = [(e, v) for e, v in zip(eps, s["settling"]) if math.isfinite(v)]
    if not at:
        return "at no ε measured"
    if len(at) == 1:
        return f"only at ε = {at[0][0]:g}, in {at[0][1]:.2f} s"
    return "at ε = " + ", ".join(f"{e:g}" for e, _ in at)


@span("compare_baselines_paper_gains", "compare")
def _(c):
    summ, eps, _ = _laws(c)
    return (f"`linear` settles (median within 15 s) {_median_settles(summ['linear'], eps)}, and `mei_ren_ma` "
            f"{_median_settles(summ['mei_ren_ma'], eps)}")


@span("compare_estimator_rate", "compare")
def _(c):
    x = c.compare["extras"]
    return f"{x['y1']:g} × {x['lambda_LB']:.3f} = {x['y1'] * x['lambda_LB']:.2f} /s"


@span("compare_continuous", "compare")
def _(c):
    x = c.compare["extras"]["continuous"]
    return " and ".join(settle(x[law]["settling_time_position"], 1) for law in ("linear", "mei_ren_ma"))


@span("baselines_continuous", "compare")
def _(c):
    x = c.compare["extras"]["continuous"]
    li, mr = x["linear"], x["mei_ren_ma"]
    return (f"position settling at {settle(li['settling_time_position'])} (linear) and "
            f"{settle(mr['settling_time_position'])} (Mei-Ren-Ma); final errors {sci(li['final_position_error'])} and "
            f"{sci(mr['final_position_error'])} rad, {sci(li['final_velocity_error'])} and "
            f"{sci(mr['final_velocity_error'])} rad/s")


@span("compare_tuned_top", "compare")
def _(c):
    summ, eps, gain = _laws(c)
    tops = [summ[_tuned(law, gain)]["all_settle"] for law, _ in compare_study.TUNED]
    if all(t == eps[-1] for t in tops):
        return f"both tolerate ε = {eps[-1]:g} too (every seed settles)"
    return "every seed settles up to ε = " + " and ".join("none" if t is None else f"{t:g}" for t in tops)


@span("compare_tuned_range", "compare")
def _(c):
    summ, eps, gain = _laws(c)
    below = range(len(eps) - 1)
    vals = [summ[_tuned(law, gain)]["settling"][k] for law, _ in compare_study.TUNED for k in below]
    ratio = [summ[_tuned(law, gain)]["settling"][k] / summ["paper"]["settling"][k]
             for law, _ in compare_study.TUNED for k in below]
    return f"{_range(vals)} up to ε = {eps[-2]:g}, {min(ratio):.1f} to {max(ratio):.1f} times slower than the paper"


@span("compare_tuned_last", "compare")
def _(c):
    summ, eps, gain = _laws(c)
    li, mr = (summ[_tuned(law, gain)]["settling"][-1] for law, _ in compare_study.TUNED)
    return (f"at ε = {eps[-1]:g} in {settle(li, 1)} (linear) and {settle(mr, 1)} (Mei-Ren-Ma), against "
            f"{settle(summ['paper']['settling'][-1], 1)}")


@span("compare_pd_top", "compare")
def _(c):
    summ, eps, _ = _laws(c)
    pd = summ[compare_study.LABELS[compare_study.PD]]
    top = pd["all_settle"]
    return "no ε measured" if top is None else f"ε = {top:g} (median {settle(pd['settling'][eps.index(top)], 1)})"


@span("compare_pd_range", "compare")
def _(c):
    summ, eps, _ = _laws(c)
    pd = summ[compare_study.LABELS[compare_study.PD]]["settling"]
    return f"{settle(pd[0], 1)} at ε = {eps[0]:g}, {settle(pd[-2], 1)} at ε = {eps[-2]:g}"


@span("compare_peaks", "compare")
def _(c):
    summ, _, _ = _laws(c)
    return (f"{summ['paper']['max_tau']:.0f} N m peak, against {summ['mei_ren_ma']['max_tau']:.0f} N m for Mei-Ren-Ma and "
            f"{summ[compare_study.LABELS[compare_study.PD]]['max_tau']:.0f} N m for PD")


@span("compare_rms", "compare")
def _(c):
    summ, _, _ = _laws(c)
    pd = compare_study.LABELS[compare_study.PD]
    return (f"the paper's law needs {_range(summ['paper']['rms'], 0, ' N m')} and `linear` "
            f"{_range(summ['linear']['rms'], 0, ' N m')}, against {_range(summ['mei_ren_ma']['rms'] + summ[pd]['rms'], 1, ' N m')} "
            "for Mei-Ren-Ma and PD")


def _torque_share_span(name: str, law: str) -> None:
    def make(c):
        t = c.compare["extras"]["torque"][law]
        return (f"{_pct(t['early_share'])} of its Σ τ² falls in the first {compare_study.EARLY:g} s, and from "
                f"t = {compare_study.LATE:g} s its RMS is {t['late_rms']:.1f} N m")
    span(name, "compare")(make)


_torque_share_span("compare_linear_start", "linear")
_torque_share_span("compare_paper_start", "paper")


@span("compare_tail", "compare")
def _(c):
    summ, _, _ = _laws(c)
    others = [s["tail_tau"] for law, s in summ.items() if law != "paper"]
    return f"a {summ['paper']['tail_tau']:.0f} N m torque residual over the last 3 s, where the other laws hold {_range(others, 1, ' N m')}"


@span("compare_paper_rms", "compare")
def _(c):
    rms = compare_study.summary(c.compare)["paper"]["rms"]
    return f"{rms[0]:.1f} to {rms[-1]:.1f} N m"


@span("compare_mrm_cost", "compare")
def _(c):
    summ, eps, gain = _laws(c)
    mr, p = summ[_tuned("mei_ren_ma", gain)], summ["paper"]
    rms = [a / b for a, b in zip(mr["rms"], p["rms"])]
    slower = [a / b for a, b in zip(mr["settling"][:-1], p["settling"][:-1])]
    return (f"{min(rms):.2f} to {max(rms):.2f} of the paper's RMS torque and {mr['max_tau'] / p['max_tau']:.2f} of its peak. "
            f"It settles {min(slower):.1f} to {max(slower):.1f} times slower below ε = {eps[-1]:g}")


# chattering: dt against the explicit law, the boundary layer and the implicit law -------------------

@span("chattering_table", "chattering")
def _(c):  # the physics: exact
    return chattering_study.table(c.chattering, [r for r in chattering_study.ROWS if r[1] != "wall_s"])


@span("chattering_times", "chattering", TIMING)
def _(c):  # the wall times of the same runs: a shared machine's, checked as timings
    return chattering_study.table(c.chattering, [r for r in chattering_study.ROWS if r[1] == "wall_s"])


def _chat(c, treatment: str, dt: float) -> dict:
    d = c.chattering
    return d["runs"][treatment][min(range(len(d["dts"])), key=lambda k: abs(d["dts"][k] - dt))]


TARGET_VELOCITY = 1e-4  # [rad/s] the velocity residual the implicit law was built to reach at dt = 1 ms


@span("chat_implicit_margin", "chattering")
def _(c):
    return f"{thousands(TARGET_VELOCITY / _chat(c, 'implicit', 1e-3)['velocity_residual'], 2)} times"


@span("chat_at_coarsest", "chattering")
def _(c):
    dt = max(c.chattering["dts"])
    ok = [t for t in chattering_study.TREATMENTS
          if "error" not in _chat(c, t, dt) and _chat(c, t, dt)["velocity_residual"] <= TARGET_VELOCITY]
    who = "no treatment" if not ok else (f"{ok[0]} alone" if len(ok) == 1 else " and ".join(ok))
    return f"by {who} at dt = {dt * 1e3:g} ms"


@span("chat_layer_vs_implicit", "chattering")
def _(c):
    lay, imp = (_chat(c, t, 1e-3)["velocity_residual"] for t in ("boundary layer δ = 0.01", "implicit"))
    return f"{sci(lay)} against {sci(imp)} rad/s at 1 ms"


@span("chat_implicit_tail_tau", "chattering")
def _(c):
    return f"{_chat(c, 'implicit', 1e-3)['tail_max_abs_torque']:.1f} N·m"


@span("chat_settling_cost", "chattering")
def _(c):
    ex, lay, imp = (_chat(c, t, 1e-3)["settling_time_position"] for t in chattering_study.TREATMENTS)
    return (f"{imp - ex:.1f} s later than explicit at 1 ms ({imp:.2f} s against {ex:.2f} s; the boundary layer's cost is "
            f"{lay - ex:.2f} s)")


@span("chat_orbit_error", "chattering")
def _(c):
    o = c.chattering["orbit"]
    vals = [f"{e:.3g}" for _, e in o["at"]]
    times = ", ".join(f"{t:.0f}" for t, _ in o["at"][:-1]) + f" and {o['at'][-1][0]:.0f}"
    if len(set(vals)) == 1:
        return f"{sci(o['at'][0][1], 2)} rad/s at {times} s"
    return ", ".join(f"{sci(e, 2)} rad/s at {t:.0f} s" for t, e in o["at"])


@span("chat_orbit_flips", "chattering")
def _(c):
    o = c.chattering["orbit"]
    every = o["flips"] >= o["steps"] - 1  # a sign change needs two samples: steps - 1 of them at most
    return (f"at every one of the last {o['steps']} steps" if every else f"{o['flips']} times in the last {o['steps']} steps")


@span("chat_orbit_amplitude", "chattering")
def _(c):
    return f"below 1e{math.ceil(math.log10(c.chattering['orbit']['amplitude']))} rad"


@span("chat_solver_cost", "chattering", TIMING)
def _(c):
    d = c.chattering
    r = [i["wall_s"] / e["wall_s"] for i, e in zip(d["runs"]["implicit"], d["runs"]["explicit"]) if "error" not in i and "error" not in e]
    return f"{max(r):.1f}×"


def _both(d: dict) -> str:
    """'explicit settles at 7.92 s (final position error 7.3e-5 rad); implicit never settles (0.69 rad)'."""
    def one(disc: str, first: bool) -> str:
        v = d[disc]
        err = f"final position error {g(v['final'])} rad" if first else f"{g(v['final'])} rad"
        return f"{disc} " + ("never settles" if v["settling"] is None else f"settles at {v['settling']:.2f} s") + f" ({err})"
    return one("explicit", True) + "; " + one("implicit", False)


@span("chat_random16", "chattering")
def _(c):
    return _both(c.chattering["elsewhere"]["random16"])


@span("chat_random16_degrees", "chattering")
def _(c):
    lo, hi = c.chattering["elsewhere"]["random16"]["degrees"]
    return f"{lo} to {hi}"


@span("chat_jaco", "chattering")
def _(c):
    return _both(c.chattering["elsewhere"]["jaco"])


# robustness: one broken assumption at a time (fts_mj/studies/robustness.py) -----------------------

_SUPERSCRIPT = str.maketrans("0123456789", "⁰¹²³⁴⁵⁶⁷⁸⁹")


def _factor_value(key: str, v: float) -> str:
    """A factor's value with its unit, as the page states it (2π/2¹⁰ rad, 5 ms, 0.05 kg)."""
    if key == "sensor.encoder_resolution":
        k = round(math.log2(2 * math.pi / v))
        return f"2π/2{str(k).translate(_SUPERSCRIPT)} rad"
    if key == "control.period":
        return f"{v * 1e3:g} ms"
    unit = {"actuator.torque_limit": "N m", "sensor.position_noise": "rad", "plant.payload": "kg",
            "plant.frictionloss": "N m", "plant.joint_damping": "N m s/rad"}[key]
    return f"{v:g} {unit}"


def _residual(v: float) -> str:
    return "diverged" if math.isinf(v) else (sci(v) if v < 0.1 else f"{v:.2g}") + " rad"


def _by_value(rows) -> dict:
    """value -> the outcomes over seeds, in the factor's order (least broken first)."""
    out: dict = {}
    for v, _, o in rows:
        out.setdefault(v, []).append(o)
    return out


def _factor_span(key: str) -> None:
    """Where the factor ``key`` loses synchronization: 'kept up to A (residual); lost from B
    (residual, the next values' residuals)', or 'never lost up to A (residual)'; the first
    value of the factor (the paper's own) is the reference and not listed."""
    def make(c):
        by = _by_value(c.robustness[key])
        vals = list(by)[1:]
        lost = [v for v in vals if any(o["settling"] is None for o in by[v])]
        worst = {v: max(o["residual"] for o in by[v]) for v in vals}
        if not lost:
            return f"never lost up to {_factor_value(key, vals[-1])} (residual {_residual(worst[vals[-1]])})"
        first = vals.index(lost[0])
        kept = vals[first - 1] if first else None
        shown = lost[1:] if len(lost) <= 3 else lost[-1:]  # a long list: the last, most broken value
        more = ", ".join(f"{_residual(worst[v])} at {_factor_value(key, v)}" for v in shown)
        head = f"kept up to {_factor_value(key, kept)} (residual {_residual(worst[kept])}); " if kept is not None else ""
        return head + f"lost from {_factor_value(key, lost[0])} (residual {_residual(worst[lost[0]])}" + (
            f"; {more})" if more else ")")
    span(f"robustness_{key.replace('.', '_')}", "robustness")(make)


for _key in ("sensor.position_noise", "sensor.encoder_resolution", "control.period", "plant.payload",
             "plant.frictionloss", "plant.joint_damping"):
    _factor_span(_key)


def _variant_span(name: str, variant: str) -> None:
    """'<value> settles at <t> s' (or 'never settles') of one of robustness.VARIANTS."""
    def make(c):
        from fts_mj.studies.robustness import VARIANTS

        key, v, _ = VARIANTS[variant]
        st = c.robustness_variants[variant]["settling"]
        return f"{_factor_value(key, v)} " + ("never settles" if st is None else f"settles at {st:.2f} s")
    span(name, "robustness")(make)


_variant_span("robustness_payload_no_gravity", "payload, no gravity")
_variant_span("robustness_payload_plant", "payload, read by the law")


@span("robustness_torque_limit", "robustness")
def _(c):
    by = _by_value(c.robustness["actuator.torque_limit"])
    free = by[math.inf][0]
    vals = [v for v in by if not math.isinf(v)]
    kept = [v for v in vals if all(o["settling"] is not None for o in by[v])]
    lost = [v for v in vals if v not in kept]
    low = min(kept)
    o = by[low][0]
    text = (f"kept at {low:g} N m (saturated {_pct(o['saturated'])} of the steps, settling {o['settling']:.1f} s instead of "
            f"{free['settling']:.1f} s, residual {_residual(o['residual'])})")
    if lost:
        hi = max(lost)
        text += f"; lost at {hi:g} N m ({_pct(by[hi][0]['saturated'])} saturated)"
    first = max((v for v in kept if (by[v][0]["saturated"] or 0) > 0), default=None)
    if first is not None:
        f = by[first][0]
        same = abs(f["settling"] - free["settling"]) < 0.005
        text += (f"; a limit of {first:g} N m already clips {100 * f['saturated']:.1f}% of the steps "
                 + ("without changing the settling time" if same else f"and settles at {f['settling']:.2f} s"))
    return text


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


# -- drift ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Drift:
    """A span whose fresh text differs from the stored one beyond its tolerance."""

    name: str
    said: str
    new: str
    tol: str

    def __str__(self) -> str:
        return f"{self.name}: stored {self.said!r}, now {self.new!r} (allowed: {self.tol})"


def selected(groups, *, timing: bool = True) -> list[str]:
    """The span names of ``groups`` (without the machine-dependent ones unless ``timing``)."""
    return [n for n, s in SPANS.items() if s.group in groups and (timing or s.tol.kind == "exact")]


def compare(name: str, said: str, new: str, tol: Tol | None = None) -> list[Drift]:
    """The drifts between the stored text of span ``name`` and the fresh one: different words
    (a "never" where a number was counts), or a number outside the span's tolerance."""
    tol = SPANS[name].tol if tol is None else tol
    if NUM.sub("#", said).split() != NUM.sub("#", new).split():
        return [Drift(name, said.strip(), new.strip(), "the words differ")]
    return [Drift(name, a, b, str(tol)) for a, b in zip(NUM.findall(said), NUM.findall(new)) if not tol.ok(a, b)]


def compute(ctx: Ctx, groups, *, timing: bool = True) -> dict[str, dict[str, dict[str, str]]]:
    """group -> span name -> {"text", "tol"}, computed afresh; a span that cannot be computed here
    (no OpenGL library for the video group, say) is left out with a line on stderr."""
    out: dict[str, dict[str, dict[str, str]]] = {}
    for name in selected(groups, timing=timing):
        sp = SPANS[name]
        try:
            text = sp.make(ctx)
        except FtsMjError as exc:
            print(f"{name}: not computed: {exc}", file=sys.stderr)
            continue
        out.setdefault(sp.group, {})[name] = {"text": text, "tol": sp.tol.kind}
    return out


def rerun_drifts(ctx: Ctx, groups, stored: dict[str, dict], *, timing: bool = True) -> list[Drift | str]:
    """Every span of ``groups`` recomputed and compared with its stored text in ``stored``
    (span name -> {"text", ...}, as :func:`fts_mj.studies.results.load_spans` gives)."""
    problems: list[Drift | str] = []
    for group, spans in compute(ctx, groups, timing=timing).items():
        for name, new in spans.items():
            if name not in stored:
                problems.append(f"{name}: computed by {group} but stored in no results file")
            else:
                problems += compare(name, stored[name]["text"], new["text"])
    return problems


# -- the pages: every span quoted, no number quoted outside a span ------------------------------

ROLE = re.compile(r"\{res\}`([^`]+)`")
DIRECTIVE = re.compile(r"^[ \t]*(?:`{3,}|:{3,})\{results-table\}[ \t]+(\S+)", re.M)
# fenced blocks: code, and the generated or results directives (their numbers come from data)
FENCE = re.compile(r"^[ \t]*(`{3,}|~{3,}|:{3,})[^\n]*\n.*?^[ \t]*\1[ \t]*$", re.M | re.S)
PROSE_DIRECTIVE = re.compile(r"^[ \t]*(`{3,}|:{3,})\{(note|tip|warning|important|admonition|seealso)\}")
INLINE_CODE = re.compile(r"(`+)(?!`).+?\1", re.S)
ROLE_ANY = re.compile(r"\{[\w:-]+\}`[^`]*`")
MATH = re.compile(r"\$[^$\n]+\$")
LINK_TARGET = re.compile(r"\]\([^)]*\)|<!--.*?-->|^\s*\[[^\]]+\]:.*$", re.S | re.M)
# what reads as a measured figure: a decimal of three or more significant digits (6.50, 0.186,
# 665.3), a scientific number with a fractional mantissa (2.5e-6, not the 1e-2 of a tolerance),
# a percentage, an integer with a unit of measurement (665 N·m, 47 µs, 621×). Inputs such as
# dt = 1 ms, k1 = 8 or the 1e-2 rad tolerance do not read as one.
MEASURED = re.compile(
    r"(?<![\w.])(?:"
    r"\d+\.\d+[eE][-−+]?\d+"  # 2.5e-6
    r"|\d+\.\d*[1-9]\d*(?![\d.])"  # decimals, filtered by significant digits below
    r"|\d+(?:\.\d+)?\s?%"  # 37%
    r"|×\s?\d+\.\d+|\d+\.\d+\s?×|\d{2,}\s?×"  # ×8.8, 2.5×, 621× (not the 2×2 of a block)
    r"|\d{2,}(?:[ ,]\d{3})*\s?(?:N·m|N m|µs|ms|frames/s|steps/s|MiB|MB|GiB|kB)(?!\w)"  # 665 N·m, 47 µs
    r")")
# inputs that read like measurements (numbers of the model, versions): pattern -> why; the text a
# pattern matches is not scanned
INPUTS = {
    r"I1 = 1\.965 kg·m²": "the paper's arm's inertia, chosen to realise a1 (models/arm.xml)",
    r"1\.08 m reach bound": "the Jaco's reach, from its MJCF",
    r"Python ≥ 3\.10|Python 3\.10": "the Python version required",
    r"±50%": "the checker's tolerance for video sizes",
    r"target of 30 frames/s": "issue 25's target for the paper's video on two cores",
    r"ε = 0\.567 tolerable": "the paper's own printed claim, quoted as an erratum",
    r"σ = 1\.25, 1\.5, 2": "the inputs of an experiment",
    r"80 % of the available memory": "the share of memory a run's log and tables may take (simulation.check_log_fits)",
    r"20 % message loss and a 2 ms delay": "the inputs of the researcher's study (examples/researcher_study.toml)",
    r"7\.16 in": "IEEE's double-column figure width",
    r"doi:10\.1051/ijmqe/2025003": "the paper's DOI",
}


# a block whose numbers another documented generator wrote from a file of the results folder:
# <!-- numbers: results/FILE (how it is regenerated) --> ... <!-- /numbers -->; the checker
# requires the file to exist and does not scan the block
GENERATED = re.compile(r"<!-- numbers: (results/[\w./-]+)[^>]*-->(.*?)<!-- /numbers -->", re.S)
# a block that is the text of one span, for a page that cannot render roles (the README, read on
# GitHub): <!-- numbers: results/FILE span=NAME --> ... <!-- /numbers -->; the checker requires
# the block to be the span's stored text, and ``--render`` (or ``--write --out`` the results
# folder) rewrites it from there
SPAN_BLOCK = re.compile(r"(<!-- numbers: (results/[\w./-]+) span=(\w+)[^>]*-->\n)(.*?)(<!-- /numbers -->)", re.S)


def _sig_digits(s: str) -> int:
    return len(s.replace(".", "").lstrip("0"))


def unmarked(text: str) -> list[tuple[int, str, str]]:
    """(line number, number, line) of every measured-looking number of the Markdown ``text``
    outside a result span, code, math, link targets and comments."""
    def blank(m: re.Match) -> str:  # keep the line count so that line numbers stay true
        if PROSE_DIRECTIVE.match(m.group(0)):
            return m.group(0)
        return "\n" * m.group(0).count("\n")

    def spaces(m: re.Match) -> str:
        return re.sub(r"[^\n]", " ", m.group(0))

    t = FENCE.sub(blank, text)
    t = GENERATED.sub(lambda m: "\n" * m.group(0).count("\n"), t)
    for pat in (ROLE_ANY, INLINE_CODE, MATH, LINK_TARGET, *map(re.compile, INPUTS)):
        t = pat.sub(spaces, t)
    out = []
    for k, line in enumerate(t.splitlines(), 1):
        for m in MEASURED.finditer(line):
            num = m.group(0).strip()
            if re.fullmatch(r"\d+\.\d+", num) and _sig_digits(num) < 3:
                continue
            out.append((k, num, line.strip()))
    return out


def pages(docs: Path) -> list[Path]:
    """The Markdown pages of the site (``docs/**/*.md``, build output left out)."""
    return sorted(p for p in Path(docs).rglob("*.md") if "_build" not in p.parts)


# a role or a piece of inline code, whichever starts first: a role spelt inside code (as on the
# page that documents the role) is code, not a quote
ROLE_OR_CODE = re.compile(r"\{res\}`([^`]+)`|(`+)(?!`).+?(?<!`)\2(?!`)", re.S)


def references(text: str) -> list[str]:
    """The span names a page quotes (roles and results-table directives), in order."""
    prose = FENCE.sub(lambda m: m.group(0) if DIRECTIVE.match(m.group(0)) else "", text)
    return [m.group(1) for m in ROLE_OR_CODE.finditer(prose) if m.group(1)] + DIRECTIVE.findall(prose)


def check_stored(results: Path, docs: Path, readme: Path | None = None) -> list[str]:
    """The problems found from the stored results alone, rerunning nothing: a quoted span that no
    results file holds, a stored span no page quotes, a measured-looking number outside a span
    (in the pages and the README, which quotes none)."""
    spans = load_spans(results)
    problems, quoted = [], set()
    files = pages(docs) + ([Path(readme)] if readme else [])
    for path in files:
        text = path.read_text(encoding="utf-8")
        for name in references(text):
            quoted.add(name)
            if name not in spans:
                problems.append(f"{path}: quotes span {name!r}, which no results file in {results} holds")
        for m in GENERATED.finditer(FENCE.sub("", text)):
            if not (Path(results).parent / m.group(1)).exists():
                problems.append(f"{path}: a block says its numbers come from {m.group(1)}, which does not exist")
        for m in SPAN_BLOCK.finditer(FENCE.sub("", text)):
            name = m.group(3)
            quoted.add(name)
            if name not in spans:
                problems.append(f"{path}: a block is span {name!r}, which no results file in {results} holds")
            elif Path(spans[name]["file"]).name != Path(m.group(2)).name:
                problems.append(f"{path}: the block of span {name!r} names {m.group(2)}, but the span is in {spans[name]['file']}")
            elif m.group(4).strip() != spans[name]["text"].strip():
                problems.append(f"{path}: the block of span {name!r} is not its stored text "
                                "(python -m fts_mj.studies.numbers --render rewrites it)")
        for line, num, src in unmarked(text):
            problems.append(f"{path}:{line}: number {num!r} is not rendered from a results file: {src[:120]}")
    problems += [f"{name}: stored in {spans[name]['file']} but quoted by no page" for name in spans if name not in quoted]
    return problems


def render_blocks(path: Path, results: Path) -> list[str]:
    """Rewrite every span block of the page ``path`` (:data:`SPAN_BLOCK`) with its span's text
    stored in ``results``; returns the names of the blocks that changed. A block naming a span
    the results lack is left as it is (``--check`` reports it)."""
    from fts_mj.atomic import atomic_path

    spans = load_spans(results)
    text = Path(path).read_text(encoding="utf-8")
    changed = []

    def sub(m: re.Match) -> str:
        span = spans.get(m.group(3))
        if span is None or m.group(4).strip() == span["text"].strip():
            return m.group(0)
        changed.append(m.group(3))
        return m.group(1) + span["text"].strip() + "\n" + m.group(5)

    new = SPAN_BLOCK.sub(sub, text)
    if new != text:
        with atomic_path(Path(path)) as tmp:
            Path(tmp).write_text(new, encoding="utf-8")
    return changed


# -- figures: regenerated from the same runs as the numbers, into the --out folder ------------------

def _paper_figure(name: str):
    def make(c: Ctx, out: Path) -> Path:
        paper_figures(c.paper.trajectory, c.paper.metrics["rest_intervals"], out)
        return out / name
    return make


def _rest_ratio_figure(c: Ctx, out: Path) -> Path:
    sweep_figures(c.rest_ratio, [parse_vary(REST_RATIO)], out)
    return out / "settling_time.png"


def _links_figure(c: Ctx, out: Path) -> Path:
    links_study.figure(c.links, out / "links_study.png", c.base.metrics.tol_position)
    return out / "links_study.png"


def _chattering_figure(c: Ctx, out: Path) -> Path:
    chattering_study.figure(c.chattering, str(out / "chattering.png"))
    return out / "chattering.png"


def _compare_figure(c: Ctx, out: Path) -> Path:
    from fts_mj.studies.compare import compare_figure

    rows = c.compare["rows"]
    laws = Vary("law", tuple(dict.fromkeys(r["law"] for r in rows)))
    compare_figure(rows, [laws, Vary("schedule.rest_ratio", tuple(c.compare["values"]))], out / "compare_laws.png")
    return out / "compare_laws.png"


def _robustness_figure(c: Ctx, out: Path) -> Path:
    from fts_mj.studies.robustness import figure

    figure(c.robustness, str(out / "robustness.png"), c.base.metrics.tol_position)
    return out / "robustness.png"


# docs/<file> a group regenerates -> (group, function writing it into a folder and returning its path);
# the long studies' figures are drawn from their data, so --from-data redraws them without a run
FIGURES: dict[str, tuple[str, Callable[[Ctx, Path], Path]]] = {
    "fig3_estimator.png": ("run", _paper_figure("fig3_estimator.png")),
    "fig4_position.png": ("run", _paper_figure("fig4_position.png")),
    "fig5_velocity.png": ("run", _paper_figure("fig5_velocity.png")),
    "rest_ratio_settling.png": ("sweeps", _rest_ratio_figure),
    "links_study.png": ("links", _links_figure),
    "chattering.png": ("chattering", _chattering_figure),
    "compare_laws.png": ("compare", _compare_figure),
    "robustness.png": ("robustness", _robustness_figure),
}


def write_figures(ctx: Ctx, groups, out: Path) -> list[Path]:
    """The docs/ figures of ``groups``, regenerated into ``out/figures/`` (copy them into docs/ by hand)."""
    import shutil

    from fts_mj.atomic import atomic_path

    written = []
    with tempfile.TemporaryDirectory(prefix="numbers_figures.") as tmp:
        for name, (group, make) in FIGURES.items():
            if group in groups:
                made = make(ctx, Path(tmp))
                (out / "figures").mkdir(parents=True, exist_ok=True)  # only where a figure goes
                with atomic_path(out / "figures" / name) as part:
                    shutil.copyfile(made, part)
                written.append(out / "figures" / name)
    return written


def _data(ctx: Ctx, group: str) -> dict:
    """The raw figures stored beside a group's spans (what they were made from, where it is small)."""
    if group == "run":
        return {"paper_metrics": _plain(ctx.paper.metrics)}
    out = {}
    for name in STORED.get(group, ()):
        try:
            out[name] = _plain(getattr(ctx, name))
        except FtsMjError:  # not computed here (its spans said so): the file stores the rest
            continue
    return out


def _plain(obj):
    """``obj`` as plain JSON values (arrays as lists, anything else unknown as its str)."""
    import json

    return json.loads(json.dumps(obj, default=lambda v: v.tolist() if hasattr(v, "tolist") else str(v)))


def main(argv=None) -> int:
    """The command line (see the module's docstring); returns the exit status."""
    ap = argparse.ArgumentParser(prog="python -m fts_mj.studies.numbers", description=__doc__.splitlines()[0],
                                 epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--check", action="store_true", help="check the pages against the stored results; exit 1 on a problem")
    mode.add_argument("--write", action="store_true", help="compute the selected groups and write OUT/<group>.json "
                      "(with --out the results folder, also --render)")
    mode.add_argument("--render", action="store_true", help="rewrite the README's span blocks from the stored results")
    ap.add_argument("--rerun", action="store_true", help="with --check: recompute the selected groups and compare")
    ap.add_argument("--out", type=Path, help="with --write: the folder to write the results files into (required)")
    ap.add_argument("--results", type=Path, default=repository_results(), help="the stored results (default: the repository's)")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs", help="the pages to check (default: the repository's docs/)")
    ap.add_argument("--readme", type=Path, default=ROOT / "README.md", help="the README, checked like a page")
    ap.add_argument("--only", help=f"comma-separated groups of {','.join(GROUPS)} (default: all)")
    ap.add_argument("--quick", action="store_true", help=f"the groups {','.join(QUICK)} (no sweeps, no bench)")
    ap.add_argument("--no-timing", action="store_true", help="skip the machine-dependent spans (timings, sizes)")
    ap.add_argument("--bench-from", type=Path, metavar="JSON",
                    help="take the bench group's `fts-mj bench` object from this file (or a results file) instead of running it")
    ap.add_argument("--from-data", type=Path, metavar="DIR",
                    help="render the spans of the selected groups that store their figures ("
                         + ", ".join(STORED) + ") from the data of DIR's results files instead of rerunning "
                         "their studies (after rewording a span); the files keep the stamp of the run that made the data")
    ap.add_argument("--cache", type=Path, help="where the sweeps keep their resumable runs (default: runs/numbers-cache)")
    ap.add_argument("--workers", type=int, default=None, help="sweep processes (default: all cores)")
    ap.add_argument("--progress", action="store_true", help="progress bars for sweeps and videos")
    a = ap.parse_args(argv)
    if a.only and a.quick:
        ap.error("--only and --quick exclude each other")
    if a.write and a.out is None:
        ap.error("--write needs --out DIR (a study run writes into its own folder)")
    if a.rerun and not a.check:
        ap.error("--rerun goes with --check")
    groups = QUICK if a.quick else tuple(GROUPS if not a.only else a.only.split(","))
    bad = [x for x in groups if x not in GROUPS]
    if bad:
        ap.error(f"--only: unknown group(s) {', '.join(bad)}; the groups are {', '.join(GROUPS)}")
    t0 = time.perf_counter()
    if a.render:
        changed = render_blocks(a.readme, a.results)
        print(f"{a.readme}: {len(changed)} blocks rewritten" + (f" ({', '.join(changed)})" if changed else ""))
        return 0
    if a.check and not a.rerun:
        problems = check_stored(a.results, a.docs, a.readme if a.readme.exists() else None)
        for p in problems:
            print(p)
        n = len(load_spans(a.results))
        print(f"{n} stored spans, {len(pages(a.docs))} pages checked: "
              + ("every quoted number is rendered from a results file" if not problems else f"{len(problems)} problems"))
        return 1 if problems else 0
    bench = None
    if a.bench_from:
        import json

        obj = json.loads(a.bench_from.read_text(encoding="utf-8"))
        bench = obj["data"]["bench"] if "spans" in obj else obj
    stored, made = {}, {}
    if a.from_data:  # each group's figures as a run stored them, and the stamp of that run
        for group, rec in load_results(a.from_data).items():
            if group in groups and group in STORED and all(n in rec["data"] for n in STORED[group]):
                stored.update({n: rec["data"][n] for n in STORED[group]})
                made[group] = rec["made"]
        missing = [g_ for g_ in groups if g_ in STORED and g_ not in made]
        if missing:
            ap.error(f"--from-data {a.from_data}: no results file there stores the data of {', '.join(missing)}")
    warnings.simplefilter("ignore", TheoryWarning)  # the paper's schedule is outside Theorem 2: known
    ctx = Ctx(workers=a.workers, progress=a.progress, cache=a.cache, bench=bench, stored=stored)
    if a.write:
        for group, spans in compute(ctx, groups, timing=not a.no_timing).items():
            path = write_results(a.out, group, spans, data=_data(ctx, group), made=made.get(group))
            print(f"wrote {path} ({len(spans)} spans)")
        if a.out.resolve() == a.results.resolve() and a.readme.exists():  # the committed results: the README follows
            changed = render_blocks(a.readme, a.results)
            print(f"{a.readme}: {len(changed)} blocks rewritten" + (f" ({', '.join(changed)})" if changed else ""))
        figures = write_figures(ctx, groups, a.out)
        print(f"{len(figures)} figures in {a.out / 'figures'} ({time.perf_counter() - t0:.0f} s)")
        return 0
    problems = rerun_drifts(ctx, groups, load_spans(a.results), timing=not a.no_timing)
    for p in problems:
        print(p)
    n = len(selected(groups, timing=not a.no_timing))
    print(f"{n} spans of {', '.join(groups)} recomputed in {time.perf_counter() - t0:.0f} s: "
          + ("all within tolerance" if not problems else f"{len(problems)} drifted"))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
