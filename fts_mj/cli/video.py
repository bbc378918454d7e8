"""fts-mj video / fts-mj snapshot: an MP4 or a PNG of a run, rendered off-screen.

Both simulate the scenario (``--config`` / ``--set``, default the paper's) unless ``--from``
names a folder written by ``fts-mj run``, whose trajectory.npz and scenario.toml are used.
"""
from __future__ import annotations

import sys
from pathlib import Path

from fts_mj.cli import add_scenario_args, scenario_from_args
from fts_mj.media.video import VIDEO_DEFAULTS

VIDEO_NAME = "sync.mp4"  # a run folder's video: part of the run's set



def add_parser(sub, name):
    """The `fts-mj video` or `fts-mj snapshot` subcommand's arguments (by ``name``)."""
    if name == "snapshot":
        p = sub.add_parser(name, help="render one frame of a run to a PNG")
        p.add_argument("--t", type=float, required=True, help="simulated time of the frame [s]")
        p.add_argument("--out", default="frame.png", help="PNG file (default: frame.png)")
    else:
        p = sub.add_parser(name, help="render a run to an MP4 video (H.264), off-screen")
        p.add_argument("--out", default="runs/paper/sync.mp4", help="MP4 file (default: runs/paper/sync.mp4)")
        p.add_argument("--fps", type=float, default=VIDEO_DEFAULTS["fps"], help="frames per second of video (default 30)")
        p.add_argument("--speed", type=float, default=VIDEO_DEFAULTS["speed"],
                       help="simulated seconds per second of video (default 1; 0.5 = slow motion)")
        p.add_argument("--start", type=float, default=None, help="first simulated second to show (default: the run's start)")
        p.add_argument("--end", type=float, default=None, help="last simulated second to show (default: the run's end)")
        p.add_argument("--workers", type=int, default=1,
                       help="processes rendering frames in parallel (default 1: Mesa already uses every core)")
        p.add_argument("--force", action="store_true",
                       help="--out DIR/sync.mp4 of a folder holding a run of another scenario: replace that run "
                            "by this video and its scenario.toml")
    add_scenario_args(p)
    p.add_argument("--from", dest="run_dir", metavar="RUN_DIR",
                   help="use the trajectory.npz and scenario.toml of a folder written by 'fts-mj run'")
    p.add_argument("--width", type=int, default=VIDEO_DEFAULTS["width"], help="pixels (even; default 1280)")
    p.add_argument("--height", type=int, default=VIDEO_DEFAULTS["height"], help="pixels (even; default 720)")
    p.add_argument("--msaa", type=int, default=None, choices=(0, 1, 2, 4, 8),
                   help="anti-aliasing samples per pixel (default: the scene's, 4; 0 renders about twice as fast)")
    p.set_defaults(func=main)


def load_run(args, scenario=None):
    """(scenario, trajectory): from --from RUN_DIR, or simulated from --config / --set
    (``scenario``: that scenario, already read by :func:`_scenario`)."""
    from fts_mj.errors import DivergenceError, OutputError
    from fts_mj.trajectory import Trajectory

    scenario = _scenario(args) if scenario is None else scenario
    if args.run_dir is None:
        from fts_mj.api import simulate

        _check_times(args, scenario.sim.t_final)  # before a simulation that would be wasted
        print(f"simulating {scenario.sim.t_final:g} s ...", file=sys.stderr)
        try:
            return scenario, simulate(scenario).trajectory
        except DivergenceError as exc:  # a diverging run is worth watching: film what was simulated
            partial = getattr(exc, "result", None)
            if partial is None or len(partial.trajectory) < 2:
                raise
            print(f"warning: {exc}; rendering the {partial.trajectory.t[-1]:.3f} s before it", file=sys.stderr)
            return scenario, partial.trajectory
    run = Path(args.run_dir)
    if not (run / "trajectory.npz").is_file():
        raise OutputError(f"--from {str(run)!r} lacks trajectory.npz: give a folder written by 'fts-mj run'")
    traj = Trajectory.load(run / "trajectory.npz")
    if args.command == "video" and len(traj) < 2:
        raise OutputError(f"--from {str(run)!r}: its trajectory.npz holds {len(traj)} logged row(s); a video needs "
                          "at least two (a run of more than sim.log_every steps); 'fts-mj snapshot' renders one frame")
    check_trajectory(scenario, traj, f"--from {str(run)!r}")
    return scenario, traj


# angles beyond this cannot be posed faithfully (float spacing 1.2e-7 rad at 1e9 rad), and no
# run reaches them: a run that diverges stops at its last finite state
_ANGLE_LIMIT = 1e9  # [rad]


def check_trajectory(scenario, traj, where: str) -> None:
    """Refuse, in one line naming ``where``, a trajectory that is not a run of ``scenario``
    (another number of arms or joints, times outside [0, sim.t_final], a leader that is not
    this scenario's x0(t)) or that cannot be drawn (t not increasing, non-finite or absurd
    angles [rad])."""
    import numpy as np

    from fts_mj.errors import TrajectoryError
    from fts_mj.simulation import Leader

    fix = "film a folder that 'fts-mj run' wrote, whose scenario.toml and trajectory.npz belong together"
    n = scenario.network.n_agents
    if traj.n_agents != n:
        raise TrajectoryError(f"{where}: trajectory.npz holds {traj.n_agents} arms but its scenario.toml has "
                              f"network.n_agents = {n}: {fix}")
    t = np.asarray(traj.t, dtype=float)
    if not np.isfinite(t).all() or (len(t) > 1 and not (np.diff(t) > 0).all()):
        k = int(np.argmax(~np.isfinite(t))) if not np.isfinite(t).all() else int(np.argmax(~(np.diff(t) > 0))) + 1
        raise TrajectoryError(f"{where}: trajectory.npz's time t is not finite and increasing (row {k}: t = "
                              f"{t[k]!r} s after {t[k - 1] if k else float('nan')!r} s): {fix}")
    if len(t) and (t[0] < -1e-9 or t[-1] > scenario.sim.t_final + scenario.sim.dt / 2):
        raise TrajectoryError(f"{where}: trajectory.npz spans [{t[0]:g}, {t[-1]:g}] s, outside its scenario's run "
                              f"[0, {scenario.sim.t_final:g}] s: {fix}")
    for name in ("x", "x0"):
        arr = np.asarray(getattr(traj, name), dtype=float)
        bad = ~np.isfinite(arr) | (np.abs(np.nan_to_num(arr)) > _ANGLE_LIMIT)
        if bad.any():
            row = int(np.argwhere(bad)[0][0])
            raise TrajectoryError(f"{where}: trajectory.npz's {name} holds {float(arr[tuple(np.argwhere(bad)[0])])!r} "
                                  f"rad at t = {t[row]:g} s: angles must be finite and within ±{_ANGLE_LIMIT:g} rad "
                                  f"to be drawn; {fix}")
    joints = len(scenario.leader.position if scenario.leader.kind == "ramp" else scenario.leader.offset)
    if traj.dof != joints:
        raise TrajectoryError(f"{where}: trajectory.npz holds arms of {traj.dof} joints but its scenario.toml's "
                              f"leader has {joints}: {fix}")
    x0, _ = Leader(scenario, traj.dof).series(t)
    err = np.abs(x0 - traj.x0)
    if len(t) and not (err <= 1e-9 * np.maximum(1.0, np.abs(x0))).all():
        row = int(np.argwhere(err > 1e-9 * np.maximum(1.0, np.abs(x0)))[0][0])
        raise TrajectoryError(f"{where}: trajectory.npz's leader is not its scenario's (x0 = {traj.x0[row].tolist()} "
                              f"rad at t = {t[row]:g} s, the scenario's leader gives {x0[row].tolist()}): a trajectory "
                              f"from another scenario; {fix}")


def _check_run_folder(args, scenario) -> None:
    """A video written into a folder of 'fts-mj run' must be of that run's scenario."""
    from fts_mj.errors import OutputError

    if args.command != "video" or args.force:
        return
    sibling = Path(args.out).parent / "scenario.toml"
    if sibling.is_file() and sibling.read_text() != scenario.to_toml():
        raise OutputError(f"{str(Path(args.out).parent)!r} holds a run of a different scenario: film it with "
                          f"--from {str(Path(args.out).parent)!r}, choose another --out, or pass --force")


def _check_times(args, t_final: float) -> None:
    from fts_mj.media.render import RenderError

    if args.command == "snapshot":
        if not 0.0 <= args.t <= t_final:
            raise RenderError(f"--t {args.t:g} is outside the run [0, {t_final:g}] s")
        return
    start = 0.0 if args.start is None else args.start
    end = t_final if args.end is None else args.end
    if not start < end:
        raise RenderError(f"the clip's end {end:g} s must come after its start {start:g} s")
    if not (0.0 <= start and end <= t_final):
        raise RenderError(f"the clip [{start:g}, {end:g}] s must lie within the run [0, {t_final:g}] s")
    from fts_mj.media.video import frame_times

    frame_times(start, end, fps=args.fps, speed=args.speed)  # refuses a frame count too large


def main(args) -> int:
    """Run the subcommand; returns the exit status."""
    from fts_mj.media.video import check_request
    from fts_mj.runfolder import handle_sigterm

    handle_sigterm()  # like Ctrl-C: the temporary file of the video being written is removed

    if args.command == "snapshot":
        check_request(args.out, suffix=".png", width=args.width, height=args.height, samples=args.msaa)
    else:
        check_request(args.out, suffix=".mp4", width=args.width, height=args.height, fps=args.fps,
                      speed=args.speed, samples=args.msaa)
    if getattr(args, "workers", 1) < 1:
        from fts_mj.media.render import RenderError

        raise RenderError(f"--workers {args.workers} must be at least 1")
    out = Path(args.out)
    if args.command == "video" and out.name == VIDEO_NAME:
        return _into_run_folder(args, out)
    _refuse_run_file(args, out)
    print(_render(args, load_run(args), out))
    return 0


def _refuse_run_file(args, out: Path) -> None:
    """A file of another name than a run's video, but named as one of a run's files, in a run
    folder: it would replace a file of that run's set with a render."""
    from fts_mj.errors import OutputError
    from fts_mj.runfolder import RUN_FILES, is_run_folder

    if out.name in RUN_FILES and is_run_folder(out.parent):
        raise OutputError(f"--out {str(out)!r} would replace the run's own {out.name} in {str(out.parent)!r}; "
                          "choose another file name")


def _into_run_folder(args, out: Path) -> int:
    """``--out DIR/sync.mp4``: the video joins the run of DIR when it is of the same scenario, or
    makes DIR a set of its own (the video and its scenario.toml; with --force over another run,
    that run's files go): never a mixed set, and the manifest always true."""
    from fts_mj.runfolder import RunFolder

    scenario = _scenario(args)
    with RunFolder(out.parent, scenario.to_toml(), force=args.force, adding=True) as folder:
        message = _render(args, load_run(args, scenario), folder.staging / out.name)
        folder.publish()
    print(folder.shown(message))
    return 0


def _scenario(args):
    """The scenario a video shows: the --from folder's scenario.toml, else --config / --set."""
    from fts_mj.errors import OutputError, ScenarioError
    from fts_mj.scenario import load_scenario

    if args.run_dir is None:
        return scenario_from_args(args)
    if args.config or args.overrides:
        raise ScenarioError("--from takes the run's own scenario.toml; leave out --config and --set")
    toml = Path(args.run_dir) / "scenario.toml"
    if not toml.is_file():
        raise OutputError(f"--from {args.run_dir!r} lacks scenario.toml: give a folder written by 'fts-mj run'")
    return load_scenario(toml)


def _render(args, run, out: Path) -> str:
    from fts_mj.media.video import snapshot, write_video

    scenario, traj = run
    if args.command == "snapshot":
        path = snapshot(scenario, traj, args.t, out, width=args.width, height=args.height, samples=args.msaa)
        return f"wrote {path}"
    info = write_video(scenario, traj, out, fps=args.fps, width=args.width, height=args.height,
                       speed=args.speed, samples=args.msaa, t_start=args.start, t_end=args.end,
                       workers=args.workers)
    return info.describe()
