"""Videos and stills of a logged run: frames sampled on the video's clock, encoded to H.264.

The video clock follows simulated time: frame k shows the logged row at or just before
``t_start + k * speed / fps``, so a clip lasts ``(t_end - t_start) / speed`` seconds and has
that many times ``fps`` frames. Frames are replays of logged rows (see :mod:`fts_mj.media.render`);
the physics is never touched. Every file is written under a temporary name and renamed, so a
failure or Ctrl-C leaves no half-written video behind.

Making a video is a pipeline over three processors' worth of work on two cores: this thread
sets up each frame's scene and waits for llvmpipe's threads to rasterise it; a feed thread
draws the HUD on the frame before and writes it to ffmpeg's pipe; ffmpeg converts it to
YUV 4:2:0 and x264 encodes it in threads of its own.
"""
from __future__ import annotations

import math
import os
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fts_mj.atomic import atomic_path
from fts_mj.media.render import FrameState, RenderError, SceneRenderer, check_size, graph_links

CRF = 23  # x264 constant rate factor: its default quality; flat shaded scenes compress well
# x264 speed/size trade-off: encoding shares the 2 cores with rendering. superfast against
# veryfast on 150 frames of the paper's video at 640x480: 6.4 vs 8.3 ms of CPU a frame, the
# decoded frames as close to the rendered ones or closer (PSNR 37.3 vs 35.9 dB, worst 8x8 block
# 46.6 vs 50.7 levels), the file 2.6 times larger (262 vs 102 kB: flat shading compresses well)
PRESET = "superfast"


@dataclass(frozen=True)
class VideoInfo:
    """What writing a video produced: file, frames, fps, duration [s], size [bytes], wall time [s]."""

    path: Path
    frames: int
    fps: float
    duration_s: float  # of the video
    size_bytes: int
    wall_s: float  # rendering + encoding

    @property
    def frames_per_second(self) -> float:
        """Rendering and encoding speed [frames/s]."""
        return self.frames / self.wall_s if self.wall_s > 0 else float("inf")

    def describe(self) -> str:
        """One line: where, how many frames, how long, how big, how fast."""
        return (f"wrote {self.path}: {self.frames} frames, {self.duration_s:.2f} s at {self.fps:g} fps, "
                f"{self.size_bytes / 1e6:.2f} MB, {self.frames_per_second:.1f} frames/s")


def run_span(traj) -> tuple[float, float]:
    """[t_start, t_end) that the trajectory covers: the last row lasts one logging interval."""
    if len(traj) == 0:
        raise RenderError("the trajectory is empty: nothing to render")
    step = float(traj.t[1] - traj.t[0]) if len(traj) > 1 else 0.0
    return float(traj.t[0]), float(traj.t[-1]) + step


MAX_FPS = 240.0  # frames per second of video: above that no player shows the frames
# ffmpeg refuses frame rates far below 1 (its time base is a ratio of 32-bit integers: 1e-9
# failed with its own error); under 1 frame per second a video is a slide show: slow the
# motion with --speed instead
MIN_FPS = 1.0
MAX_FRAMES = 1_000_000  # frames of one video (~9 h at 30 fps): more is a typo, not a film


def frame_times(t_start: float, t_end: float, *, fps: float, speed: float) -> np.ndarray:
    """Simulated times of the frames: ``floor((t_end - t_start) / speed * fps)`` of them."""
    if not (fps > 0 and math.isfinite(fps)):
        raise RenderError(f"fps = {fps!r} must be a positive number")
    if fps < MIN_FPS:
        raise RenderError(f"fps = {fps!r} is below the smallest allowed, {MIN_FPS:g} frame per second: for slow "
                          f"motion lower --speed instead (0.5 = half speed)")
    if fps > MAX_FPS:
        raise RenderError(f"fps = {fps!r} is above the largest allowed, {MAX_FPS:g} "
                          f"(one simulated second would take {fps / speed:.3g} frames at speed {speed:g})")
    if not (speed > 0 and math.isfinite(speed)):
        raise RenderError(f"speed = {speed!r} must be a positive number (1 = real time, 0.5 = half speed)")
    frames = (t_end - t_start) / speed * fps
    if frames > MAX_FRAMES:
        raise RenderError(f"the video would have {frames:.3g} frames ({t_end - t_start:g} s at speed {speed:g}, "
                          f"{fps:g} fps), more than the {MAX_FRAMES} allowed: raise --speed or shorten the clip")
    n = int(math.floor(frames + 1e-6))
    return t_start + np.arange(max(n, 1)) * (speed / fps)


def _oldest(ages: np.ndarray) -> float:
    """The largest finite age [s] of a link's directions; NaN when none has data in use."""
    finite = ages[np.isfinite(ages)]
    return float(finite.max()) if len(finite) else float("nan")


def frame_states(scenario, traj, times, *, links) -> list[FrameState]:
    """One :class:`FrameState` per time, from the logged row at or before it. ``links`` are the
    (a, b) node pairs to colour, each on when every logged direction of it delivered at that
    row (``traj.delivered``): what the run's gate did, whatever gate it was. With logged ages
    (``traj.age``) each link also carries the age of the data it uses (see ``FrameState.ages``).
    The REST badge is the global schedule (``traj.schedule_up``; for a run saved before that
    array existed, the scenario's schedule as the run built it), not whether a link delivered."""
    if traj.n_agents != scenario.network.n_agents:
        raise RenderError(f"the trajectory has {traj.n_agents} arms but the scenario has "
                          f"network.n_agents = {scenario.network.n_agents}")
    index = {(int(s), int(r)): e for e, (s, r) in enumerate(np.asarray(traj.links))}
    directions = [[index[d] for d in ((a, b), (b, a)) if d in index] for a, b in links]
    rows = np.clip(np.searchsorted(traj.t, np.asarray(times) + 1e-9, side="right") - 1, 0, len(traj) - 1)
    err = traj.position_error
    up = traj.schedule_up
    if up is None:
        from fts_mj.network.build import run_schedule

        up = run_schedule(scenario).communicating_at(traj.t)
    # with a torque limit the log holds what the law asked for: a joint is saturated where the
    # applied torque differs from it (the motor clipped it)
    clipped = None if traj.tau_command is None else ~np.isclose(traj.tau, traj.tau_command, rtol=1e-12, atol=1e-12)
    out = []
    for r in rows:
        delivered = traj.delivered[r]
        on = np.array([bool(d) and bool(delivered[d].all()) for d in directions], dtype=bool)
        ages = None
        if traj.age is not None:  # the state's (exchange 1) age, the older direction; NaN: nothing in use
            ages = np.array([_oldest(traj.age[r, d, 0]) for d in directions])
        out.append(FrameState(float(traj.t[r]), traj.x[r], traj.x0[r], on, bool(up[r]),
                              float(err[r]), None if clipped is None else clipped[r], ages))
    return out


# ---- parallel rendering: one SceneRenderer per worker process -----------------------------------
_worker: SceneRenderer | None = None


def _init_worker(scenario, links, width, height, samples, reference=False, fit=None):
    global _worker
    # one rasteriser thread per process: the processes are the parallelism (Mesa's llvmpipe
    # would otherwise start one thread per core in each of them)
    os.environ.setdefault("LP_NUM_THREADS", "1")
    _worker = SceneRenderer(scenario, links=links, width=width, height=height, samples=samples, reference=reference,
                            fit=fit)


def _render_in_worker(state):
    return _worker.render(state)


def _frames(scenario, links, states, width, height, samples, workers, renderer=None, reference=False,
            scene_only=False):
    """Rendered frames in order; ``workers`` > 1 renders them in a pool of processes.
    ``scene_only`` (one process): (scene, state) pairs instead, the HUD left to
    :meth:`~fts_mj.media.render.SceneRenderer.draw_hud` (in the encoder's feed thread)."""
    if workers <= 1:
        own = renderer is None
        r = renderer or SceneRenderer(scenario, links=links, width=width, height=height, samples=samples,
                                      reference=reference)
        try:
            for s in states:
                yield (r.render_scene(s), s) if scene_only else r.render(s)
        finally:
            if own:
                r.close()
        return
    import multiprocessing as mp

    from fts_mj.interrupts import deferred

    pool = None
    try:
        # spawn: a forked child would inherit the parent's GL context, which is not fork-safe.
        # A Ctrl-C inside Pool() would leave a half-built pool (workers started, no handle to
        # end them) whose finalizer could hang the exit: held back until pool is assigned
        with deferred():
            pool = mp.get_context("spawn").Pool(workers, initializer=_init_worker,
                                                initargs=(scenario, links, width, height, samples, reference,
                                                          states))
        yield from pool.imap(_render_in_worker, states, chunksize=4)
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()


def _progress(total: int, desc: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", desc=desc, disable=None if enabled else True, file=sys.stderr)


class _Feed:
    """A thread that hands frames to ffmpeg while the caller renders the next ones.

    The pipe to ffmpeg holds 64 KiB, a frame ~1 MB: a frame written from the rendering thread
    waits until ffmpeg has read it, which it does between the frames x264 encodes. Here the
    caller puts frames in a bounded queue and returns to rendering; this thread writes them in
    order. Only this thread touches imageio's writer (a generator) until :meth:`finish` or
    :meth:`abort` has joined it; a failure of ffmpeg is raised in the caller's next put."""

    def __init__(self, writer, frame_bytes: int, finish_frame):
        import queue
        import threading

        self.writer = writer
        self.finish_frame = finish_frame
        # a few frames in hand ride out a slow frame either side; 64 MB at most (8K frames are 200 MB)
        self.queue = queue.Queue(max(2, min(8, (64 << 20) // max(frame_bytes, 1))))
        self.error: BaseException | None = None
        self.stopping = False
        self.thread = threading.Thread(target=self._run, name="fts-mj video feed", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            while True:
                frame = self.queue.get()
                if frame is None or self.stopping:
                    return
                self.writer.send(self.finish_frame(frame))
        except BaseException as exc:  # ffmpeg gone (its own error): the caller raises it
            self.error = exc

    def put(self, frame) -> None:
        """Queue ``frame`` (None: no more frames), raising the thread's error if it failed."""
        import queue

        while True:
            if self.error is not None:
                raise self.error
            if not self.thread.is_alive() and frame is not None:
                raise RenderError("the video encoder's feed stopped")
            try:
                self.queue.put(frame, timeout=0.1)
                return
            except queue.Full:
                continue

    def finish(self) -> None:
        """Wait until every queued frame is in ffmpeg; raise the thread's error if any."""
        self.put(None)
        self.thread.join()
        if self.error is not None:
            raise self.error

    def abort(self) -> None:
        """Stop after the frame being written (ffmpeg does not get the user's Ctrl-C: it keeps
        reading), dropping the queued ones."""
        import queue

        self.stopping = True
        while True:
            try:
                self.queue.get_nowait()
            except queue.Empty:
                break
        self.queue.put(None)
        self.thread.join(timeout=10.0)


def _contiguous(frame):
    return np.ascontiguousarray(frame)


class _Abandon(BaseException):
    """Thrown into imageio's writer: a BaseException makes it kill ffmpeg at once, where
    closing it would wait for ffmpeg to encode every frame it holds (seconds, for a video about
    to be deleted)."""


def _kill(writer) -> None:
    """End ffmpeg now (the video is abandoned: its temporary file is removed next)."""
    try:
        writer.throw(_Abandon())
    except _Abandon:
        pass
    except Exception:  # ffmpeg may already be gone
        pass


def encode(frames, path, *, width: int, height: int, fps: float, total: int | None = None,
           progress: bool = True, overlap: bool = True, finish=None) -> int:
    """Encode (height, width, 3) uint8 frames to an H.264 MP4 at ``path``, atomically; return the count.

    ``finish``: when given, ``frames`` yields items and ``finish(item)`` makes each one's frame
    (the HUD drawn on a rendered scene). ``overlap`` (default) finishes the frames and writes
    them to ffmpeg from a thread of their own (:class:`_Feed`), so that this work overlaps
    rendering the next ones; False does it before the next is taken (the path before, for
    ``fts-mj bench``)."""
    finish = _contiguous if finish is None else finish
    import imageio_ffmpeg

    from fts_mj.interrupts import deferred

    path = Path(path)
    count = 0
    bar = _progress(total, f"rendering {path.name}", progress)
    try:
        with atomic_path(path) as tmp:
            # the temporary name ends in .part: name the container, ffmpeg cannot guess it
            writer = imageio_ffmpeg.write_frames(
                str(tmp), (width, height), fps=fps, codec="libx264", quality=None, macro_block_size=2,
                ffmpeg_log_level="error",
                output_params=["-crf", str(CRF), "-preset", PRESET, "-movflags", "+faststart", "-f", "mp4"])
            feed = None
            try:
                # starting ffmpeg forks (imageio-ffmpeg's Popen has a preexec_fn), and a Ctrl-C
                # that lands in the fork's at-fork hooks (logging's) is only printed, "Exception
                # ignored": the video went on to the end. Held back until ffmpeg has started,
                # then raised here, where ffmpeg is killed as for any other interruption
                with deferred():
                    writer.send(None)
                feed = _Feed(writer, width * height * 3, lambda item: _contiguous(finish(item))) if overlap else None
                for item in frames:
                    if feed is None:
                        writer.send(_contiguous(finish(item)))
                    else:
                        feed.put(item)
                    count += 1
                    bar.update(1)
                if feed is not None:
                    feed.finish()
            except BaseException:
                if feed is not None:
                    feed.abort()
                _kill(writer)
                raise
            writer.close()
    finally:
        bar.close()
    return count


def check_request(out, *, suffix: str, width: int, height: int, fps: float = 30.0, speed: float = 1.0,
                  samples: int | None = None) -> Path:
    """Validate a video (suffix .mp4) or still (.png) request before anything is simulated."""
    from fts_mj.media.render import MSAA_CHOICES

    out = Path(out)
    if out.suffix.lower() != suffix:
        what = "the video is H.264 in an MP4 container" if suffix == ".mp4" else "the still is a PNG"
        raise RenderError(f"--out {str(out)!r} must end in {suffix} ({what})")
    if out.is_dir():
        raise RenderError(f"--out {str(out)!r} is a folder; give a file name ending in {suffix}")
    check_size(width, height)
    frame_times(0.0, 0.0, fps=fps, speed=speed)  # raises on a bad fps or speed (the frame count: later)
    if samples is not None and samples not in MSAA_CHOICES:
        raise RenderError(f"anti-aliasing samples = {samples!r} is not allowed; choose one of {MSAA_CHOICES}")
    return out


def capped_workers(workers: int, frames: int) -> int:
    """``workers`` capped at the usable cores and at the frames (each process starts its own
    renderer, seconds of work: 500 of them for 10 frames ran for minutes and held Ctrl-C
    back); says so in a warning when it caps."""
    from fts_mj.workers import usable_cores

    cores = usable_cores()
    capped = max(1, min(workers, cores, frames))
    if capped < workers:
        warnings.warn(f"--workers {workers}: rendering with {capped} (the clip has {frames} frames and this process "
                      f"may use {cores} cores)", stacklevel=3)
    return capped


def _with_hud(renderer: SceneRenderer, frame: np.ndarray, state: FrameState) -> np.ndarray:
    renderer.draw_hud(frame, state)
    return frame


def write_video(scenario, traj, out, *, fps: float = 30, width: int = 1280, height: int = 720, speed: float = 1.0,
                samples: int | None = None, t_start: float | None = None, t_end: float | None = None,
                workers: int = 1, progress: bool = True, reference: bool = False) -> VideoInfo:
    """Render the run ``traj`` of ``scenario`` to the MP4 ``out``.

    ``reference=True`` makes the video as before the renderer was tuned: MuJoCo's default
    tessellation and floor grid (:class:`~fts_mj.media.render.SceneRenderer`), each frame
    handed to ffmpeg before the next is rendered (:func:`encode`). ``fts-mj bench`` times both."""
    out = check_request(out, suffix=".mp4", width=width, height=height, fps=fps, speed=speed, samples=samples)
    lo, hi = run_span(traj)
    t_start = lo if t_start is None else t_start
    t_end = hi if t_end is None else t_end
    if not t_start < t_end:
        raise RenderError(f"the clip's end {t_end:g} s must come after its start {t_start:g} s")
    if not lo <= t_start < t_end <= hi + 1e-9:
        raise RenderError(f"the clip [{t_start:g}, {t_end:g}] s must lie within the run [{lo:g}, {hi:g}] s")
    times = frame_times(t_start, t_end, fps=fps, speed=speed)
    workers = capped_workers(workers, len(times))
    wall = time.perf_counter()
    links = graph_links(traj)
    states = frame_states(scenario, traj, times, links=links)
    # the renderer draws only the part of the frame these states' arms reach (fit)
    renderer = SceneRenderer(scenario, links=links, width=width, height=height, samples=samples,
                             reference=reference, fit=states) if workers <= 1 else None
    try:
        # one process: the GL work here, the HUD and the hand-over to ffmpeg in the feed thread
        split = renderer is not None and not reference
        finish = (lambda item: _with_hud(renderer, *item)) if split else None
        n = encode(_frames(scenario, links, states, width, height, samples, workers, renderer, reference, split), out,
                   width=width, height=height, fps=fps, total=len(states), progress=progress, overlap=not reference,
                   finish=finish)
    finally:
        if renderer is not None:
            renderer.close()
    wall = time.perf_counter() - wall
    return VideoInfo(out, n, float(fps), n / fps, out.stat().st_size, wall)


def snapshot(scenario, traj, t: float, out, *, width: int = 1280, height: int = 720,
             samples: int | None = None) -> Path:
    """Write the frame at simulated time ``t`` to the PNG ``out``."""
    import imageio.v3 as iio

    out = check_request(out, suffix=".png", width=width, height=height, samples=samples)
    lo, hi = run_span(traj)
    if not lo <= t <= hi:  # t = hi shows the last logged state, as a video's last frame does
        raise RenderError(f"--t {t:g} is outside the run [{lo:g}, {hi:g}] s")
    links = graph_links(traj)
    state = frame_states(scenario, traj, [t], links=links)[0]
    with SceneRenderer(scenario, links=links, width=width, height=height, samples=samples, fit=[state]) as r:
        frame = r.render(state)
    with atomic_path(out) as tmp:
        iio.imwrite(tmp, frame, extension=".png")
    return out


# what ``fts-mj video`` draws unless told otherwise, and what ``fts-mj run`` films
VIDEO_DEFAULTS = {"fps": 30.0, "width": 1280, "height": 720, "speed": 1.0}


def write_run_video(scenario, traj, path) -> VideoInfo:
    """The video ``fts-mj run`` writes beside its outputs: the whole run at VIDEO_DEFAULTS."""
    return write_video(scenario, traj, path, fps=VIDEO_DEFAULTS["fps"], width=VIDEO_DEFAULTS["width"],
                       height=VIDEO_DEFAULTS["height"], speed=VIDEO_DEFAULTS["speed"])
