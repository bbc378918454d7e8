"""Where a video's time goes: each stage of making a frame, timed on its own.

A frame passes through these stages (:class:`~fts_mj.media.render.SceneRenderer` marks each
end, :mod:`fts_mj.media.video` runs them):

- ``scene``: the logged row into ``MjData``, ``mj_forward``, ``mjv_updateScene``, the ghost
  (a second ``mj_forward``), the links, the saturation markers, the backdrop;
- ``submit``: ``mjr_render``, MuJoCo's OpenGL calls; llvmpipe transforms and bins the
  triangles here, in the calling thread;
- ``rasterise``: ``glFinish``, llvmpipe rasterising, shading and blending every sample;
- ``read``: ``mjr_readPixels``, the multisample resolve and the copy out of OpenGL;
- ``compose``: the part read pasted into the baked background (the tuned renderer only);
- ``hud``: the labels and text drawn in numpy (:meth:`~fts_mj.media.render.SceneRenderer.draw_hud`);
- ``encode``: ffmpeg converting RGB to YUV 4:2:0 and x264 encoding, in its own process (its
  CPU time, from the operating system's account of the finished child), and the writes to its
  pipe.

The stages run one after the other in one thread, each timed with that thread's CPU clock.
With ``LP_NUM_THREADS=0`` in the environment before the first OpenGL context is made
(``scripts/profile_video.py`` sets it), llvmpipe rasterises in the calling thread too, so
``rasterise`` is its CPU time; with its own threads, ``rasterise`` is only the wait for them.
The CPU a frame costs in all is the sum; two cores give at most ``2000 / sum`` frames/s.
"""
from __future__ import annotations

import os
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

STAGES = ("scene", "submit", "rasterise", "read", "compose", "hud", "encode")


def profile_frames(scenario, traj, *, width: int = 640, height: int = 480, frames: int = 90,
                   reference: bool = False, samples: int | None = None) -> dict:
    """Milliseconds of CPU per frame in each of :data:`STAGES` for ``frames`` frames spread over
    the run ``traj`` of ``scenario`` at ``width`` x ``height``, with the tuned renderer or
    (``reference``) MuJoCo's defaults. Returns ``{"ms": {stage: ms}, "total_ms", "frames",
    "width", "height", "reference", "lp_num_threads", "rect", "load"}``; ``rect`` is the
    fraction of the frame OpenGL draws each frame (1 for the reference)."""
    from fts_mj.media.render import SceneRenderer, graph_links
    from fts_mj.media.video import encode, frame_states, frame_times, run_span

    lo, hi = run_span(traj)
    times = np.linspace(lo, hi, frames, endpoint=False)
    states = frame_states(scenario, traj, times, links=graph_links(traj))
    spent = dict.fromkeys(STAGES, 0.0)
    clock = time.thread_time
    with SceneRenderer(scenario, links=graph_links(traj), width=width, height=height, samples=samples,
                       reference=reference, fit=states) as r:  # fitted to its frames, as a video's is
        for s in states[:2]:  # the first frames compile llvmpipe's shaders
            r.render(s)
        last = [clock()]

        def mark(stage: str) -> None:
            now = clock()
            spent[stage] += now - last[0]
            last[0] = now

        r.mark = mark
        out = []
        for s in states:
            last[0] = clock()
            frame = r.render_scene(s)
            last[0] = clock()
            r.draw_hud(frame, s)
            mark("hud")
            out.append(frame)
        r.mark = None
        if reference:
            rect = 1.0
        else:
            left, top, right, bottom = r.backdrop_rect
            rect = (right - left) * (bottom - top) / (width * height)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall = time.thread_time()
    with tempfile.TemporaryDirectory(prefix="fts_mj_profile.") as tmp:
        encode(iter(out), Path(tmp) / "profile.mp4", width=width, height=height, fps=30.0, progress=False,
               overlap=False)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    spent["encode"] = (time.thread_time() - wall) + (after.ru_utime - children.ru_utime) + (after.ru_stime - children.ru_stime)
    ms = {k: 1e3 * v / frames for k, v in spent.items()}
    return {"ms": ms, "total_ms": sum(ms.values()), "frames": frames, "width": width, "height": height,
            "reference": reference, "lp_num_threads": os.environ.get("LP_NUM_THREADS"), "rect": rect,
            "load": list(os.getloadavg())}
