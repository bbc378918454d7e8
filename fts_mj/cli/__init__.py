"""fts-mj: a MuJoCo testbed for finite-time synchronization of robot arms under intermittent communication.

Each subcommand lives in a module with ``add_parser`` and ``main``; errors of the FtsMjError
family become one line on stderr and exit status 2."""
from __future__ import annotations

import argparse
import importlib
import sys
import warnings

# subcommand name -> module holding add_parser(subparsers) and main(args)
COMMANDS = {
    "run": "fts_mj.cli.run",
    "export-model": "fts_mj.cli.export",
    "export": "fts_mj.cli.record",
    "dynamics": "fts_mj.cli.dynamics",
    "bench": "fts_mj.cli.bench",
    "theory": "fts_mj.cli.theory",
    "sweep": "fts_mj.cli.sweep",
    "compare": "fts_mj.cli.compare",
    "study": "fts_mj.cli.study",
    "plot": "fts_mj.cli.plot",
    "video": "fts_mj.cli.video",
    "snapshot": "fts_mj.cli.video",
    "keys": "fts_mj.cli.keys",
    "check": "fts_mj.cli.check",
    "falsify": "fts_mj.cli.falsify",
    "warmup": "fts_mj.cli.warmup",
}

# the example each command's --help ends with (argparse epilog)
EXAMPLES = {
    "run": "fts-mj run --set sim.t_final=5 --set schedule.clip_to_run=true --out runs/short --csv --figure-format png,pdf",
    "export-model": "fts-mj export-model --out scene.xml",
    "export": "fts-mj export rerun runs/paper --out runs/paper/run.rrd",
    "dynamics": "fts-mj dynamics --states 200 --no-closed-loop --out runs/dynamics-quick",
    "bench": "fts-mj bench --quick --repeats 1",
    "theory": "fts-mj theory --set schedule.rest_ratio=0.3 --json",
    "sweep": "fts-mj sweep --vary schedule.rest_ratio=0.1:0.8:15 --seeds 20 --out runs/rest-ratio",
    "compare": "fts-mj compare --laws paper,linear,mei_ren_ma --vary schedule.rest_ratio=0.1:0.8:8 --seeds 5 "
               "--out runs/compare",
    "study": "fts-mj study examples/researcher_study.toml --out runs/researcher",
    "plot": "fts-mj plot study runs/researcher --out runs/researcher/figure.pdf",
    "video": "fts-mj video --from runs/paper --out runs/paper/sync.mp4 --speed 0.5",
    "snapshot": "fts-mj snapshot --from runs/paper --t 3.0 --out frame.png",
    "keys": "fts-mj keys --section gains        (or: fts-mj keys --json)",
    "check": "fts-mj check --config examples/requirements.toml    (exit 0: every requirement holds; 1: one fails)",
    "falsify": "fts-mj falsify --space rest --eps 0.8 --require 'sync: eventually[0, 10] always (e_x <= 0.01)' "
               "--budget 300 --out runs/falsify-eps08",
    "warmup": "fts-mj warmup --all    (in a Dockerfile: RUN fts-mj warmup)",
}


def add_scenario_args(p: argparse.ArgumentParser) -> None:
    """--config and --set, shared by every command that builds a scenario."""
    p.add_argument("--config", metavar="NAME|TOML", help="a shipped scenario (paper, jaco, hetero) or a scenario "
                   "file (default: the paper's Section 4)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. --set gains.k1=10 (repeatable)")


def scenario_from_args(args):
    """The scenario of ``--config`` (default: the paper's) with the ``--set`` overrides."""
    from fts_mj.scenario import load_scenario, parse_override

    overrides = dict(parse_override(s) for s in args.overrides)
    return load_scenario(args.config, overrides)


def add_grid_args(p: argparse.ArgumentParser, *, vary_help: str) -> None:
    """The run-grid options ``sweep`` and ``compare`` share: --vary, --seeds, --out, --dask,
    --workers, --tail."""
    p.add_argument("--vary", action="append", required=True, metavar="KEY=a:b:n|KEY=v1,v2,...", help=vary_help)
    p.add_argument("--seeds", type=int, default=1, help="seeds per point: sim.seed + 0 .. K-1 (default 1)")
    p.add_argument("--out", required=True, help="output folder; its runs/ holds finished runs, so a rerun resumes")
    p.add_argument("--dask", metavar="ADDRESS", help="run on this Dask scheduler (e.g. tcp://host:8786)")
    p.add_argument("--workers", type=int, help="runs at once (default: all cores, or the cluster's threads)")
    p.add_argument("--tail", type=float, default=3.0,
                   help="seconds at the end of each run over which the residual errors are taken (default 3)")


def add_study_args(p: argparse.ArgumentParser) -> None:
    """--case and --keep, shared by ``sweep`` and ``compare``."""
    p.add_argument("--case", action="append", default=[], metavar="'NAME: KEY=VALUE ...'",
                   help="a named case: overrides applied together (e.g. 'impaired: links.loss=bernoulli "
                        "links.loss_rate=0.2'; 'ideal:' for none); every case runs at every varied value (repeatable)")
    p.add_argument("--keep", action="append", default=[], metavar="trajectories|FIELD=VALUE[,...]",
                   help="keep the trajectory.npz of every run (trajectories) or of the runs matching every FIELD=VALUE "
                        "(law, case, seed or a varied key, e.g. law=paper,seed=0) as runs/<key>.npz (repeatable)")


def study_from_args(args, *, laws):
    """The Study of a ``sweep`` or ``compare`` command line (``laws``: (label, law) pairs or None)."""
    from fts_mj.errors import ScenarioError
    from fts_mj.scenario import parse_override
    from fts_mj.studies.study import make_study, parse_case, parse_keep
    from fts_mj.studies.sweep import parse_vary

    if args.workers is not None and args.workers < 1:
        raise ScenarioError(f"--workers must be >= 1, got {args.workers}")
    if not args.tail > 0:
        raise ScenarioError(f"--tail must be a positive number of seconds, got {args.tail}")
    return make_study(varies=[parse_vary(v) for v in args.vary], laws=laws, cases=[parse_case(c) for c in args.case],
                      seeds=args.seeds, overrides=dict(parse_override(s) for s in args.overrides), config=args.config,
                      tail=args.tail, keep=[parse_keep(k) for k in args.keep])


def report_study(args, st, *, study_text: str | None = None) -> int:
    """Run the study ``st`` as ``sweep``, ``compare`` or ``study`` do, and print what it did."""
    from pathlib import Path

    from fts_mj.errors import ScenarioError
    from fts_mj.runfolder import handle_sigterm
    from fts_mj.studies.study import run_study

    handle_sigterm()  # like Ctrl-C: the pool's workers are ended, finished runs stay on disk
    if args.workers is not None and args.workers < 1:
        raise ScenarioError(f"--workers must be >= 1, got {args.workers}")
    out = Path(args.out)
    result, axes, rows, written = run_study(st, out, dask=args.dask, workers=args.workers, progress=not args.quiet,
                                            plots=not args.no_plots, formats=args.figure_formats, dpi=args.dpi,
                                            study_text=study_text, verbose=args.verbose > 0)
    specs = result.specs
    what = [f"{len(st.laws)} laws"] if st.laws else [f"{len({s.key for s in specs})} distinct scenarios"]
    if st.cases:
        what.append(f"{len(st.cases)} cases")
    table = "compare.csv" if st.laws else "results.csv"
    eff = result.efficiency  # the computed runs' loop time / (wall time x workers)
    print(f"{len(specs)} runs ({', '.join(what)}): {result.reused} found in {out / 'runs'}, {result.computed} computed"
          + ("" if eff is None else f"; efficiency {eff:.2f} (loops {result.loop_s:.1f} s of {result.workers} workers "
                                    f"x {result.wall_s:.1f} s)"))
    failed = [(s, r) for s, r in zip(specs, (result.records[s.key] for s in specs)) if r.get("error")]
    if failed:  # each failed run is a row of the table naming its values, seed and error
        s, r = failed[0]
        named = ", ".join(f"{v.key}={val}" for v, val in zip(axes, s.values)) + f", seed {s.seed}"
        print(f"{len(failed)} of {len(specs)} runs failed (see the error column of {table}), e.g. "
              f"{(s.case + ', ') if s.case else ''}{named}: {r['error']}")
    if result.kept:
        print(f"kept {len(result.kept)} trajectories as {out / 'runs'}/<key>.npz (the trajectory column of {table})")
    if not args.quiet:
        print("wrote " + ", ".join(str(p) for p in written))
    return 0


def add_figure_args(p: argparse.ArgumentParser, *, dpi: int) -> None:
    """--figure-format and --dpi, shared by every command that draws figures."""
    from fts_mj.analysis.figures import parse_dpi, parse_formats

    p.add_argument("--figure-format", dest="figure_formats", type=parse_formats, default=("png",),
                   metavar="FMT[,FMT]", help="figure file formats, any of png, pdf, svg (default: png)")
    p.add_argument("--dpi", type=parse_dpi, default=dpi, help=f"resolution of raster figures (default: {dpi})")


def one_line_warnings(prefix: str, *, quiet: bool = False) -> None:
    """Print every warning from now on as one line ``PREFIX: warning: TEXT`` on stderr, each text once,
    like the CLI's errors (the scripts call it too), instead of Python's two lines with the source;
    with ``quiet``, none."""
    shown: set[str] = set()

    def show(message, *_a, **_k):
        if quiet:
            return
        if str(message) not in shown:
            shown.add(str(message))
            print(f"{prefix}: warning: {message}", file=sys.stderr)

    warnings.showwarning = show


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The `fts-mj` parser, one subcommand per entry of ``COMMANDS``; with ``only`` (a command
    name) that command's module alone is imported and its parser built in full, the others
    listed by name (a command's module can import much: ``bench`` the whole benchmark)."""
    from fts_mj import __version__

    parser = argparse.ArgumentParser(prog="fts-mj", description=__doc__.splitlines()[0] if __doc__ else None,
                                     epilog="example: fts-mj run    (then: fts-mj COMMAND --help)",
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    parser.add_argument("-q", "--quiet", action="store_true", help="print no warnings and no progress bars, only "
                        "results and errors (accepted anywhere on the line)")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="a study's warnings in full: each "
                        "distinct text, not one per kind with a count (accepted anywhere on the line)")
    parser.add_argument("--version", action="version", version=f"fts-mj {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in COMMANDS.items():
        if only is not None and name != only:
            sub.add_parser(name)
            continue
        importlib.import_module(module).add_parser(sub, name)
        p = sub.choices[name]
        p.epilog = f"example:\n  {EXAMPLES[name]}"
        p.formatter_class = argparse.RawDescriptionHelpFormatter
    return parser


# the modules a command's run imports (mujoco, dm_control, numba under them): imported while
# Ctrl-C is held back (fts_mj.interrupts), since one landing inside an extension's
# initialisation comes out as an ImportError or a TypeError, not as an interruption
PRELOAD = {name: ("fts_mj.api", "fts_mj.model.scene") for name in COMMANDS if name != "keys"}


def main(argv: list[str] | None = None) -> int:
    """Run `fts-mj` on ``argv`` (default: sys.argv[1:]); returns the exit status."""
    # first of all, before the heavy imports: SIGTERM ends a command like Ctrl-C (its cleanup
    # runs), and both are held back until the imports are done
    from fts_mj import interrupts
    from fts_mj.interrupts import deferred
    from fts_mj.runfolder import handle_sigterm

    if not interrupts.holding():  # the `fts-mj` process has it already, since its first import (and held back)
        handle_sigterm()
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv  # accepted anywhere on the line, not only before the command
    quiet = any(a in ("-q", "--quiet") for a in argv)
    verbose = sum(a in ("-v", "--verbose") for a in argv) + 2 * sum(a == "-vv" for a in argv)
    argv = [a for a in argv if a not in ("--debug", "-q", "--quiet", "-v", "-vv", "--verbose")]
    command = next((a for a in argv if a in COMMANDS), None)  # for the messages, until parsed
    early = None  # what the command started before the heavy imports (start_early), ended below
    try:
        with deferred():
            from fts_mj.errors import FtsMjError

            # the command's own module only: the top-level --help and a mistyped command list them all
            helping = command is None or any(a in ("-h", "--help") for a in argv[:argv.index(command)])
            parser = build_parser(None if helping else command)
            args = parser.parse_args(argv)
            command = args.command
            # a command may start work that overlaps the imports below (run: the process that
            # draws its figures imports matplotlib meanwhile); it is given args.early
            start = getattr(importlib.import_module(COMMANDS[command]), "start_early", None)
            early = args.early = start(args) if start is not None else None
            for module in PRELOAD.get(command, ()):
                importlib.import_module(module)
            interrupts.release()  # the hold of the process's first import ends with this block
        args.debug, args.quiet, args.verbose = debug, quiet, verbose
        if quiet and verbose:
            print(f"fts-mj {args.command}: error: --quiet and --verbose contradict each other; give one",
                  file=sys.stderr)
            return 2
        if not debug:
            one_line_warnings(f"fts-mj {args.command}", quiet=quiet)
        elif quiet:
            warnings.simplefilter("ignore")
        try:
            return int(args.func(args) or 0)
        except FtsMjError as exc:
            if args.debug:
                raise
            print(f"fts-mj {args.command}: error: {exc}", file=sys.stderr)
            return 2
        except OSError as exc:  # an output path that cannot be written, a full disk...
            if args.debug:
                raise
            where = f" ({exc.filename})" if exc.filename else ""
            print(f"fts-mj {args.command}: error: {exc.strerror or exc}{where}", file=sys.stderr)
            return 2
        except SystemExit as exc:  # raised by user code a command ran (a plug-in law): a failure, not our exit
            if args.debug:
                raise
            print(f"fts-mj {args.command}: error: code the command ran (a plug-in law?) called sys.exit({exc.code!r}); "
                  "the command did not finish", file=sys.stderr)
            return 2
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM turned into this (runfolder.Terminated)
        status = getattr(exc, "exit_status", 130)
        prog = f"fts-mj {command}" if command else "fts-mj"
        print(f"{prog}: {'terminated' if status != 130 else 'interrupted'}", file=sys.stderr)
        return status
    finally:
        if early is not None:
            early.close()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
