"""fts-mj run: simulate a scenario and write its trajectory, metrics, figures."""
from __future__ import annotations

import contextlib
import sys
import warnings
from pathlib import Path

from fts_mj.cli import add_figure_args, add_scenario_args, scenario_from_args


def add_parser(sub, name):
    """The `fts-mj run` subcommand's arguments."""
    p = sub.add_parser(name, help="simulate a scenario (default: the paper's) and write its outputs")
    add_scenario_args(p)
    p.add_argument("--out", default="runs/paper", help="output folder (default: runs/paper)")
    p.add_argument("--force", action="store_true", help="replace a folder's run by a different one (the old run stays "
                   "until the new one is complete), or recompute a folder that already holds this run complete")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-video", action="store_true", help="skip the video <out>/sync.mp4")
    p.add_argument("--csv", action="store_true",
                   help="also write trajectory.csv: one row per logged step, columns t, x[i][j], ... (1-based)")
    add_figure_args(p, dpi=120)
    p.set_defaults(func=main)


def start_early(args):
    """Started by :func:`fts_mj.cli.main` before the run's heavy imports: the process that draws
    the figures (:class:`~fts_mj.analysis.figure_worker.FigureWorker`), whose own import of
    matplotlib then overlaps them and the run; None with --no-figures or where it cannot start."""
    if args.no_figures:
        return None
    from fts_mj.analysis.figure_worker import FigureWorker

    return FigureWorker.start()


class _Progress:
    def __init__(self, total_time: float, *, quiet: bool = False):
        from tqdm import tqdm

        self.bar = tqdm(total=round(total_time, 3), unit="sim-s", desc="simulating", disable=True if quiet else None,
                        file=sys.stderr, bar_format="{desc} {bar} {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]")
        self.last = 0.0
        self.total_time = total_time

    def __call__(self, k: int, steps: int) -> None:
        now = self.total_time * k / steps
        self.bar.update(now - self.last)
        self.last = now

    def close(self):
        self.bar.close()


def main(args) -> int:
    """Run the subcommand; returns the exit status."""
    from fts_mj.analysis.metrics import summarize
    from fts_mj.api import simulate
    from fts_mj.errors import DivergenceError, LawError
    from fts_mj.outputs import write_outputs
    from fts_mj.runfolder import FIGURES, RunFolder, handle_sigterm
    from fts_mj.studies.sweep import code_fingerprint

    handle_sigterm()
    worker = getattr(args, "early", None)  # the figure worker, or None (start_early)
    scenario = scenario_from_args(args)
    out = Path(args.out)
    # the files this command line writes: a folder holding them all, of this scenario and this
    # code, is this run already
    wanted = ["metrics.json", "trajectory.npz", "scenario.toml",
              *([] if args.no_figures else [f"{f}.{fmt}" for f in FIGURES for fmt in args.figure_formats]),
              *(["trajectory.csv"] if args.csv else []), *([] if args.no_video else ["sync.mp4"])]
    # locked for the whole run; outputs built in a staging folder and moved in as one set,
    # so a failed or interrupted run (or --force) never loses the run the folder held. The
    # figure worker is ended first on the way out (the inner context), so that none of its
    # processes still writes into the staging folder when the run folder removes it
    with RunFolder(out, scenario.to_toml(), force=args.force, code=code_fingerprint()) as folder, \
            (worker if worker is not None else contextlib.nullcontext()):
        if not args.force and folder.complete_as(wanted):
            print(f"{out}/ already complete: the same scenario, made by the same code, with every output asked for; "
                  "nothing recomputed (--force recomputes)")
            return 0
        bar = _Progress(scenario.sim.t_final, quiet=getattr(args, "quiet", False))
        try:
            result = simulate(scenario, progress=bar)
        except (DivergenceError, LawError) as exc:  # diverged, or a law failed mid-run: keep what ran
            bar.close()
            partial = getattr(exc, "result", None)
            if partial is not None and folder.holds_complete_run:
                how = "diverged" if isinstance(exc, DivergenceError) else "failed"
                print(f"the run in {out} is kept (the new one {how})", file=sys.stderr)
            elif partial is not None:
                write_outputs(folder.staging, partial, figures=not args.no_figures, csv=args.csv,
                              formats=args.figure_formats, dpi=args.dpi, worker=worker)
                folder.publish()
                print(f"partial trajectory saved in {out} (marked incomplete in metrics.json)", file=sys.stderr)
            raise
        bar.close()
        write_outputs(folder.staging, result, figures=not args.no_figures, csv=args.csv,
                      formats=args.figure_formats, dpi=args.dpi, worker=worker)
        print(summarize(result.metrics))
        if not args.no_video:  # after the run: rendering replays the logged trajectory
            from fts_mj.media.render import RenderError
            from fts_mj.media.video import write_run_video

            try:
                print(folder.shown(write_run_video(result.scenario, result.trajectory, folder.staging / "sync.mp4").describe()))
            except RenderError as exc:  # no GL on this machine: the run itself is complete
                warnings.warn(f"no video: {exc}", stacklevel=1)
        folder.publish()
    print(f"outputs in {out}/")
    return 0
