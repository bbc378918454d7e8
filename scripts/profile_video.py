#!/usr/bin/env python
"""Where the paper's video spends its time, per frame and per stage, tuned and reference.

    python scripts/profile_video.py [--frames 90] [--width 640] [--height 480] [--json]

Runs the paper's scenario, then makes ``--frames`` frames spread over its 15 s with the tuned
renderer and with the reference one (MuJoCo's defaults), each stage of a frame timed with the
thread's CPU clock (``fts_mj.media.profile``), and encodes them. llvmpipe rasterises in this
thread (``LP_NUM_THREADS=0``, set here unless the environment sets it), so that its work is
counted in the stage that causes it. Prints a table of milliseconds per frame, or with
``--json`` the two profiles as one JSON object.
"""
from __future__ import annotations

import argparse
import json
import os

os.environ.setdefault("LP_NUM_THREADS", "0")  # before any OpenGL context: Mesa reads it then

import fts_mj  # noqa: E402  (chooses MUJOCO_GL before mujoco is imported)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=90, help="frames profiled per renderer (default 90)")
    ap.add_argument("--width", type=int, default=640, help="pixels (default 640)")
    ap.add_argument("--height", type=int, default=480, help="pixels (default 480)")
    ap.add_argument("--json", action="store_true", help="print the profiles as JSON")
    args = ap.parse_args()

    from fts_mj.media.profile import STAGES, profile_frames

    scenario = fts_mj.load_scenario()
    traj = fts_mj.simulate(scenario).trajectory
    out = {name: profile_frames(scenario, traj, width=args.width, height=args.height, frames=args.frames,
                                reference=name == "reference") for name in ("tuned", "reference")}
    if args.json:
        print(json.dumps(out, indent=1))
        return
    print(f"{args.width}x{args.height}, {args.frames} frames of the paper's video, ms of CPU per frame "
          f"(LP_NUM_THREADS={os.environ['LP_NUM_THREADS']}, load {out['tuned']['load'][0]:.1f})")
    print(f"  {'stage':<10s} {'tuned':>8s} {'reference':>10s}")
    for stage in (*STAGES, "total_ms"):
        t, r = (out[k]["ms"].get(stage, out[k][stage] if stage == "total_ms" else 0.0) for k in ("tuned", "reference"))
        print(f"  {stage.removesuffix('_ms'):<10s} {t:8.2f} {r:10.2f}")
    print(f"  OpenGL draws {out['tuned']['rect']:.0%} of the tuned frame; two cores: at most "
          f"{2000 / out['tuned']['total_ms']:.0f} frames/s tuned, {2000 / out['reference']['total_ms']:.0f} reference")


if __name__ == "__main__":
    from fts_mj.cli import one_line_warnings

    one_line_warnings("profile_video")
    main()
