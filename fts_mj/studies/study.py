"""A study: laws, named cases, varied keys and seeds, planned as one set of runs and tabulated.

A study is what ``fts-mj sweep``, ``fts-mj compare`` and ``fts-mj study FILE`` run, and what
:func:`sweep`, :func:`compare` and :func:`study` run from Python (they return the same table as
the CLI's CSV, as a pandas DataFrame). Its runs are those of :mod:`fts_mj.studies.sweep`
(planned up front, run on a pool or a Dask cluster, resumed from ``OUT/runs``); on top of a
sweep it adds

- **laws** with display names: a law's label is its class attribute ``name`` (set on the class
  itself), else ``FILE.py:CLASS`` or the shipped name; ``--label NAME=SPEC`` overrides it. The
  label is what the CSV's ``law`` column and the legends show.
- **cases**: named sets of overrides (``ideal``, ``impaired: links.loss_rate=0.2 ...``), each
  optionally on its own base scenario (``config``). Cases run alongside ``--vary``: every case
  takes every varied value, and a case's keys are applied together, never multiplied into the
  varied product.
- **kept trajectories**: ``--keep trajectories`` (every run) or ``--keep law=paper,seed=0`` (the
  runs matching every ``FIELD=VALUE``) keep ``runs/<key>.npz`` beside the run's record.
"""
from __future__ import annotations

import math
import shlex
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping, NamedTuple

from fts_mj.errors import LawError, ScenarioError
from fts_mj.studies.compare import law_labels
from fts_mj.studies.sweep import MAX_RUNS, RunSpec, SweepResult, Vary, parse_vary

CASE_SYNTAX = "NAME: KEY=VALUE KEY=VALUE ... (e.g. 'impaired: links.loss=bernoulli links.loss_rate=0.2'; 'ideal:' for none)"
STUDY_FILE = "study.toml"  # the study's own text, copied into its folder (what made these runs)


@dataclass(frozen=True)
class Case:
    """A named case: overrides applied together on top of the study's (``config``: its own base scenario)."""

    name: str
    overrides: Mapping[str, Any] = field(default_factory=dict)
    config: str | None = None


@dataclass(frozen=True)
class Study:
    """What to run: ``laws`` as (label, controller.law) pairs (None: a sweep of the scenario's own
    law), the varied keys, the cases, ``seeds`` per point, overrides for every run, the base
    scenario (``config``), the tail window [s] of the residuals and the keep selectors."""

    varies: tuple[Vary, ...]
    laws: tuple[tuple[str, str], ...] | None = None
    cases: tuple[Case, ...] = ()
    seeds: int = 1
    overrides: Mapping[str, Any] = field(default_factory=dict)
    config: str | None = None
    tail: float = 3.0
    keep: tuple[Mapping[str, str], ...] = ()  # each selector a {field: value}; {} keeps every run

    @property
    def kind(self) -> str:
        """"compare" (a law axis) or "sweep"."""
        return "sweep" if self.laws is None else "compare"


class StudyTable(NamedTuple):
    """What :func:`sweep`, :func:`compare` and :func:`study` return: the table (one row per run,
    the columns of the CSV the CLI writes) and each row's record file ``OUT/runs/<key>.json``."""

    table: Any  # pandas.DataFrame
    records: list[Path]


# -- parsing ----------------------------------------------------------------------------------------

def parse_case(text: str) -> Case:
    """``"impaired: links.loss=bernoulli links.loss_rate=0.2"`` -> a Case (``config=NAME`` picks its
    base scenario); ``"ideal:"`` is a case of no overrides."""
    from fts_mj.scenario import parse_override

    name, sep, rest = str(text).partition(":")
    name = name.strip()
    if not sep or not name:
        raise ScenarioError(f"--case expects {CASE_SYNTAX}, got {text!r}")
    try:
        tokens = shlex.split(rest)
    except ValueError as exc:
        raise ScenarioError(f"--case {text!r}: {exc}") from None
    overrides, config = {}, None
    for tok in tokens:
        key, value = parse_override(tok)
        if key == "config":
            config = str(value)
        elif key in overrides:
            raise ScenarioError(f"--case {text!r} sets {key} twice")
        else:
            overrides[key] = value
    return Case(name, overrides, config)


def parse_label(text: str) -> tuple[str, str]:
    """``"SMC=mylaw.py:LeaderSMC"`` -> (label, law)."""
    name, sep, spec = str(text).partition("=")
    if not sep or not name.strip() or not spec.strip():
        raise LawError(f"--label expects NAME=LAW (e.g. SMC=mylaw.py:LeaderSMC), got {text!r}")
    return name.strip(), spec.strip()


def parse_keep(text: str) -> dict[str, str]:
    """``"trajectories"`` -> {} (every run); ``"law=paper,seed=0"`` -> {"law": "paper", "seed": "0"}."""
    text = str(text).strip()
    if text in ("trajectories", "all"):
        return {}
    out = {}
    for part in text.split(","):
        key, sep, value = part.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise ScenarioError(f"--keep expects 'trajectories' or FIELD=VALUE[,FIELD=VALUE] (e.g. law=paper,seed=0), "
                                f"got {text!r}")
        out[key.strip()] = value.strip()
    return out


def vary_of(key: str, values) -> Vary:
    """A Vary from a study file's ``[vary]`` entry: a list of values, or a range string ``"a:b:n"``."""
    from fts_mj.studies.sweep import _check_types

    if isinstance(values, str):
        return parse_vary(f"{key}={values}")
    if not isinstance(values, list) or not values:
        raise ScenarioError(f"[vary] {key} = {values!r}: give a list of values or a range \"start:stop:count\"")
    v = Vary(key, tuple(values))
    _check_types(f"{key}={values}", key, v.values)
    if len(set(map(repr, v.values))) != len(v.values):
        raise ScenarioError(f"[vary] {key} lists a value twice")
    return v


def _flat(table: Mapping, where: str, prefix: str = "") -> dict[str, Any]:
    """A TOML table as dotted keys: ``{"links": {"loss": "x"}}`` and ``{"links.loss": "x"}`` alike."""
    out = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flat(v, where, key + "."))
        else:
            out[key] = v
    return out


STUDY_KEYS = ("config", "seeds", "tail", "keep", "laws", "vary", "set", "cases")


def load_study(path) -> Study:
    """Read a study file (TOML; see docs/studies.md). Relative paths (``config``, a case's
    ``config``, ``FILE.py:CLASS`` laws) are taken from the study file's folder."""
    from fts_mj.scenario import tomllib

    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ScenarioError(f"study file {str(path)!r}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"study file {str(path)!r} is not valid TOML: {exc}") from None
    where = f"study file {str(path)!r}"
    bad = [k for k in data if k not in STUDY_KEYS]
    if bad:
        raise ScenarioError(f"{where}: unknown entry {bad[0]!r}; a study has {', '.join(STUDY_KEYS)}")
    here = path.resolve().parent

    def local(p: str | None) -> str | None:  # a file beside the study file, else as written (a shipped name)
        if p is None:
            return None
        return str(here / p) if (here / p).exists() else p

    def local_law(spec: str) -> str:
        source, sep, cls = spec.rpartition(":")
        if sep and source.endswith(".py") and (here / source).exists():
            return f"{here / source}:{cls}"
        return spec

    laws = data.get("laws")
    if laws is not None:
        if isinstance(laws, list):
            laws = law_labels([local_law(str(s)) for s in laws])
        elif isinstance(laws, dict):
            laws = tuple((str(k), local_law(str(v))) for k, v in laws.items())
            law_labels([s for _, s in laws], {s: lb for lb, s in laws})  # resolved and distinct, up front
        else:
            raise ScenarioError(f"{where}: laws must be a list of laws or a table LABEL = LAW")
    vary = data.get("vary", {})
    if not isinstance(vary, dict):
        raise ScenarioError(f"{where}: [vary] must be a table KEY = [values] or KEY = \"start:stop:count\"")
    varies = tuple(vary_of(k, v) for k, v in _flat(vary, where).items())
    cases = []
    for name, table in (data.get("cases") or {}).items():
        if not isinstance(table, dict):
            raise ScenarioError(f"{where}: [cases.{name}] must be a table of KEY = VALUE")
        table = dict(table)
        config = table.pop("config", None)
        cases.append(Case(str(name), _flat(table, where), local(config)))
    keep = data.get("keep", [])
    keep = [keep] if isinstance(keep, str) else list(keep)
    return make_study(varies=varies, laws=laws, cases=tuple(cases), seeds=data.get("seeds", 1),
                      overrides=_flat(data.get("set", {}), where), config=local(data.get("config")),
                      tail=data.get("tail", 3.0), keep=tuple(parse_keep(k) for k in keep))


def make_study(*, varies, laws=None, cases=(), seeds=1, overrides=None, config=None, tail=3.0, keep=()) -> Study:
    """A checked Study (the numbers' types and ranges, the size of the plan)."""
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ScenarioError(f"seeds must be an integer >= 1, got {seeds!r}")
    if isinstance(tail, bool) or not isinstance(tail, (int, float)) or not tail > 0:
        raise ScenarioError(f"tail must be a positive number of seconds, got {tail!r}")
    if not varies:
        raise ScenarioError("a study varies at least one key (--vary KEY=..., or [vary] in a study file)")
    if any(v.key == "controller.law" for v in varies):
        raise ScenarioError("laws are not a varied key: compare them with 'fts-mj compare --laws A,B' (or [laws] in "
                            "a study file), not --vary controller.law")
    names = [c.name for c in cases]
    if len(set(names)) != len(names):
        raise ScenarioError(f"two cases are named {next(n for n in names if names.count(n) > 1)!r}")
    keys = {v.key for v in varies}
    for c in cases:
        clash = sorted(keys & set(c.overrides))
        if clash:
            raise ScenarioError(f"case {c.name!r} sets {clash[0]}, which the study varies; a case runs at every "
                                "varied value, so it may not set a varied key")
    runs = (len(laws) if laws else 1) * max(1, len(cases)) * math.prod(len(v.values) for v in varies) * seeds
    if runs > MAX_RUNS:  # before planning: planning resolves and validates every run
        parts = ([f"{len(laws)} laws"] if laws else []) + ([f"{len(cases)} cases"] if cases else []) + [
            " x ".join(str(len(v.values)) for v in varies) + " values", f"{seeds} seeds"]
        raise ScenarioError(f"the study would make {runs} runs ({' x '.join(parts)}), more than the {MAX_RUNS} allowed")
    return Study(varies=tuple(varies), laws=None if laws is None else tuple(laws), cases=tuple(cases), seeds=seeds,
                 overrides=dict(overrides or {}), config=config, tail=float(tail), keep=tuple(keep))


# -- planning -------------------------------------------------------------------------------------

def plan_study(st: Study) -> tuple[list[Vary], list[RunSpec]]:
    """The study's axes (``controller.law`` first in a comparison) and its runs, in the table's
    order: law, case, varied values, seed. Every scenario is resolved and validated first."""
    from fts_mj.scenario import load_scenario
    from fts_mj.studies.compare import plan_compare
    from fts_mj.studies.sweep import plan

    varies = list(st.varies)
    specs: list[RunSpec] = []
    axes = varies
    for case in st.cases or (None,):
        # each varied key's first value in the base, so that a --set that needs it is valid on its own
        over = {**st.overrides, **(case.overrides if case else {}), **{v.key: v.values[0] for v in varies}}
        try:
            base = load_scenario((case.config if case and case.config else st.config), over)
        except ScenarioError as exc:
            raise ScenarioError(f"case {case.name!r}: {exc}" if case else str(exc)) from None
        if st.laws is None:
            got = plan(base, varies, st.seeds)
        else:
            axes, got = plan_compare(base, [s for _, s in st.laws], varies, st.seeds)
        specs += [replace(s, case=case.name if case else None) for s in got]
    if st.laws is not None:  # plan() sorts the law axis by name: put it back in the order given
        order = {spec: k for k, (_, spec) in enumerate(st.laws)}
        specs.sort(key=lambda s: order[s.values[0]])  # stable: case, values, seed stay in order
    return axes, specs


def kept_keys(st: Study, axes: list[Vary], specs: list[RunSpec]) -> set[str]:
    """The run keys whose trajectories the study keeps (its ``keep`` selectors, any of them)."""
    if not st.keep:
        return set()
    labels = dict((spec, lb) for lb, spec in st.laws or ())
    fields_ = {"case", "seed", *(v.key for v in axes)} | ({"law"} if st.laws else set())
    for sel in st.keep:
        bad = sorted(set(sel) - fields_)
        if bad:
            raise ScenarioError(f"--keep {bad[0]}=...: a run is chosen by {', '.join(sorted(fields_))}")
    out = set()
    for s in specs:
        row = {"case": s.case, "seed": s.seed, **{v.key: val for v, val in zip(axes, s.values)}}
        if st.laws:
            row["law"] = labels[s.values[0]]
        if any(all(_matches(row.get(k), want) or (k == "law" and want == s.values[0]) for k, want in sel.items())
               for sel in st.keep):
            out.add(s.key)
    return out


def _matches(value, want: str) -> bool:
    if value is None:
        return False
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        try:
            return math.isclose(float(value), float(want), rel_tol=1e-12)
        except ValueError:
            return False
    return str(value) == want


# -- running --------------------------------------------------------------------------------------

def run_study(st: Study, out, *, dask=None, workers: int | None = None, progress: bool = True, plots: bool = True,
              formats=("png",), dpi: int = 110, study_text: str | None = None, verbose: bool = False):
    """Plan and run ``st`` into the folder ``out`` (locked while it writes), then write its table
    (results.csv or compare.csv), compare.md and the figures. Returns (SweepResult, axes, rows,
    written paths)."""
    from fts_mj.atomic import write_text
    from fts_mj.runfolder import FolderLock
    from fts_mj.studies.compare import compare_rows, write_compare
    from fts_mj.studies.sweep import results_rows, run_sweep, write_results

    axes, specs = plan_study(st)
    keep = kept_keys(st, axes, specs)
    out = Path(out)
    labels = {spec: lb for lb, spec in st.laws or ()}
    with FolderLock(out):  # one writer per folder: two would compute the same runs twice
        from fts_mj.atomic import check_replaceable
        from fts_mj.studies.compare import CSV, FIGURE, TABLE
        from fts_mj.studies.sweep import RESULTS

        for name in ((CSV, TABLE, FIGURE) if st.kind == "compare" else (RESULTS,)) + (STUDY_FILE,):
            check_replaceable(out / name)  # a link or FIFO there: refused before the runs, not after
        result = run_sweep(specs, out, dask=dask, workers=workers, tail=st.tail, progress=progress, keep=keep,
                           verbose=verbose)
        written = []
        if study_text is not None:
            write_text(out / STUDY_FILE, study_text)
            written.append(out / STUDY_FILE)
        if st.kind == "compare":
            written += write_compare(result, axes, plots=plots, formats=formats, dpi=dpi, labels=labels)
            rows = compare_rows(result, axes, labels=labels)
        else:
            written += write_results(result, axes, plots=plots, formats=formats, dpi=dpi)
            rows = results_rows(result, axes)
    return result, axes, rows, written


def _table(result: SweepResult, st: Study, written) -> StudyTable:
    """The CSV the run wrote, read back by pandas (the same table as the CLI's), with the record paths."""
    import pandas as pd

    from fts_mj.studies.compare import CSV
    from fts_mj.studies.sweep import RESULTS, RUNS_DIR

    csv = result.out / (CSV if st.kind == "compare" else RESULTS)
    table = pd.read_csv(csv)
    return StudyTable(table, [result.out / RUNS_DIR / f"{s.key}.json" for s in _row_specs(result, st)])


def _row_specs(result: SweepResult, st: Study) -> list[RunSpec]:
    """The specs in the table's row order."""
    if st.kind == "sweep":
        return list(result.specs)
    order = {spec: k for k, (_, spec) in enumerate(st.laws)}
    return sorted(result.specs, key=lambda s: order[s.values[0]])


def _varies(vary) -> tuple[Vary, ...]:
    if isinstance(vary, (str, Vary)):
        vary = [vary]
    if isinstance(vary, Mapping):
        return tuple(vary_of(k, list(v) if isinstance(v, tuple) else v) for k, v in vary.items())
    return tuple(v if isinstance(v, Vary) else parse_vary(v) for v in vary)


def _cases(cases) -> tuple[Case, ...]:
    if cases is None:
        return ()
    if isinstance(cases, Mapping):
        out = []
        for name, over in cases.items():
            over = dict(over or {})
            config = over.pop("config", None)
            out.append(Case(str(name), over, config))
        return tuple(out)
    return tuple(c if isinstance(c, Case) else parse_case(c) for c in cases)


def _run_api(st: Study, out, *, dask, workers, progress, plots, formats, dpi) -> StudyTable:
    if out is None:
        raise ScenarioError("give out=FOLDER: the runs are kept there, so that a second call resumes")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result, _axes, _rows, written = run_study(st, out, dask=dask, workers=workers, progress=progress,
                                                 plots=plots, formats=formats, dpi=dpi)
    for w in caught:  # once each, named by the package, not by a line of its source
        warnings.warn_explicit(w.message, w.category, filename="fts-mj", lineno=0, module="fts_mj")
    return _table(result, st, written)


def sweep(vary, *, seeds: int = 1, overrides: Mapping[str, Any] | None = None, cases=None, config=None,
          out=None, tail: float = 3.0, keep=(), workers: int | None = None, dask=None, progress: bool = True,
          plots: bool = True, formats=("png",), dpi: int = 110) -> StudyTable:
    """Run a sweep from Python, like ``fts-mj sweep``; returns (table, records).

    ``vary``: {key: [values] or "start:stop:count"} (or a list of CLI strings "KEY=..."); ``seeds``
    per point; ``overrides``: {key: value} for every run (``--set``); ``cases``: {name: {key:
    value}} (``--case``); ``config``: the base scenario; ``out``: the folder (required; a second
    call resumes from it); ``keep``: selectors as for ``--keep`` ("trajectories",
    "seed=0"). ``table`` is a pandas DataFrame, the rows of results.csv; ``records[i]`` is row
    i's record file."""
    st = make_study(varies=_varies(vary), cases=_cases(cases), seeds=seeds, overrides=overrides, config=config,
                    tail=tail, keep=tuple(parse_keep(k) for k in ([keep] if isinstance(keep, str) else keep)))
    return _run_api(st, out, dask=dask, workers=workers, progress=progress, plots=plots, formats=formats, dpi=dpi)


def compare(laws, vary, *, seeds: int = 1, overrides: Mapping[str, Any] | None = None, cases=None, config=None,
            labels: Mapping[str, str] | None = None, out=None, tail: float = 3.0, keep=(),
            workers: int | None = None, dask=None, progress: bool = True, plots: bool = True, formats=("png",),
            dpi: int = 110) -> StudyTable:
    """Compare laws from Python, like ``fts-mj compare``; returns (table, records).

    ``laws``: a list of controller.law values, or {label: law}; ``labels``: {law: label} (as
    ``--label``); the other keywords as :func:`sweep`. ``table`` holds the rows of compare.csv."""
    if isinstance(laws, str):
        from fts_mj.studies.compare import parse_laws

        laws = parse_laws(laws)
    if isinstance(laws, Mapping):
        labels = {**{v: k for k, v in laws.items()}, **(labels or {})}
        laws = list(laws.values())
    st = make_study(varies=_varies(vary), laws=law_labels(list(laws), labels), cases=_cases(cases), seeds=seeds,
                    overrides=overrides, config=config, tail=tail,
                    keep=tuple(parse_keep(k) for k in ([keep] if isinstance(keep, str) else keep)))
    return _run_api(st, out, dask=dask, workers=workers, progress=progress, plots=plots, formats=formats, dpi=dpi)


def study(path, *, out=None, workers: int | None = None, dask=None, progress: bool = True, plots: bool = True,
          formats=("png",), dpi: int = 110) -> StudyTable:
    """Run a study file from Python, like ``fts-mj study FILE --out DIR``; returns (table, records)."""
    st = load_study(path)
    if out is None:
        raise ScenarioError("give out=FOLDER: the runs are kept there, so that a second call resumes")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result, _a, _r, written = run_study(st, out, dask=dask, workers=workers, progress=progress, plots=plots,
                                           formats=formats, dpi=dpi, study_text=Path(path).read_text())
    for w in caught:
        warnings.warn_explicit(w.message, w.category, filename="fts-mj", lineno=0, module="fts_mj")
    return _table(result, st, written)
