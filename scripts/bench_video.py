#!/usr/bin/env python
"""Frames per second of video making (render + H.264 encode) at 640x480, side by side.

    python scripts/bench_video.py [--frames 150] [--width 640] [--height 480] [--repeat 2]

Each variant renders the same frames of the paper's scenario (first seconds, simulated once)
with ``fts_mj.media.video.write_video`` into a temporary MP4; the figure is frames / wall time of
the whole call (renderer set-up included, so it is what a user waits for). "reference" is the
path before the renderer was tuned (MuJoCo's 28-sided round geoms and 200 x 200-quad floor,
each frame written to ffmpeg before the next is rendered: ``reference=True``); "tuned" is
today's (fewer sides, a floor of 4 quads, the background baked once and only the part of the
frame anything moving can reach drawn, the HUD and ffmpeg's pipe in a feed thread; where each
frame's CPU goes: scripts/profile_video.py). The
other variants change the anti-aliasing (llvmpipe draws 2 samples as 4) and the process pool,
and two render without encoding. Timings on a shared machine are noisy: the variants are run
in turn, ``--repeat`` times, and the best of each is printed.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import fts_mj  # noqa: F401  (chooses MUJOCO_GL before mujoco is imported)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="example:\n  python scripts/bench_video.py --frames 60 --repeat 1")
    ap.add_argument("--frames", type=int, default=150, help="frames rendered per measurement (default 150)")
    ap.add_argument("--width", type=int, default=640, help="pixels (default 640)")
    ap.add_argument("--height", type=int, default=480, help="pixels (default 480)")
    ap.add_argument("--repeat", type=int, default=2, help="measurements per figure, the best is kept (default 2)")
    ap.add_argument("--fps", type=float, default=30.0, help="frames per second of the test video (default 30)")
    args = ap.parse_args()

    from fts_mj.media.render import SceneRenderer
    from fts_mj.media.video import frame_states, frame_times, graph_links, run_span, write_video

    duration = args.frames / args.fps
    scenario = fts_mj.load_scenario().replace({"sim.t_final": max(duration, 1.0), "schedule.clip_to_run": True})
    traj = fts_mj.simulate(scenario).trajectory
    w, h = args.width, args.height
    tmp = Path(tempfile.mkdtemp(prefix="bench_video."))

    def video(samples, workers, reference=False):
        def run():
            t = time.perf_counter()
            info = write_video(scenario, traj, tmp / "b.mp4", fps=args.fps, width=w, height=h, samples=samples,
                               workers=workers, t_end=duration, progress=False, reference=reference)
            return info.frames, time.perf_counter() - t
        return run

    def render_only(samples, reference=False):
        def run():
            t = time.perf_counter()
            with SceneRenderer(scenario, links=graph_links(traj), width=w, height=h, samples=samples,
                               reference=reference) as r:
                states = frame_states(scenario, traj, frame_times(0.0, duration, fps=args.fps, speed=1.0),
                                      links=r.links)
                for s in states:
                    r.render(s)
            return len(states), time.perf_counter() - t
        return run

    variants = [
        ("render only, reference, 4x MSAA (MuJoCo's default)", render_only(None, reference=True)),
        ("render only, tuned, 4x MSAA", render_only(None)),
        ("render only, tuned, no MSAA", render_only(0)),
        ("render + encode, reference, 4x MSAA, 1 process", video(None, 1, reference=True)),
        ("render + encode, tuned, 4x MSAA, 1 process", video(None, 1)),
        ("render + encode, tuned, no MSAA, 1 process", video(0, 1)),
        ("render + encode, tuned, 4x MSAA, 2 render processes", video(None, 2)),
    ]
    print(f"{w}x{h}, {args.frames} frames at {args.fps:g} fps, best of {args.repeat} (frames/s, wall incl. set-up)")
    best = {name: 0.0 for name, _ in variants}
    for _ in range(args.repeat):  # interleaved, so a burst of load elsewhere hits every variant
        for name, run in variants:
            n, wall = run()
            best[name] = max(best[name], n / wall)
    for name, _ in variants:
        print(f"  {name:<56s} {best[name]:7.1f} frames/s")
    size = (tmp / "b.mp4").stat().st_size if (tmp / "b.mp4").exists() else 0
    print(f"last MP4: {size / 1024:.0f} KiB for {duration:.1f} s of video")


if __name__ == "__main__":
    from fts_mj.cli import one_line_warnings

    one_line_warnings("bench_video")
    main()
