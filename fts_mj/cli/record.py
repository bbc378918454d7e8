"""fts-mj export rerun RUN --out run.rrd: a finished run as a Rerun recording."""
from __future__ import annotations

from pathlib import Path


def add_parser(sub, name):
    """The `fts-mj export` subcommand's arguments (one format so far: rerun)."""
    p = sub.add_parser(name, help="write a finished run in another tool's format (rerun: a .rrd recording)")
    formats = p.add_subparsers(dest="format", required=True, metavar="FORMAT")
    r = formats.add_parser("rerun", help="a Rerun recording: arms, the leader's ghost, link states, errors, torques")
    r.add_argument("run", metavar="RUN", help="a folder written by 'fts-mj run' (scenario.toml, trajectory.npz)")
    r.add_argument("--out", required=True, help="the .rrd file to write")
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the subcommand; returns the exit status."""
    from fts_mj.atomic import check_replaceable
    from fts_mj.cli.video import check_trajectory
    from fts_mj.errors import OutputError
    from fts_mj.media.recording import write_recording
    from fts_mj.scenario import load_scenario
    from fts_mj.trajectory import Trajectory

    run, out = Path(args.run), Path(args.out)
    if out.suffix != ".rrd":
        raise OutputError(f"--out {args.out!r}: a Rerun recording is a .rrd file, e.g. {str(out.with_suffix('.rrd'))!r}")
    for name in ("scenario.toml", "trajectory.npz"):
        if not (run / name).is_file():
            raise OutputError(f"RUN {args.run!r} lacks {name}: give a folder written by 'fts-mj run'")
    check_replaceable(out)
    scenario = load_scenario(run / "scenario.toml")
    traj = Trajectory.load(run / "trajectory.npz")
    check_trajectory(scenario, traj, f"RUN {args.run!r}")
    write_recording(scenario, traj, out)
    print(f"wrote {out} ({len(traj)} time points, {traj.n_agents} arms, {len(traj.links)} links)")
    return 0
