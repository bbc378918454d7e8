"""fts-mj run: simulate a scenario and write its trajectory, metrics, figures."""
from __future__ import annotations

import sys
import warnings
from pathlib import Path

from fts_mj.cli import add_figure_args, add_scenario_args, scenario_from_args



def add_parser(sub, name):
    p = sub.add_parser(name, help="simulate a scenario (default: the paper's) and write its outputs")
    add_scenario_args(p)
    p.add_argument("--out", default="runs/paper", help="output folder (default: runs/paper)")
    p.add_argument("--force", action="store_true", help="replace a folder's run by a different one (the old run stays until the new one is complete)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-video", action="store_true", help="skip the video <out>/sync.mp4")
    p.add_argument("--csv", action="store_true",
                   help="also write trajectory.csv: one row per logged step, columns t, x[i][j], ... (1-based)")
    add_figure_args(p, dpi=120)
    p.set_defaults(func=main)


class _Progress:
    def __init__(self, total_time: float):
        from tqdm import tqdm

        self.bar = tqdm(total=round(total_time, 3), unit="sim-s", desc="simulating", disable=None,
                        file=sys.stderr, bar_format="{desc} {bar} {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]")
        self.last = 0.0
        self.total_time = total_time

    def __call__(self, k: int, steps: int) -> None:
        now = self.total_time * k / steps
        self.bar.update(now - self.last)
        self.last = now

    def close(self):
        self.bar.close()


def write_outputs(out: Path, result, *, figures: bool = True, csv: bool = False, formats=("png",),
                  dpi: int = 120) -> list[Path]:
    from fts_mj.atomic import write_json, write_text
    from fts_mj.analysis.plots import paper_figures

    out.mkdir(parents=True, exist_ok=True)
    result.trajectory.save(out / "trajectory.npz")
    write_json(out / "metrics.json", result.metrics)
    written = [out / "trajectory.npz", out / "metrics.json"]
    if csv:
        result.trajectory.save(out / "trajectory.csv")
        written.append(out / "trajectory.csv")
    if figures and len(result.trajectory):
        written += paper_figures(result.trajectory, result.metrics["rest_intervals"], out, formats=formats, dpi=dpi)
    write_text(out / "scenario.toml", result.scenario.to_toml())
    written.append(out / "scenario.toml")
    return written


def summary(metrics: dict) -> str:
    def f(v, unit=""):
        return "never" if v is None else (f"{v:.3f}{unit}" if isinstance(v, float) else str(v))

    lines = [
        f"{metrics['n_agents']} arms, {metrics['steps']} steps of {metrics['dt']:g} s "
        f"in {metrics['wall_time_s']:.2f} s wall ({metrics['steps_per_second']:.0f} steps/s)",
        f"network: lambda_min(H) = {metrics['lambda_min_H']:.5f}; rest ratio max = {metrics['rest_ratio_max']:.3f} "
        f"(tolerable {metrics['epsilon_tolerable']:.4f}); rho = {metrics['rho']:.3f} s, mu = {metrics['mu']:.3f} s",
        "settling (to tolerance):  position {} (<= {:g} rad), velocity {} (<= {:g} rad/s), estimator {} (<= {:g} rad/s)".format(
            f(metrics["settling_time_position"], " s"), metrics["tolerance_position"],
            f(metrics["settling_time_velocity"], " s"), metrics["tolerance_velocity"],
            f(metrics["settling_time_estimator"], " s"), metrics["tolerance_estimator"]),
        "final errors: position {:.3e} rad, velocity {:.3e} rad/s, estimator {:.3e} rad/s; max |tau| {:.1f} N m".format(
            metrics["final_position_error"] or 0.0, metrics["final_velocity_error"] or 0.0,
            metrics["final_estimator_error"] or 0.0, metrics["max_abs_torque"] or 0.0),
    ]
    return "\n".join(lines)


def main(args) -> int:
    from fts_mj.errors import DivergenceError
    from fts_mj.runfolder import RunFolder, handle_sigterm
    from fts_mj.api import simulate

    handle_sigterm()
    scenario = scenario_from_args(args)
    out = Path(args.out)
    # locked for the whole run; outputs built in a staging folder and moved in as one set,
    # so a failed or interrupted run (or --force) never loses the run the folder held
    with RunFolder(out, scenario.to_toml(), force=args.force) as folder:
        bar = _Progress(scenario.sim.t_final)
        try:
            result = simulate(scenario, progress=bar)
        except DivergenceError as exc:
            bar.close()
            partial = getattr(exc, "result", None)
            if partial is not None and folder.holds_complete_run:
                print(f"the run in {out} is kept (the new one diverged)", file=sys.stderr)
            elif partial is not None:
                write_outputs(folder.staging, partial, figures=not args.no_figures, csv=args.csv,
                              formats=args.figure_formats, dpi=args.dpi)
                folder.publish()
                print(f"partial trajectory saved in {out} (marked incomplete in metrics.json)", file=sys.stderr)
            raise
        bar.close()
        write_outputs(folder.staging, result, figures=not args.no_figures, csv=args.csv,
                      formats=args.figure_formats, dpi=args.dpi)
        print(summary(result.metrics))
        if not args.no_video:  # after the run: rendering replays the logged trajectory
            from fts_mj.cli.video import video_of_run
            from fts_mj.media.render import RenderError

            try:
                print(folder.shown(video_of_run(result, folder.staging / "sync.mp4")))
            except RenderError as exc:  # no GL on this machine: the run itself is complete
                warnings.warn(f"no video: {exc}", stacklevel=1)
        folder.publish()
    print(f"outputs in {out}/")
    return 0
