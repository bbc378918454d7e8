"""The tuned renderer draws the frames the reference one (MuJoCo's defaults) draws.

The tuned renderer (fewer sides on round geoms, the floor as four quads, the background baked
once and only the part of the frame anything moving can reach drawn each frame) must not
change what a viewer sees. Two measures, each per frame of 640x480 RGB:

- PSNR >= 40 dB against the reference frame (measured: 47.8-48.6 dB; no anti-aliasing gives
  36-37, the ghost removed 32-36, one link drawn in the wrong state 35);
- no 8x8 block of pixels differs on average by more than 10 levels of 255 (measured: at most
  5.3 at 640x480, 7.8 at 1280x720).

A polygon with fewer sides moves a silhouette by a fraction of a pixel, which flips single
anti-aliased edge pixels, sometimes by 100 levels; averaged over a block these stay small. What
a viewer sees covers a region: an arm turned by 0.02 rad (a pixel at its tip) gives blocks of
15-20, no anti-aliasing 15-17, a changed digit of the HUD 42-55, the ghost removed 42-102
(test_the_measure_sees_visible_changes holds the measure to that).
"""
import dataclasses

import numpy as np
import pytest

import fts_mj
from fts_mj.media.render import SceneRenderer, graph_links
from fts_mj.media.video import encode, frame_states, frame_times, write_video

W, H = 640, 480
MIN_PSNR = 40.0  # [dB]
MAX_BLOCK = 10.0  # [levels of 255], mean |difference| over any 8x8 block
BLOCK = 8


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(((a.astype(float) - b.astype(float)) ** 2).mean())
    return float("inf") if mse == 0 else 10 * np.log10(255.0 ** 2 / mse)


def worst_block(a: np.ndarray, b: np.ndarray, k: int = BLOCK) -> float:
    d = np.abs(a.astype(float) - b.astype(float))
    h, w = d.shape[0] // k * k, d.shape[1] // k * k
    return float(d[:h, :w].reshape(h // k, k, w // k, k, -1).mean(axis=(1, 3)).max())


def same_picture(a, b) -> bool:
    return psnr(a, b) >= MIN_PSNR and worst_block(a, b) <= MAX_BLOCK


@pytest.fixture(scope="module")
def run(paper):
    s = paper.replace({"sim.t_final": 1.0, "schedule.clip_to_run": True})  # communicating, then rest
    traj = fts_mj.simulate(s).trajectory
    return s, traj, frame_states(s, traj, [0.0, 0.3, 0.9], links=graph_links(traj))


@pytest.fixture(scope="module")
def renderers(run):
    s, traj, _ = run
    links = graph_links(traj)
    tuned = SceneRenderer(s, links=links, width=W, height=H)
    reference = SceneRenderer(s, links=links, width=W, height=H, reference=True)
    yield tuned, reference
    tuned.close()
    reference.close()


def test_tuned_frames_are_the_reference_frames(run, renderers):
    tuned, reference = renderers
    # the tuned renderer is tuned: a test of two equal renderers would prove nothing
    assert tuned.model.vis.quality.numslices < reference.model.vis.quality.numslices == 28
    assert tuned.haze_planes == [0] and reference.haze_planes == []
    for state in run[2]:
        a, b = tuned.render(state), reference.render(state)
        assert psnr(a, b) >= MIN_PSNR, state.t
        assert worst_block(a, b) <= MAX_BLOCK, state.t


def test_the_floor_of_four_quads_is_the_floor_of_the_grid(run, renderers):
    """The floor, the sky and the haze alone: the same to one level but in the haze band at the
    horizon, where the haze ring's fewer sides change 0.4% of the pixels by up to 6 levels
    (measured). The texture's phase and scale show here (a quarter of a repeat off moves the
    checker's squares: 15 levels), and the haze (without the zero-size plane it is gone: 57)."""
    state = run[2][0]
    a, b = (r.render(state, arms=False, ghost=False, network=False, hud=False) for r in renderers)
    d = np.abs(a.astype(int) - b.astype(int)).max(axis=2)
    assert d.max() <= 8
    assert (d > 1).mean() <= 0.01


@pytest.fixture(scope="module")
def spare(run):
    """A tuned renderer of its own for the tests that draw whole frames in the middle of its
    life (``backdrop=False``): after such a frame, later ones differ from a new renderer's in a
    few translucent pixels (measured: 33 pixels, up to 17 levels, where a grey link crosses the
    ghost), which the bit-for-bit tests below would see. The renderers of videos and stills
    draw a whole frame only once, first, when they bake the background."""
    s, traj, _ = run
    with SceneRenderer(s, links=graph_links(traj), width=W, height=H) as r:
        yield r


def test_the_backdrop_is_the_background_drawn_in_full(run, spare):
    """A frame without the arms, ghost and links is the baked background, drawn by OpenGL in the
    moving rectangle from the backdrop's texture (nearest texel, one per pixel) and pasted
    outside it; and that background is what the scene draws with its sky, haze and floor,
    through the small buffer a tile at a time. Both to the last bit (measured: 0): a texture a
    pixel off, flipped or filtered across texels would change the floor's checker by tens of
    levels."""
    tuned = spare
    state = run[2][0]
    drawn = tuned.render_scene(state, arms=False, ghost=False, network=False)
    full = tuned.render_scene(state, arms=False, ghost=False, network=False, backdrop=False)
    assert np.array_equal(drawn, tuned.backdrop)
    assert np.array_equal(full, tuned.backdrop)
    # the tuned renderer draws part of the frame: a test of a rectangle as large as it would prove less
    left, top, right, bottom = tuned.backdrop_rect
    assert (right - left) * (bottom - top) < 0.6 * W * H
    assert tuned.hidden_planes == [0]  # the floor, below every arm: the backdrop stands in for it


def test_nothing_moving_is_drawn_outside_the_moving_rectangle(run, spare):
    """The frames drawn in full (sky, haze and floor included, no backdrop) equal the baked
    background outside the moving rectangle, for the logged states and for arms stretched out
    in every direction (each joint at eight angles, the ghost at the same): whatever moves
    stays inside the part OpenGL draws."""
    tuned = spare
    left, top, right, bottom = tuned.backdrop_rect
    outside = np.ones((H, W), bool)
    outside[top:bottom, left:right] = False
    states = list(run[2])
    for k in range(8):
        angles = np.full((tuned.n_agents, tuned.dof), 2 * np.pi * k / 8)
        angles[:, 1:] = 0.0  # stretched out
        states.append(dataclasses.replace(states[0], x=angles, x0=angles[0], links=np.ones_like(states[0].links)))
    for state in states:
        full = tuned.render_scene(state, backdrop=False)
        d = np.abs(full.astype(int) - tuned.backdrop.astype(int)).max(axis=2)
        assert d[outside].max() == 0, state.t
        assert d[~outside].max() > 0  # something was drawn


@pytest.fixture(scope="module")
def clip(run):
    """Ten frames a second of the 1 s run, and a tuned renderer fitted to them."""
    s, traj, _ = run
    states = frame_states(s, traj, frame_times(0.0, 1.0, fps=10, speed=1.0), links=graph_links(traj))
    with SceneRenderer(s, links=graph_links(traj), width=W, height=H, fit=states) as r:
        yield states, r


def test_the_rectangle_fitted_to_a_clip(clip, renderers):
    """A renderer told the clip's states draws only the part of the frame their arms, ghosts and
    links reach: a rectangle inside the one any pose can reach, much smaller (measured: 0.58 of
    its pixels, here and over the paper's 15 s), and the frames are the unfitted renderer's to
    3 levels (the background's tiles are drawn through a smaller buffer: measured 1 level
    there, 3 at most where an edge is anti-aliased) and the reference's within the tolerance.
    Outside the fitted rectangle, frames drawn in full equal the baked background to the last
    bit: whatever moves in the clip stays inside it (a rectangle fitted to the capsules'
    centres, not their ends, fails this)."""
    states, fitted = clip
    tuned, reference = renderers
    assert fitted.fitted and fitted.outside_frames == 0
    (l, t, r, b), (L, T, R, B) = fitted.backdrop_rect, tuned.backdrop_rect
    assert L <= l < r <= R and T <= t < b <= B
    assert (r - l) * (b - t) < 0.65 * (R - L) * (B - T)
    outside = np.ones((H, W), bool)
    outside[t:b, l:r] = False
    for state in states[::3]:
        frame = fitted.render(state)
        assert np.abs(frame.astype(int) - tuned.render(state)).max() <= 3, state.t
        assert same_picture(frame, reference.render(state)), state.t
    assert fitted.outside_frames == 0
    with SceneRenderer(fitted.scenario, links=fitted.links, width=W, height=H, fit=states) as spare:
        for state in states:  # a renderer of its own: whole frames change later ones (see spare)
            full = spare.render_scene(state, backdrop=False)
            assert np.abs(full.astype(int) - spare.backdrop)[outside].max() == 0, state.t


def test_a_pose_outside_the_fitted_rectangle_is_drawn_whole(run, renderers):
    """A renderer fitted to one frame draws other poses (the first joints at eight angles,
    every link delivering) in full, as the background was baked, where they reach outside its
    rectangle: the pictures are the reference's, not arms cut off at the rectangle's edge
    (without that check: PSNR 34.6 dB, blocks off by 92 levels, measured)."""
    s, traj, states = run
    _, reference = renderers
    with SceneRenderer(s, links=graph_links(traj), width=W, height=H, fit=[states[0]]) as fitted:
        assert fitted.fitted
        for k in range(8):
            angles = np.zeros((s.network.n_agents, 2))
            angles[:, 0] = 2 * np.pi * k / 8
            state = dataclasses.replace(states[0], x=angles, x0=angles[0], links=np.ones_like(states[0].links))
            assert same_picture(fitted.render(state), reference.render(state)), k
        assert fitted.outside_frames >= 3  # measured: 5 of the 8
        drawn = fitted.outside_frames
        fitted.render(states[0])  # the pose it was fitted to: drawn in the rectangle
        assert fitted.outside_frames == drawn


def test_the_geoms_a_frame_adds_are_never_taken_for_the_models(run):
    """mjv_initGeom keeps a slot's object type and id: a link or the leader marker written over
    a slot that held the floor (a geom of the background) would be left out of the moving
    geoms' bound, and the rectangle would cut it off. The renderer marks its own geoms as
    decor: the bound holds the leader marker whatever the slots held before."""
    import mujoco

    s, traj, states = run
    with SceneRenderer(s, links=graph_links(traj), width=W, height=H, fit=[states[0]]) as r:
        for g in r.scene.geoms[:100]:
            g.objtype, g.objid = int(mujoco.mjtObj.mjOBJ_GEOM), 0  # the floor: the backdrop holds it
        r._build_scene(states[0], baked=True)
        left, top, right, bottom = r.moving_box()
        u, v = r.project(r.leader_pos)[0]
        assert left < u < right and top < v < bottom


def test_the_measure_sees_visible_changes(run, renderers):
    """The tolerance is not vacuous: each change a viewer would notice fails it."""
    tuned, _ = renderers
    state = run[2][1]
    base = tuned.render(state)
    links = state.links.copy()
    links[0] = not links[0]
    x = state.x.copy()
    x[0, 1] += 0.02  # [rad]
    changed = {
        "ghost removed": tuned.render(state, ghost=False),
        "a link in the other state": tuned.render(dataclasses.replace(state, links=links)),
        "an arm turned by 0.02 rad": tuned.render(dataclasses.replace(state, x=x)),
        "another error in the HUD": tuned.render(dataclasses.replace(state, error=state.error * 1.1)),
    }
    for what, frame in changed.items():
        assert not same_picture(base, frame), what


def test_frames_are_the_same_every_time(run, renderers):
    """The same state gives the same pixels, from this renderer and from a new one."""
    s, traj, states = run
    tuned, _ = renderers
    first = [tuned.render(st) for st in states]
    with SceneRenderer(s, links=graph_links(traj), width=W, height=H) as again:
        for st, frame in zip(states, first):
            assert np.array_equal(tuned.render(st), frame)
            assert np.array_equal(again.render(st), frame)


def decoded(path) -> np.ndarray:
    import imageio.v2 as iio

    with iio.get_reader(str(path), format="FFMPEG") as reader:
        return np.array([f for f in reader])


def test_the_video_is_the_same_every_time(tmp_path, run):
    """The HUD and the hand-over to ffmpeg in the feed thread, the scene rendered meanwhile:
    two videos of the same clip decode to the same pixels, and to those of the same frames
    rendered and encoded one after the other in one thread (x264 is deterministic)."""
    s, traj, _ = run
    size = {"width": 160, "height": 120}
    for name in ("a", "b"):
        write_video(s, traj, tmp_path / f"{name}.mp4", fps=10, t_end=1.0, progress=False, **size)
    states = frame_states(s, traj, frame_times(0.0, 1.0, fps=10, speed=1.0), links=graph_links(traj))
    # fitted to the clip's states, as write_video's renderer is (test_the_rectangle_fitted_to_a_clip)
    with SceneRenderer(s, links=graph_links(traj), fit=states, **size) as r:
        encode((r.render(st) for st in states), tmp_path / "c.mp4", fps=10, progress=False, overlap=False, **size)
    a, b, c = (decoded(tmp_path / f"{name}.mp4") for name in "abc")
    assert a.shape == (10, 120, 160, 3)
    assert np.array_equal(a, b) and np.array_equal(a, c)


def test_ffmpeg_failing_in_the_feed_thread_is_raised_here(tmp_path, monkeypatch):
    """ffmpeg dies while the feed thread writes to it: the error comes out of encode() in the
    caller's thread, at the next frame, and no file is left behind."""
    import imageio_ffmpeg

    real = imageio_ffmpeg.write_frames

    def dying(*args, **kwargs):
        inner = real(*args, **kwargs)
        inner.send(None)
        sent = yield
        for _ in range(3):
            inner.send(sent)
            sent = yield
        inner.close()
        raise OSError("ffmpeg: Broken pipe")

    monkeypatch.setattr(imageio_ffmpeg, "write_frames", dying)
    frames = (np.full((48, 64, 3), 10 * k, np.uint8) for k in range(50))
    with pytest.raises(OSError, match="Broken pipe"):
        encode(frames, tmp_path / "v.mp4", width=64, height=48, fps=10, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_the_bench_times_the_tuned_and_the_reference_video(run):
    """`fts-mj bench`'s video figure: both paths make the clip, each rate is frames / wall time."""
    from fts_mj.studies.bench import video_rates

    s, traj, _ = run
    v = video_rates(s, traj, repeats=1, t_end=0.2, size=(64, 48))
    assert (v["width"], v["height"], v["frames"]) == (64, 48, 6)
    assert v["frames_per_s"] > 0 and v["reference_frames_per_s"] > 0
    assert v["speedup"] == pytest.approx(v["frames_per_s"] / v["reference_frames_per_s"], rel=1e-12)
