"""Sweeps: a scenario varied over values and seeds, each run a full simulation.

A sweep is planned up front (every scenario resolved and validated before the first run),
then its runs go to a local process pool (spawn context) or a Dask distributed cluster.
Each finished run is written atomically to ``OUT/runs/<key>.json`` where ``key`` hashes the
resolved scenario TOML and the content of the files the run reads outside the package (an
arm outside models/, a plug-in law and the user's modules it imports:
:mod:`fts_mj.studies.inputs`, which also says what is not covered), so an interrupted sweep
resumes and recomputes nothing already on disk; runs whose scenario is the same (a seed that
changes nothing, say) are computed once. A record made by other package code (its
``code`` fingerprint) is recomputed.
``results.csv`` (one row per planned run, sorted by varied values then seed) and the plots
are made from those files only, so they do not depend on where or in which order runs
finished.
"""
from __future__ import annotations

import contextlib
import csv
import functools
import hashlib
import io
import itertools
import json
import math
import os
import signal
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fts_mj.errors import ExecutorError, ReferencePathWarning, ScenarioError, ScheduleError, TheoryWarning
from fts_mj.workers import usable_cores  # the pool's default size: every core this process is given

RUNS_DIR = "runs"
RESULTS = "results.csv"
METRIC_COLUMNS = (
    "complete", "settling_time_position", "settling_time_velocity", "settling_time_estimator",
    "final_position_error", "final_velocity_error", "final_estimator_error",
    "tail_position_error", "tail_velocity_error", "tail_max_abs_torque", "max_abs_torque",
    "rest_ratio_max", "rest_fraction", "rho", "mu", "epsilon_tolerable", "bound_T1", "bound_T", "bound_T_best", "epsilon_max_feasible",
    "theorem2_conditions_hold", "error",
)


ROBUSTNESS_PREFIX = "robustness:"  # results.csv column of a requirement: robustness:<name>


@dataclass(frozen=True)
class Vary:
    """One varied scenario key (dotted) and its values."""

    key: str
    values: tuple


@dataclass(frozen=True)
class RunSpec:
    """One planned run: its varied values, seed, resolved scenario TOML and that TOML's key."""

    values: tuple  # one per Vary, in order
    seed: int
    toml: str  # the resolved scenario
    key: str  # hash of ``toml``
    error: str | None = None  # why this seed's scenario was refused (its schedule); then not run
    case: str | None = None  # the named case (fts_mj.studies.study.Case) this run belongs to, if any


@dataclass
class SweepResult:
    """A sweep's outcome: the planned runs, their records by key, how many were computed or reused, the folder."""

    specs: list[RunSpec]
    records: dict[str, dict]  # key -> record
    computed: int  # runs simulated by this call
    reused: int  # runs found on disk
    out: Path
    kept: frozenset = frozenset()  # keys whose trajectory is kept as runs/<key>.npz (--keep)
    wall_s: float = 0.0  # [s] from starting the computed runs (the pool's start included) to the last record
    loop_s: float = 0.0  # [s] the computed runs' loops (their wall_time_s), summed
    workers: int = 0  # runs at once (0: nothing was computed)

    @property
    def efficiency(self) -> float | None:
        """The computed runs' loop time over what the workers could give in the sweep's wall
        time, loop_s / (wall_s × workers): 1 when a run costs only its loop; None when nothing
        was computed."""
        if not self.computed or not self.wall_s > 0 or not self.workers:
            return None
        return self.loop_s / (self.wall_s * self.workers)


# -- planning ---------------------------------------------------------------------------------

MAX_RUNS = 100_000  # runs in one sweep plan: beyond that it is a typo (10^8 points), not a study
VARY_SYNTAX = ("KEY=start:stop:count (e.g. gains.k1=4:12:5), KEY=v1,v2,... (e.g. gains.k1=8,10), "
               "or list values in brackets (e.g. leader.velocity=[0.2,0.3],[0.4,0.6])")


def parse_vary(text: str) -> Vary:
    """``KEY=start:stop:count`` (count values, ends included), ``KEY=v1,v2,...``, or values that
    are lists, each in brackets: ``leader.velocity=[0.2,0.3],[0.4,0.6]``. At most
    :data:`MAX_RUNS` values."""
    from fts_mj.scenario import parse_override

    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or not key or not raw:
        raise ScenarioError(f"--vary expects {VARY_SYNTAX}, got {text!r}")
    # a string key's values may hold colons themselves (controller.law = FILE.py:CLASS,
    # model.arm = PACKAGE:PATH): for it a colon is never a range
    ranged = ":" in raw and _takes_numbers(key)
    if ranged and raw.count(":") != 2:
        raise ScenarioError(f"--vary {text!r}: a range is start:stop:count (three parts)")
    if ranged:
        parts = raw.split(":")
        try:
            a, b = float(parts[0]), float(parts[1])
            n = int(parts[2])
        except ValueError:
            raise ScenarioError(f"--vary {text!r}: start:stop:count needs two numbers and an integer count") from None
        if n < 1 or not (math.isfinite(a) and math.isfinite(b)):
            raise ScenarioError(f"--vary {text!r}: count must be >= 1 and start, stop finite")
        if n > MAX_RUNS:
            raise ScenarioError(f"--vary {text!r} asks for {n} values; a sweep plans at most {MAX_RUNS} runs")
        # 12 significant digits: 0.1:0.8:15 gives 0.15, not 0.15000000000000002
        values = tuple(a if n == 1 else float(f"{a + (b - a) * k / (n - 1):.12g}") for k in range(n))
    else:
        parts = _split_values(raw)
        for k, part in enumerate(parts):
            if not part:
                raise ScenarioError(f"--vary {text!r}: value {k + 1} is empty; write {VARY_SYNTAX}")
        if len(parts) > MAX_RUNS:
            raise ScenarioError(f"--vary {text!r} lists {len(parts)} values; a sweep plans at most {MAX_RUNS} runs")
        values = tuple(parse_override(f"{key}={v}")[1] for v in parts)
        for v, part in zip(values, parts):
            if isinstance(v, str) and any(c in part for c in "[]{}"):
                raise ScenarioError(f"--vary {text!r}: {part!r} is not a value; write {VARY_SYNTAX}")
    _check_types(text, key, values)
    if len(set(map(repr, values))) != len(values):
        raise ScenarioError(f"--vary {text!r} lists a value twice")
    return Vary(key, values)


def _takes_numbers(key: str) -> bool:
    """Whether the scenario key ``key`` takes a number (a range start:stop:count can fill it);
    law parameters (controller.params.NAME) and unknown keys count as numbers."""
    import types
    import typing

    from fts_mj.scenario import SECTIONS

    section, _, name = key.partition(".")
    cls = SECTIONS.get(section)
    hints = typing.get_type_hints(cls) if cls is not None else {}
    if name not in hints:
        return True
    tp = hints[name]
    args = typing.get_args(tp) if typing.get_origin(tp) in (typing.Union, types.UnionType) else (tp,)
    return any(a in (float, int) for a in args)


def _check_types(text: str, key: str, values: tuple) -> None:
    """Each value must fit the key's type; a list key given bare numbers is told the syntax."""
    import typing

    from fts_mj.scenario import SECTIONS, _check_key, _convert

    section, _, name = key.partition(".")
    if section == "controller" and name.startswith("params.") and len(name) > 7:
        return  # one entry of the law's free-form table: the law checks its type when the run is set up
    _check_key(section, name)
    hint = typing.get_type_hints(SECTIONS[section])[name]
    for v in values:
        try:
            _convert(v, hint, key)
        except ScenarioError as exc:
            raise ScenarioError(f"--vary {text!r}: {exc}; write {VARY_SYNTAX}") from None


def _split_values(raw: str) -> list[str]:
    """``raw`` split at the commas outside brackets and quotes: "[0.2,0.3],[0.4,0.6]" is two."""
    parts, depth, quote, cur = [], 0, "", []
    for ch in raw:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur).strip())
    return parts


def scenario_key(toml: str) -> str:
    """The run key: the first 20 hex digits of the SHA-256 of the resolved scenario TOML and of
    the files the run reads outside the package, by path and content
    (:func:`fts_mj.studies.inputs.external_inputs`: an arm outside models/ and what it
    includes, a plug-in law's source and the user's modules it imports). Editing one of them
    changes the key, so its old records are not reused. The paper's runs read none: their key
    is the TOML's alone."""
    return _key_and_inputs(toml)[0]


def _key_and_inputs(toml: str, data: dict | None = None) -> tuple[str, dict[str, str]]:
    """The run key of ``toml`` and the external files it covers; ``data``: the TOML already parsed."""
    from fts_mj.scenario import tomllib
    from fts_mj.studies.inputs import external_inputs

    try:
        inputs = external_inputs(tomllib.loads(toml) if data is None else data)
    except tomllib.TOMLDecodeError:  # not a scenario: keyed on its text, refused when it runs
        inputs = {}
    text = toml + "".join(f"\n# input {path} sha256 {digest}" for path, digest in inputs.items())
    return hashlib.sha256(text.encode()).hexdigest()[:20], inputs


def plan(base, varies: list[Vary], seeds: int = 1) -> list[RunSpec]:
    """Every (values, seed) of the sweep, resolved and validated; seed k sets
    ``sim.seed = base.sim.seed + k``. Sorted by the varied values, then the seed."""
    if seeds < 1:
        raise ScenarioError(f"--seeds must be >= 1, got {seeds}")
    keys = [v.key for v in varies]
    if len(set(keys)) != len(keys):
        raise ScenarioError(f"--vary names a key twice: {keys}")
    if "sim.seed" in keys:
        raise ScenarioError("vary seeds with --seeds, not --vary sim.seed")
    if seeds > 1 and not _uses_seed(base, keys):
        warnings.warn(f"--seeds {seeds}: this scenario draws nothing from sim.seed (listed initial states and "
                      "rest intervals, a fixed topology), so every seed gives the same run", stacklevel=2)
    specs = []
    for values in itertools.product(*(v.values for v in varies)):
        point = []
        for k in range(seeds):
            seed = base.sim.seed + k
            over = {**dict(zip(keys, values)), "sim.seed": seed}
            try:
                toml = base.replace(over).to_toml()
            except ScheduleError as exc:  # e.g. a generated schedule of this seed: a failed run
                point.append((seed, None, exc))
                continue
            point.append((seed, toml, None))
        if all(toml is None for _, toml, _ in point):
            raise point[0][2]  # refused for every seed: a value the project refuses, up front
        for seed, toml, exc in point:
            if toml is None:
                toml = _refused_toml(base, {**dict(zip(keys, values)), "sim.seed": seed}, exc)
            specs.append(RunSpec(tuple(values), seed, toml, scenario_key(toml), None if exc is None else str(exc)))
    return sorted(specs, key=lambda s: (tuple(_sort_key(v) for v in s.values), s.seed))


def _refused_toml(base, over: dict, exc) -> str:
    """The TOML of a scenario its validation refused: the base with the overrides, unvalidated."""
    import tomli_w

    data = base.to_dict()
    for key, value in over.items():
        section, _, name = key.partition(".")
        data.setdefault(section, {})[name] = value
    return f"# refused: {exc}\n" + tomli_w.dumps(data)


def _uses_seed(base, keys) -> bool:
    """Whether sim.seed changes anything: drawn states, a generated schedule, a random graph,
    the links' losses or uniform delays (their Philox streams are keyed by the seed)."""
    lk = base.links
    links = ((lk.loss != "none" and lk.loss_rate > 0) or lk.delay == "uniform"
             or any(k in keys for k in ("links.loss", "links.loss_rate", "links.delay")))
    return (base.initial.x == "random" or base.initial.xd == "random" or base.network.topology == "random"
            or base.schedule.rest_ratio is not None or "schedule.rest_ratio" in keys
            or "network.topology" in keys or "initial.x" in keys or "initial.xd" in keys or links)


def _sort_key(v: Any):
    return (0, float(v), "") if isinstance(v, (int, float)) and not isinstance(v, bool) else (1, 0.0, repr(v))


# -- one run (executed by a worker) ---------------------------------------------------------------

def run_one(toml: str, tail: float, keep: bool = False) -> dict:
    """Simulate one resolved scenario; the record of its metrics (with ``keep``, also its
    trajectory as the bytes of a ``.npz`` under ``"trajectory_npz"``, which the sweep writes
    beside the record: a Dask worker may have no access to the sweep's folder).

    A run that diverges, or any error of the project's (a generated schedule refused, an MJCF
    that does not load...), is a record with ``complete = false`` and the error's message, not
    an exception: a sweep maps where things fail, and one failed run never stops it."""
    import numpy as np

    from fts_mj.atomic import json_safe
    from fts_mj.errors import FtsMjError
    from fts_mj.scenario import scenario_from_dict, tomllib
    from fts_mj.network.build import run_schedule
    from fts_mj.api import simulate
    from fts_mj.analysis.theory import analyse
    from fts_mj.fused import FusedLoopWarning

    from fts_mj.studies.inputs import NOT_COVERED

    from fts_mj.model.scene import keep_scenes

    keep_scenes()  # a worker composes and compiles each distinct scene once (theory: analyse keeps its reports)
    try:
        data = tomllib.loads(toml)
    except tomllib.TOMLDecodeError:
        data = None  # keyed on its text; refused below, with the parser's message
    key, inputs = _key_and_inputs(toml, data)
    # what the key covers besides the scenario and the package, and what it does not
    record: dict[str, Any] = {"key": key, "tail_s": tail, "error": None, "code": code_fingerprint(),
                              "inputs": inputs, "inputs_not_covered": NOT_COVERED}
    metrics: dict[str, Any] = {}
    scenario = traj = None
    data = tomllib.loads(toml) if data is None else data
    record["seed"] = data.get("sim", {}).get("seed")
    caught: list = []
    try:
        scenario = scenario_from_dict(data, source="<sweep>")
        # any other warning (numpy's RuntimeWarning...) is kept in the record and reported once
        # by the sweep, in one line: a worker would print Python's two lines with the source
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("default")
            warnings.simplefilter("ignore", TheoryWarning)
            warnings.simplefilter("ignore", ReferencePathWarning)  # metrics say controller_path_reason
            warnings.simplefilter("ignore", FusedLoopWarning)  # metrics["loop_note"] says why
            result = simulate(scenario)
        metrics, traj = result.metrics, result.trajectory
    except FtsMjError as exc:  # diverged, a law failed mid-run (both with the partial run), or refused
        partial = getattr(exc, "result", None)
        metrics = dict(partial.metrics) if partial is not None else {}
        traj = partial.trajectory if partial is not None else None
        record["error"] = str(exc)
    except SystemExit as exc:  # user code the run called (a law's module) exited: this run failed
        record["error"] = f"the run's code called sys.exit({exc.code!r}); the run did not finish"
    if traj is not None and len(traj) and record["error"] is None:
        # residual chattering: the largest errors and torque over the last ``tail`` seconds
        first = int(np.searchsorted(traj.t, traj.t[-1] - tail, side="left"))  # rows with t >= t_end - tail
        metrics["tail_position_error"] = float(traj.position_error_from(first).max())
        metrics["tail_velocity_error"] = float(traj.velocity_error_from(first).max())
        metrics["tail_max_abs_torque"] = float(np.abs(traj.tau[first:]).max())
        metrics["rms_torque"] = float(np.sqrt(np.mean(traj.tau ** 2)))  # effort over the run, joints and arms
    try:
        if scenario is not None:
            schedule = run_schedule(scenario)  # the global schedule the run used (per_link: the listed one)
            if "bound_T_best" not in metrics:  # simulate() computed the theory unless it refused the run
                th = analyse(scenario, schedule=schedule)
                metrics.update(bound_T_best=th.bound_T_best, bound_T1=th.bound_T1, bound_T=th.bound_T,
                               epsilon_max_feasible=th.epsilon_max_feasible,
                               theorem2_conditions_hold=th.theorem2_conditions_hold)
            # the share of the run spent in rest: a schedule's max cycle ratio says little about it
            metrics["rest_fraction"] = sum(e - s for s, e in schedule.rest) / scenario.sim.t_final
    except FtsMjError as exc:  # the schedule the run refused is refused here too
        if record["error"] is None:
            record["error"] = str(exc)
    metrics["complete"] = record["error"] is None
    record["warnings"] = sorted({f"{w.category.__name__}: {w.message}".replace("\n", " ") for w in caught})
    rest = metrics.pop("rest_intervals", None)
    record["metrics"] = metrics
    # as it will be on disk (a non-finite number null, named under "non_finite"): a resumed
    # sweep reads the same record a fresh one made
    record = json_safe(record)
    if keep and traj is not None and len(traj):
        record["rest_intervals"] = rest  # for a time-series figure of the kept trajectory
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            traj.save(Path(tmp) / "trajectory.npz")
            record["trajectory_npz"] = (Path(tmp) / "trajectory.npz").read_bytes()
    return record


# -- executors ------------------------------------------------------------------------------------

class LocalPool:
    """A process pool in the spawn context (no fork of a process holding MuJoCo state).

    Its workers ignore Ctrl-C and exit when the sweep's process is gone, however it ended
    (SIGKILL included): none is left blocked on the pool's queue, nor the resource tracker."""

    def __init__(self, workers: int | None):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        from fts_mj.runfolder import watch_parent

        self.workers = workers or usable_cores()
        self.attributes = False  # a dead worker fails every run in flight: the sweep finds which one it was
        self._make = lambda: ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                                                 initializer=watch_parent, initargs=(os.getpid(),))
        self.pool = self._make()
        self._procs: dict = {}  # pid -> Process: ours to read exit codes from after the pool forgets them

    def lost(self, fut) -> str | None:
        """Why ``fut`` has no result because its worker process died (kill -9, a law's
        os._exit, the OOM killer), or None when it has one (or raised an error of its own)."""
        from concurrent.futures.process import BrokenProcessPool

        if not isinstance(fut.exception(), BrokenProcessPool):
            return None
        procs = list({**self._procs, **(getattr(self.pool, "_processes", None) or {})}.values())
        # Dead already, or being ended by the broken pool: reap them for their exit codes. The
        # pool's own thread reaps them too, and on a loaded machine the dead worker's code may
        # show only after a while (CI saw none within 1 s), so wait up to 10 s for one to show.
        deadline = time.monotonic() + 10.0
        while True:
            for p in procs:
                p.join(max(0.0, min(1.0, deadline - time.monotonic())))
            codes = sorted({p.exitcode for p in procs if p.exitcode not in (None, 0, -signal.SIGTERM)})
            if codes or time.monotonic() >= deadline or all(p.exitcode is not None for p in procs):
                break
            time.sleep(0.05)
        return ("its worker process died" + (f" ({', '.join(_exit_text(c) for c in codes)})" if codes else "")
                + " while it was the only run in flight")

    def rebuild(self) -> None:
        """A fresh pool in place of a broken one (whose workers are gone already)."""
        self.pool.shutdown(wait=True, cancel_futures=True)
        self.pool = self._make()
        self._procs = {}

    def submit(self, fn, *args):
        """Submit fn(*args) to the pool; returns its future. A pool that broke since the last
        call (a worker died between two submits) gives a future failed with BrokenProcessPool,
        as the runs in flight got: the sweep finds the dead run and rebuilds the pool."""
        from concurrent.futures import Future
        from concurrent.futures.process import BrokenProcessPool

        try:
            fut = self.pool.submit(fn, *args)
        except BrokenProcessPool as exc:
            fut = Future()
            fut.set_exception(exc)
            return fut
        self._procs.update(getattr(self.pool, "_processes", None) or {})
        return fut

    def wait_any(self, futures):
        """Block until some of ``futures`` finish; returns the finished ones."""
        from concurrent.futures import FIRST_COMPLETED, wait

        return wait(futures, return_when=FIRST_COMPLETED).done

    def close(self):
        """Shut the pool down: wait for running runs, cancel queued ones."""
        self.pool.shutdown(wait=True, cancel_futures=True)

    def abort(self):
        """Interrupted (Ctrl-C, SIGTERM): end the workers now, not after their current runs."""
        procs = list((getattr(self.pool, "_processes", None) or {}).values())
        for p in procs:
            p.terminate()
        for p in procs:
            p.join(5)
        self.pool.shutdown(wait=True, cancel_futures=True)


def _exit_text(code: int) -> str:
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"killed by signal {-code}, {signal.Signals(-code).name}"
        return f"killed by signal {-code}"
    return f"exit status {code}"


class DaskBackend:
    """Runs on a Dask distributed scheduler: ``address`` is ``tcp://host:port``, or a
    cluster / Client object (tests pass a LocalCluster)."""

    def __init__(self, address, workers: int | None):
        try:
            from distributed import Client
        except ImportError:
            raise ScenarioError("--dask needs dask.distributed: pip install 'fts-mj[dask]'") from None

        if hasattr(address, "submit"):
            self.client, self.own = address, False
        else:
            try:
                self.client, self.own = Client(address, timeout="15s"), True
            except (OSError, ValueError, TypeError) as exc:  # unreachable, malformed address
                raise ExecutorError(f"--dask {address!r}: cannot reach a Dask scheduler there "
                                    f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__}); "
                                    "give tcp://HOST:PORT of a running scheduler") from None
        self.workers = workers or max(1, sum(self.client.nthreads().values()))
        self.attributes = True  # the scheduler retries a task whose worker died, and names the one that kills

    def lost(self, fut) -> str | None:
        """Why ``fut`` has no result because the workers running it died (Dask's KilledWorker,
        after its own retries on other workers), or None."""
        try:
            from distributed import KilledWorker
        except ImportError:  # pragma: no cover - older layout
            from distributed.scheduler import KilledWorker
        if fut.status != "error":
            return None
        exc = fut.exception()
        if not isinstance(exc, KilledWorker):
            return None
        return f"the Dask workers running it died (KilledWorker: {' '.join(str(exc).split())[:200]})"

    def rebuild(self) -> None:
        """Nothing to do: the cluster's nannies restart dead workers."""

    def submit(self, fn, *args):
        """Submit fn(*args) to the cluster (not pure: never deduplicated); returns its future."""
        return self.client.submit(fn, *args, pure=False)

    def wait_any(self, futures):
        """Block until some of ``futures`` finish; returns the finished ones."""
        from distributed import wait

        return wait(list(futures), return_when="FIRST_COMPLETED").done

    def close(self):
        """Close the client if this backend opened it."""
        if self.own:
            self.client.close()

    def abort(self):
        """Interrupted: the same as close()."""
        self.close()


# -- the sweep ------------------------------------------------------------------------------------

def load_record(path: Path, tail: float) -> dict | None:
    """A finished run on disk, or None (absent, unreadable, or made with another tail)."""
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if rec.get("key") != path.stem or rec.get("tail_s") != tail or rec.get("code") != code_fingerprint():
        return None  # another run, another tail window, or made by other code: recompute
    return rec


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """Hash of the package's source and models: a record made by other code is stale."""
    from fts_mj.model.scene import MODELS_DIR

    package = Path(__file__).resolve().parent.parent
    files = sorted([*package.rglob("*.py"), *package.glob("scenarios/*.toml"), *Path(MODELS_DIR).glob("*.xml")])
    # every run of a sweep asks: the files are read again only when one of them changed
    stamps = tuple((str(f), st.st_size, st.st_mtime_ns) for f in files for st in (f.stat(),))
    if _FINGERPRINT.get("stamps") == stamps:
        return _FINGERPRINT["digest"]
    h = hashlib.sha256()
    for f in files:
        h.update(str(f.relative_to(package) if f.is_relative_to(package) else f.name).encode())
        h.update(f.read_bytes())
    _FINGERPRINT.update(stamps=stamps, digest=h.hexdigest()[:16])
    return _FINGERPRINT["digest"]


_FINGERPRINT: dict = {}  # code_fingerprint's last digest and the files' stamps it was read at


def _kinds(notes) -> dict[str, list[str]]:
    """``notes`` grouped by their text with the numbers blanked out, in order."""
    import re

    groups: dict[str, list[str]] = {}
    for note in notes:
        groups.setdefault(re.sub(r"\d+(?:\.\d+)?(?:e[-+]?\d+)?", "#", note), []).append(note)
    return groups


def counted_notes(records: dict[str, dict], notes_of, total: int) -> list[str]:
    """One line per kind of note the records carry (``notes_of(record)``: a list, one text or
    None): the first of its kind and in how many of the ``total`` runs a note of that kind came up."""
    runs: dict[str, set] = {}
    first: dict[str, str] = {}
    for key, rec in records.items():
        got = notes_of(rec) or []
        for kind, notes in _kinds([got] if isinstance(got, str) else got).items():
            runs.setdefault(kind, set()).add(key)
            first.setdefault(kind, notes[0])
    return [f"{first[k]} (in {len(runs[k])} of {total} runs)" for k in sorted(first, key=first.get)]


QUEUED_PER_WORKER = 2  # runs handed to the pool per worker at once: the one it runs and the next


def run_sweep(specs: list[RunSpec], out, *, dask=None, workers: int | None = None, tail: float = 3.0,
              progress: bool = True, backend=None, keep=frozenset(), verbose: bool = False) -> SweepResult:
    """Compute the runs of ``specs`` not already in ``out/runs``; write results and plots.
    ``backend``: an open :class:`LocalPool` or :class:`DaskBackend` to run on, left open (a caller
    of many small sweeps, such as a falsifier's generations, starts its workers once).

    ``keep``: run keys whose trajectories are kept as ``out/runs/<key>.npz`` (a run on disk
    without its kept trajectory is computed again). Each kind of warning the runs raised is
    warned once, with the count of runs (``verbose``: each distinct text once)."""
    from fts_mj.atomic import atomic_path, write_json

    out = Path(out)
    runs = out / RUNS_DIR  # created by the first record written
    _check_out(out)  # before anything is computed, not when the first record is written
    records: dict[str, dict] = {}
    todo: dict[str, RunSpec] = {}
    for spec in specs:
        if spec.key in records or spec.key in todo:
            continue
        if spec.error is not None:  # refused when planned: a record, nothing to run
            records[spec.key] = {"key": spec.key, "tail_s": tail, "error": spec.error, "values": list(spec.values),
                                 "seed": spec.seed, "metrics": {"complete": False}}
            continue
        rec = load_record(runs / f"{spec.key}.json", tail)
        if rec is None or (spec.key in keep and not (runs / f"{spec.key}.npz").is_file()):
            todo[spec.key] = spec
        else:
            records[spec.key] = rec
    reused = len(records.keys() - {s.key for s in specs if s.error})
    computed = 0
    loop_s = wall_s = 0.0
    n_workers = 0
    if todo:
        t_start = time.perf_counter()
        own = backend is None
        if own:
            backend = DaskBackend(dask, workers) if dask is not None else LocalPool(workers)
        bar = _bar(len(records) + len(todo), len(records), progress)
        pending = list(todo.values())
        # runs in flight when a pool worker died: each is rerun alone, so that the one whose
        # run kills its worker (a law's os._exit) is found and the others complete
        suspects: list[RunSpec] = []
        in_flight: dict[Any, RunSpec] = {}
        finished = False

        def record(spec: RunSpec, rec: dict) -> None:
            nonlocal computed, loop_s
            rec.update(values=list(spec.values), seed=spec.seed)  # a failed run names both
            npz = rec.pop("trajectory_npz", None)
            if npz is not None:  # before the record: a record on disk means its run is whole
                with atomic_path(runs / f"{spec.key}.npz") as tmp:
                    tmp.write_bytes(npz)
            write_json(runs / f"{spec.key}.json", rec)  # atomic: a killed sweep leaves whole files
            records[spec.key] = rec
            computed += 1
            loop_s += rec.get("metrics", {}).get("wall_time_s") or 0.0
            bar.update(1)

        try:
            while pending or in_flight or suspects:
                if suspects and not in_flight:
                    spec = suspects.pop(0)
                    in_flight[backend.submit(run_one, spec.toml, tail, spec.key in keep)] = spec
                # a run queued behind each running one: a worker that finishes starts its next
                # run at once, not after this process has written the record and sent another
                while not suspects and pending and len(in_flight) < QUEUED_PER_WORKER * backend.workers:
                    spec = pending.pop(0)
                    in_flight[backend.submit(run_one, spec.toml, tail, spec.key in keep)] = spec
                running = min(len(in_flight), backend.workers)
                bar.set_postfix_str(f"running {running}, left {len(pending) + len(suspects) + len(in_flight) - running}")
                alone = len(in_flight) == 1
                dead = []

                def settle(futures) -> None:  # record each finished run; a lost one joins ``dead``
                    for fut in futures:
                        spec = in_flight.pop(fut)
                        why = backend.lost(fut)
                        if why is None:
                            record(spec, fut.result())
                        else:
                            dead.append((spec, why))

                settle(backend.wait_any(list(in_flight)))
                if dead and not backend.attributes:  # the whole pool went down with the worker
                    settle(list(in_flight))  # the rest of the pool's runs fail at once
                    backend.rebuild()
                for spec, why in dead:
                    if backend.attributes or alone:  # this run's worker died, and no other was running
                        record(spec, lost_record(spec, why, tail))
                    else:
                        suspects.append(spec)
            bar.set_postfix_str("running 0, left 0")
            finished = True
            wall_s, n_workers = time.perf_counter() - t_start, backend.workers
        finally:
            bar.close()
            if own:
                backend.close() if finished else backend.abort()

    def metric(name):
        return lambda rec: rec.get("metrics", {}).get(name)

    if verbose:  # every distinct text once
        notes = sorted({w for rec in records.values() for w in rec.get("metrics", {}).get("warnings") or []})
        other = sorted({w for rec in records.values() for w in rec.get("warnings") or []})
        paths = sorted({r for rec in records.values() if (r := rec.get("metrics", {}).get("controller_path_reason"))})
    else:  # once per kind and study, with a count: not once per run or per varied value
        notes = counted_notes(records, metric("warnings"), len(records))
        other = counted_notes(records, lambda rec: rec.get("warnings"), len(records))
        paths = counted_notes(records, metric("controller_path_reason"), len(records))
    for note in notes:
        warnings.warn(TheoryWarning(note), stacklevel=2)
    for note in other:  # what the runs' code warned of, once, as one line
        warnings.warn(UserWarning(note), stacklevel=2)
    for why in paths:
        warnings.warn(ReferencePathWarning(why), stacklevel=2)
    kept = frozenset(k for k in keep if (runs / f"{k}.npz").is_file())
    return SweepResult(specs, records, computed, reused, out, kept, wall_s, loop_s, n_workers)


def lost_record(spec: RunSpec, why: str, tail: float) -> dict:
    """The record of a run whose worker process died under it (no metrics to keep): a failed
    run like any other, naming its values and seed."""
    return {"key": spec.key, "tail_s": tail, "code": code_fingerprint(), "seed": spec.seed,
            "error": f"the run did not finish: {why}; nothing of it was kept",
            "metrics": {"complete": False}}


def _check_out(out: Path) -> None:
    """Refuse, in one line, a sweep folder or its runs/ that cannot hold records: a file, or a
    symbolic link to nothing or to itself (mkdir said "File exists")."""
    from fts_mj.errors import OutputError

    for p in (out, out / RUNS_DIR):
        if p.is_symlink() and not p.exists():
            raise OutputError(f"{str(p)!r} is a symbolic link to nothing, or a loop of links: remove it, or give "
                              "another --out")
        if p.exists() and not p.is_dir():
            raise OutputError(f"{str(p)!r} is a file, not a folder: a sweep keeps its records in {str(out / RUNS_DIR)!r}; "
                              "move the file, or give another --out")
        if not p.exists():
            break  # made by the first record written


def _bar(total: int, initial: int, enabled: bool):
    import sys

    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc="sweep", unit="run", file=sys.stderr,
                disable=not enabled or None)


def results_rows(result: SweepResult, varies: list[Vary]) -> list[dict]:
    """One dict per planned run: its case (when the study names cases), varied values, seed,
    t_final [s], run key, then METRIC_COLUMNS."""
    rows = []
    cases = any(spec.case is not None for spec in result.specs)
    for spec in result.specs:
        m = result.records[spec.key]["metrics"]
        row = {"case": spec.case} if cases else {}  # a column only in a study with named cases
        row.update({v.key: val for v, val in zip(varies, spec.values)})
        row["seed"] = spec.seed
        row["t_final"] = _scenario_value(spec.toml, "sim", "t_final")
        row["run"] = spec.key
        for col in METRIC_COLUMNS:
            row[col] = result.records[spec.key].get("error") if col == "error" else m.get(col)
        for name, value in (m.get("requirements") or {}).items():  # [[requirements]]: one column each
            row[f"{ROBUSTNESS_PREFIX}{name}"] = value
        if result.kept:  # --keep: where the run's trajectory is, relative to the study's folder
            row["trajectory"] = f"{RUNS_DIR}/{spec.key}.npz" if spec.key in result.kept else None
        rows.append(row)
    return rows


def _scenario_value(toml: str, section: str, key: str):
    from fts_mj.scenario import tomllib

    return tomllib.loads(toml)[section][key]


def results_csv(rows: list[dict]) -> str:
    """The rows as CSV text (header from the first row; None empty, floats exact); empty with no rows."""
    buf = io.StringIO()
    if not rows:
        return ""
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: _cell(v) for k, v in row.items()})
    return buf.getvalue()


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)  # round-trips exactly
    return str(v)


def write_results(result: SweepResult, varies: list[Vary], *, plots: bool = True, formats=("png",),
                  dpi: int = 110) -> list[Path]:
    """Write results.csv and, with ``plots``, the sweep's figures into the sweep's folder; returns their paths."""
    from fts_mj.atomic import write_text

    rows = results_rows(result, varies)
    path = result.out / RESULTS
    write_text(path, results_csv(rows))
    written = [path]
    if plots:
        tails = {rec.get("tail_s") for rec in result.records.values()}
        written += sweep_figures(rows, varies, result.out, formats=formats, dpi=dpi,
                                 tail=tails.pop() if len(tails) == 1 else None)
    return written


# -- figures --------------------------------------------------------------------------------------

def _series(rows: list[dict], varies: list[Vary]):
    """Rows grouped into series (one per case and combination of the 2nd.. varied keys), each a
    list of (x value, [rows over seeds]) in sweep order."""
    groups: dict[tuple, dict] = {}
    first = varies[0].key
    for row in rows:
        label = ((("case", row["case"]),) if "case" in row else ()) + tuple((v.key, row[v.key]) for v in varies[1:])
        groups.setdefault(label, {}).setdefault(repr(row[first]), (row[first], []))[1].append(row)
    return [(label, list(points.values())) for label, points in groups.items()]


def _stats(values):
    """median, min, max over seeds; a run that never settled counts as +inf."""
    import numpy as np

    arr = np.array([math.inf if v is None else float(v) for v in values])
    finite = arr[np.isfinite(arr)]
    lo = float(finite.min()) if len(finite) else math.nan
    hi = float(finite.max()) if len(finite) else math.nan
    return float(np.median(arr)), lo, hi, len(finite) / len(arr)


def _theory_lines(ax, rows, key, numeric) -> None:
    """When the x axis is the runs' own maximum rest ratio, mark the theory's limits on it."""
    if not numeric or any(r["rest_ratio_max"] is None or abs(float(r[key]) - r["rest_ratio_max"]) > 1e-6
                          for r in rows):
        return
    for col, style, what in (("epsilon_tolerable", ":", "l1/(l1+l2)"),
                             ("epsilon_max_feasible", "-.", "largest eps of Theorem 2")):
        vals = {r[col] for r in rows if r.get(col) is not None}
        if len(vals) == 1:
            v = vals.pop()
            ax.axvline(v, color="0.3", ls=style, lw=1, label=f"{what} = {v:.4f}")


def _seeds_text(rows: list[dict]) -> str:
    """The seeds the records hold (not the ones requested), for titles: "20 seeds: 0-19"."""
    seeds = sorted({r["seed"] for r in rows})
    if len(seeds) == 1:
        return f"seed {seeds[0]}"
    span = f"{seeds[0]}-{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1)) else ", ".join(map(str, seeds))
    return f"{len(seeds)} seeds: {span}"


def _series_name(label) -> str:
    from fts_mj.scenario import axis_label

    return ", ".join(str(v) if k == "case" else f"{axis_label(k).split(' [')[0]} = {v}" for k, v in label)


def sweep_figures(rows: list[dict], varies: list[Vary], out: Path, *, formats=("png",), dpi: int = 110,
                  tail: float | None = None, paths: bool = True):
    """settling_time (measured median and min-max over seeds, bounds on the same axes) and
    residual (largest velocity error over the run's last ``tail`` seconds [s]), written in
    each of ``formats``; the seeds in the titles are counted from ``rows``.
    Returns the paths written, or with ``paths=False`` the two Figures (for a notebook)."""
    import matplotlib
    import numpy as np

    from fts_mj.analysis.figures import new_figure, save_figure

    if not rows:
        return []
    key = varies[0].key
    numeric = all(isinstance(r[key], (int, float)) and not isinstance(r[key], bool) for r in rows)
    series = _series(rows, varies)
    cats = list(dict.fromkeys(repr(r[key]) for r in rows))
    xpos = (lambda v: float(v)) if numeric else (lambda v: float(cats.index(repr(v))))
    colours = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    seeds = _seeds_text(rows)
    tail_text = f"{tail:g} s" if tail is not None else "seconds given by --tail"
    figs = []

    fig = new_figure(figsize=(8.6, 4.4))
    ax = fig.subplots()
    for n, (label, points) in enumerate(series):
        col = colours[n % len(colours)]
        name = _series_name(label)
        xs = np.array([xpos(p[0]) for p in points])
        for metric, style, what in (("settling_time_position", "-o", "position"),
                                    ("settling_time_velocity", "--s", "velocity")):
            st = np.array([_stats([r[metric] for r in p[1]]) for p in points])
            med = np.where(np.isfinite(st[:, 0]), st[:, 0], np.nan)
            ax.plot(xs, med, style, color=col, ms=4, label=f"measured {what} (median){', ' + name if name else ''}")
            ax.fill_between(xs, st[:, 1], st[:, 2], color=col, alpha=0.15, lw=0)
        for metric, style, what in (("bound_T", ":", "bound (26), scenario's l1, l2"),
                                    ("bound_T_best", "-.", "bound (26), best (l1, l2)")):
            b = np.array([_stats([r[metric] for r in p[1]])[0] for p in points])
            b = np.where(np.isfinite(b), b, np.nan)
            if np.isfinite(b).any():
                ax.plot(xs, b, style, color=col, lw=1.5, label=what + (f", {name}" if name else ""))
    t_end = max(float(r["t_final"]) for r in rows)
    ax.axhline(t_end, color="0.5", lw=1, label=f"end of the run ({t_end:g} s)")
    ax.set_yscale("log")
    _theory_lines(ax, rows, key, numeric)
    # the axis spans the measured times and the run's end: a bound far above them would squash
    # the data, so it runs off the axis and its legend entry says how far
    seen = [float(r[m]) for r in rows for m in ("settling_time_position", "settling_time_velocity")
            if r[m] is not None and float(r[m]) > 0]
    top = 1.6 * max([t_end, *seen])
    ax.set_ylim(min([t_end, *seen]) / 1.6, top)
    for line in ax.get_lines():
        y = np.asarray(line.get_ydata(), dtype=float)
        if line.get_label().startswith("bound") and np.isfinite(y).any() and np.nanmax(y) > top:
            line.set_label(f"{line.get_label()} (off the axis, up to {np.nanmax(y):.4g} s)")
    lo, hi = ax.get_ylim()
    for n, (label, points) in enumerate(series):  # runs whose median never settled: marks at the top
        xs = np.array([xpos(p[0]) for p in points])
        med = np.array([_stats([r["settling_time_position"] for r in p[1]])[0] for p in points])
        bad = ~np.isfinite(med)
        if bad.any():
            ax.plot(xs[bad], np.full(bad.sum(), hi), "x", color=colours[n % len(colours)], ms=8, mew=2,
                    clip_on=False, label=None if n else "median run never settles")
    figs.append((_finish(fig, ax, key, None if numeric else cats, "settling time [s]",
                         f"settling time: measured (median, min-max over {seeds}) and bound",
                         legend_size=7), out / "settling_time.png"))

    fig = new_figure(figsize=(8.6, 4.4))
    ax = fig.subplots()
    for n, (label, points) in enumerate(series):
        col = colours[n % len(colours)]
        name = _series_name(label) or "measured"
        xs = np.array([xpos(p[0]) for p in points])
        st = np.array([_stats([r["tail_velocity_error"] for r in p[1]]) for p in points])
        med = np.where(np.isfinite(st[:, 0]), st[:, 0], np.nan)
        ax.plot(xs, med, "-o", color=col, ms=4, label=name)
        ax.fill_between(xs, st[:, 1], st[:, 2], color=col, alpha=0.15, lw=0)
    ax.set_yscale("log")
    xs_all = [xpos(r[key]) for r in rows]
    if numeric and min(xs_all) > 0 and max(xs_all) >= 10 * min(xs_all):  # dt-like axes
        ax.set_xscale("log")
    _theory_lines(ax, rows, key, numeric)
    lo, hi = ax.get_ylim()
    labelled = False
    for n, (label, points) in enumerate(series):  # runs that diverged: marks at the top
        bad = [xpos(p[0]) for p in points if any(r["complete"] is False for r in p[1])]
        if bad:
            ax.plot(bad, [hi] * len(bad), "x", color=colours[n % len(colours)], ms=8, mew=2, clip_on=False,
                    label=None if labelled else "a run diverged")
            labelled = True
    figs.append((_finish(fig, ax, key, None if numeric else cats,
                         "max velocity error over the tail [rad/s]",
                         f"residual chattering (median, min-max over {seeds})\n"
                         f"tail: the last {tail_text} of each run; its largest velocity error max |ẋ_i - ẋ_0|",
                         legend_size=8), out / "residual.png"))
    if not paths:
        return [f for f, _ in figs]
    return [p for f, path in figs for p in save_figure(f, path, formats=formats, dpi=dpi)]


def _finish(fig, ax, key, cats, ylabel, title, *, legend_size):
    """Labels in words with units, grid, a legend beside the axes: the end of every sweep figure."""
    from fts_mj.analysis.figures import outside_legend
    from fts_mj.scenario import axis_label

    ax.set_xlabel(axis_label(key))
    ax.set_ylabel(ylabel)
    if cats is not None:
        ax.set_xticks(range(len(cats)), cats)
    ax.grid(True, which="both", alpha=0.3)
    outside_legend(ax, fontsize=legend_size)
    ax.set_title(title, fontsize=9)
    return fig
