#!/usr/bin/env python
"""The paper's media in one go: Figures 3-5, the synchronization video, a few stills.

    python scripts/make_paper_media.py [--out runs/paper] [--speed 1] [--width 1280 --height 720]

Simulates the paper's Section 4 scenario once (or takes ``--config`` / ``--set``), writes the
run's outputs as ``fts-mj run`` does (metrics.json, trajectory.npz, scenario.toml and the
figures fig3_estimator.png, fig4_position.png, fig5_velocity.png), then sync.mp4 and stills
at a few telling moments: the start, the middle of the first rest interval, the first frame
after communication resumes, and the end.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import fts_mj  # noqa: F401  (chooses MUJOCO_GL before mujoco is imported)


def main(argv=None) -> int:
    from fts_mj.cli import add_scenario_args, scenario_from_args
    from fts_mj.analysis.metrics import summarize
    from fts_mj.outputs import write_outputs
    from fts_mj.media.video import SceneRenderer, frame_states, graph_links, write_video

    from fts_mj.cli import add_figure_args

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="example:\n  python scripts/make_paper_media.py --out runs/paper --figure-format png,pdf")
    add_scenario_args(ap)
    ap.add_argument("--out", default="runs/paper", help="output folder (default: runs/paper)")
    ap.add_argument("--fps", type=float, default=30.0, help="frames per second of the video (default 30)")
    ap.add_argument("--speed", type=float, default=1.0, help="simulated seconds per second of video (default 1)")
    ap.add_argument("--width", type=int, default=1280, help="pixels (even; default 1280)")
    ap.add_argument("--height", type=int, default=720, help="pixels (even; default 720)")
    add_figure_args(ap, dpi=120)
    args = ap.parse_args(argv)

    scenario = scenario_from_args(args)
    out = Path(args.out)
    result = fts_mj.simulate(scenario)
    for p in write_outputs(out, result, figures=True, formats=args.figure_formats, dpi=args.dpi):
        print(f"wrote {p}")
    print(summarize(result.metrics))
    info = write_video(scenario, result.trajectory, out / "sync.mp4", fps=args.fps, width=args.width,
                       height=args.height, speed=args.speed)
    print(info.describe())

    import imageio.v3 as iio

    from fts_mj.atomic import atomic_path

    traj = result.trajectory
    rest = result.metrics["rest_intervals"]
    moments = {"start": float(traj.t[0]), "end": float(traj.t[-1])}
    if rest:
        moments["first_rest"] = (rest[0][0] + rest[0][1]) / 2
        moments["resumed"] = float(rest[0][1])
    with SceneRenderer(scenario, links=graph_links(traj), width=args.width, height=args.height) as r:
        for name, t in sorted(moments.items(), key=lambda kv: kv[1]):
            frame = r.render(frame_states(scenario, traj, [t], links=r.links)[0])
            path = out / f"still_{name}.png"
            with atomic_path(path) as tmp:
                iio.imwrite(tmp, frame, extension=".png")
            print(f"wrote {path} (t = {t:.3f} s)")
    return 0


if __name__ == "__main__":
    from fts_mj.cli import one_line_warnings
    from fts_mj.errors import FtsMjError

    one_line_warnings("make_paper_media")

    try:
        sys.exit(main())
    except FtsMjError as exc:
        print(f"make_paper_media: error: {exc}", file=sys.stderr)
        sys.exit(2)
