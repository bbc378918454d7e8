"""Headless video: clips decode, the overlays show the gate's state, the ghost sits at x0(t)."""
import ctypes.util
import dataclasses
import math
import os
import subprocess
import sys

import imageio.v2 as iio
import numpy as np
import pytest

import fts_mj
from fts_mj.media import glbackend
from fts_mj.cli import main
from fts_mj.media.overlay import draw_label
from fts_mj.media.render import (EDGE_ON, GHOST_DEPTH, STATUS_OFF, STATUS_ON, RenderError, SceneRenderer,
                           check_size, graph_links)
from fts_mj.model.scene import base_positions
from fts_mj.media.video import encode, frame_states, frame_times, write_video, _frames

W, H = 320, 240
SHORT = {"sim.t_final": 2.0, "schedule.clip_to_run": True}  # communication [0, 0.5), rest [0.5, 2)


@pytest.fixture(scope="module")
def short_run(paper):
    s = paper.replace(SHORT)
    return s, fts_mj.simulate(s).trajectory


@pytest.fixture(scope="module")
def renderer(short_run):
    r = SceneRenderer(short_run[0], links=graph_links(short_run[1]), width=W, height=H)
    yield r
    r.close()


def read_frames(path):
    with iio.get_reader(str(path), format="FFMPEG") as reader:
        meta = reader.get_meta_data()
        return np.array([f for f in reader]), meta


def state_at(scenario, traj, renderer, t):
    return frame_states(scenario, traj, [t], links=renderer.links)[0]


# ---- the clock -------------------------------------------------------------------------------
def test_frame_times_follow_simulated_time():
    t = frame_times(0.0, 2.0, fps=30, speed=0.5)  # 2 s of simulation at half speed: 4 s of video
    assert len(t) == 120 and t[0] == 0.0
    np.testing.assert_allclose(np.diff(t), 0.5 / 30, rtol=0, atol=1e-12)
    assert t[-1] < 2.0


def test_clip_decodes_with_duration_times_fps_frames(tmp_path, short_run):
    s, traj = short_run
    info = write_video(s, traj, tmp_path / "c.mp4", fps=12, width=160, height=120, t_end=1.0, progress=False)
    frames, meta = read_frames(tmp_path / "c.mp4")
    assert info.frames == 12 and len(frames) == 12  # 1 s of video x 12 fps
    assert meta["codec"] == "h264" and tuple(meta["size"]) == (160, 120)
    assert frames.shape == (12, 120, 160, 3)
    assert all(f.std() > 10 for f in frames)  # not blank: sky, floor, arms, text
    # the arms move: consecutive frames differ, and the first and last differ a lot
    diffs = [np.abs(a.astype(int) - b).mean() for a, b in zip(frames[:-1], frames[1:])]
    assert min(diffs) > 0.05 and np.abs(frames[0].astype(int) - frames[-1]).mean() > 1.0
    assert not list(tmp_path.glob(".*part"))


def test_speed_scales_the_video_clock(tmp_path, short_run):
    s, traj = short_run
    info = write_video(s, traj, tmp_path / "slow.mp4", fps=10, width=64, height=48, t_end=1.0, speed=0.5,
                       progress=False)
    assert info.frames == 20 and len(read_frames(tmp_path / "slow.mp4")[0]) == 20


# ---- the network overlay and the HUD --------------------------------------------------------
def gold(pixels):
    """Mask of pixels close to the 'delivering' edge colour."""
    on = np.array(EDGE_ON[:3]) * 255
    return (np.abs(pixels.astype(float) - on) < [60, 70, 80]).all(axis=-1)


def test_rest_and_communication_differ_in_edges_and_status(short_run, renderer):
    s, traj = short_run
    comm, rest = state_at(s, traj, renderer, 0.25), state_at(s, traj, renderer, 1.2)
    assert comm.schedule_up and not rest.schedule_up and comm.links.all() and not rest.links.any()
    # the 3D layer alone (the HUD's labels may cover a link at this small size)
    f_comm, f_rest = renderer.render(comm, hud=False), renderer.render(rest, hud=False)
    # the midpoint of every drawn link (leader pin and follower edges), a 7x7 pixel window
    for a, b in renderer.links:
        mid = (renderer.node_position(a) + renderer.node_position(b)) / 2
        u, v = np.rint(renderer.project(mid)[0]).astype(int)
        win = (slice(v - 3, v + 4), slice(u - 3, u + 4))
        assert gold(f_comm[win]).sum() >= 5, (a, b)  # a bright connector, >= 1 px thick across the window
        assert gold(f_rest[win]).sum() == 0, (a, b)  # thin and grey during rest
    # the status badge reads the state: its pixels are exactly the label's, on the state's colour
    for state, text, colour in ((comm, "COMMUNICATING", STATUS_ON), (rest, "REST", STATUS_OFF)):
        frame = renderer.render(state)
        x, y, w, h = renderer.last_boxes["status"]
        pad = (w - len(text) * renderer.glyphs_bold.advance) // 2
        expected = np.zeros((h, w, 3), np.uint8)
        draw_label(expected, text, 0, 0, renderer.glyphs_bold, background=colour, opacity=1.0, pad=pad)
        np.testing.assert_array_equal(frame[y:y + h, x:x + w], expected)
        assert tuple(frame[y + 1, x + 1]) == colour
    assert f_comm.shape == (H, W, 3) and not np.array_equal(f_comm, f_rest)


# ---- the ghost ------------------------------------------------------------------------------
def arm_lengths(model):
    import mujoco

    link2 = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "arm1/link2")
    tip = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "arm1/tip")
    return float(model.body_pos[link2][0]), float(model.site_pos[tip][0])


def test_ghost_is_where_x0_says(short_run, renderer):
    """Render only the ghosts (opaque red), and compare with a hand-computed planar 2R pose
    at x0(t) from the scenario's base grid, projected through the camera's pinhole model."""
    s, traj = short_run
    l1, l2 = arm_lengths(renderer.model)
    bases = base_positions(s.network.n_agents, s.model.spacing, s.model.base_height)
    red = (1.0, 0.0, 0.0, 1.0)
    masks = []
    for t in (0.3, 1.8):
        st = state_at(s, traj, renderer, t)
        q1, q2 = st.x0
        np.testing.assert_allclose(st.x0, np.array(s.leader.velocity) * st.t, atol=1e-12)
        empty = renderer.render(st, arms=False, ghost=False, network=False, hud=False)
        only = renderer.render(st, arms=False, ghost=True, network=False, hud=False, ghost_rgba=red)
        mask = np.abs(only.astype(int) - empty).sum(axis=-1) > 60
        masks.append(mask)
        # angles from +x towards +z in the x-z plane (docs/paper.md / arm.xml convention)
        elbow = np.array([l1 * math.cos(q1), 0.0, l1 * math.sin(q1)])
        tip = elbow + np.array([l2 * math.cos(q1 + q2), 0.0, l2 * math.sin(q1 + q2)])
        for b in bases:  # points along both links: base -> elbow -> tip
            pts = [b + elbow * 2 * k if k < 0.5 else b + elbow + (tip - elbow) * (2 * k - 1)
                   for k in np.linspace(0.02, 0.98, 25)]
            pts = np.array(pts) + [0.0, GHOST_DEPTH, 0.0]
            uv = np.rint(renderer.project(pts)).astype(int)
            hit = [mask[max(v - 1, 0):v + 2, max(u - 1, 0):u + 2].any() for u, v in uv]
            assert all(hit), (t, b)
        # and nothing red far from the hand-computed segments: every mask pixel within 6 px
        seg = []
        for b in bases:
            for p0, p1 in ((b, b + elbow), (b + elbow, b + tip)):
                a, c = renderer.project(np.array([p0, p1]) + [0.0, GHOST_DEPTH, 0.0])
                seg.append((a, c))
        vv, uu = np.nonzero(mask)
        pix = np.stack([uu, vv], axis=1).astype(float)
        dist = np.full(len(pix), np.inf)
        for a, c in seg:
            d = c - a
            k = np.clip(((pix - a) @ d) / (d @ d), 0, 1)
            dist = np.minimum(dist, np.linalg.norm(pix - (a + k[:, None] * d), axis=1))
        assert dist.max() < 6.0, t
    assert (masks[0] ^ masks[1]).sum() > 200  # the ghost moved with x0(t)


# ---- output and errors ------------------------------------------------------------------------
@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_failed_encode_leaves_no_file(tmp_path, exc):
    def frames():
        for k in range(5):
            yield np.full((48, 64, 3), 40 * k, np.uint8)
        raise exc

    out = tmp_path / "v.mp4"
    with pytest.raises(type(exc)):
        encode(frames(), out, width=64, height=48, fps=10, progress=False)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_interrupted_video_leaves_nothing(tmp_path, sig):
    """Ctrl-C or kill while frames are being encoded: no video, no temporary file."""
    import signal
    import time

    out = tmp_path / "v.mp4"
    p = subprocess.Popen([sys.executable, "-m", "fts_mj", "video", "--out", str(out)],  # the paper's 15 s at 720p
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not list(tmp_path.glob(".v.mp4.*.part")):
            assert p.poll() is None and time.monotonic() < deadline, p.stderr.read() if p.poll() is not None else ""
            time.sleep(0.05)
        time.sleep(0.5)  # some frames in
        p.send_signal(getattr(signal, sig))
        p.wait(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode in (130, 128 + signal.SIGTERM), p.stderr.read()
    assert list(tmp_path.iterdir()) == []


def test_bad_sizes_and_names_are_one_line_errors(tmp_path, capsys):
    with pytest.raises(RenderError, match="even"):
        check_size(321, 240)
    assert main(["video", "--out", str(tmp_path / "v.avi")]) == 2
    assert main(["snapshot", "--t", "1", "--out", str(tmp_path / "f.png"), "--width", "0"]) == 2
    assert main(["video", "--out", str(tmp_path / "v.mp4"), "--speed", "-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and ".mp4" in err[0] and "even" in err[1] and "speed" in err[2]


def test_choose_backend(monkeypatch):
    monkeypatch.setattr(glbackend, "problem", None)  # choose() records why it disabled rendering
    monkeypatch.setattr(glbackend, "hint", None)  # ... and what to do, where installing is not it
    libs = lambda *have: (lambda name: f"lib{name}.so" if name in have else None)  # noqa: E731
    env = {}
    assert glbackend.choose(env, libs("EGL", "OSMesa")) == "egl" and env["MUJOCO_GL"] == "egl"
    env = {}
    assert glbackend.choose(env, libs("OSMesa")) == "osmesa"  # the fallback where EGL is missing
    env = {}
    assert glbackend.choose(env, libs()) == "disable" and "neither" in glbackend.problem
    env = {"MUJOCO_GL": "glfw"}
    assert glbackend.choose(env, libs()) == "glfw"  # a user's choice is kept
    env = {"MUJOCO_GL": "osmesa"}
    assert glbackend.choose(env, libs("EGL")) == "disable" and "libOSMesa" in glbackend.problem
    assert glbackend.hint is None  # a missing library: install it (INSTALL_HINT)
    for value in ("glx", "off"):  # the user's own setting is the cause, not a missing library
        env = {"MUJOCO_GL": value}
        assert glbackend.choose(env, libs("EGL", "OSMesa")) in ("disable", value) and value in glbackend.problem
        assert glbackend.hint == "unset MUJOCO_GL, or set it to egl or osmesa"
    glbackend.choose({}, libs("EGL"))
    assert glbackend.problem is None and glbackend.hint is None


@pytest.mark.parametrize("value, advice", [("disable", "unset MUJOCO_GL"), ("glx", "unset MUJOCO_GL"),
                                           ("osmesa", "apt-get install libegl1")])
def test_no_gl_backend_is_a_one_line_error(tmp_path, value, advice):
    if value == "osmesa" and ctypes.util.find_library("OSMesa"):
        pytest.skip("libOSMesa is installed here")
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}  # mujoco sets it on import
    env["MUJOCO_GL"] = value
    p = subprocess.run([sys.executable, "-m", "fts_mj", "snapshot", "--t", "0.2", "--out", str(tmp_path / "f.png"),
                        "--set", "sim.t_final=0.5", "--set", "schedule.clip_to_run=true"],
                       env=env, capture_output=True, text=True, timeout=120)
    errors = [line for line in p.stderr.splitlines() if "error" in line]
    assert p.returncode == 2 and len(errors) == 1, p.stderr
    assert advice in errors[0], errors[0]  # installing Mesa does not help a bad MUJOCO_GL value
    assert not (tmp_path / "f.png").exists()


def test_cli_snapshot_and_video_from_a_run(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["run", "--out", str(run), "--no-video", "--no-figures", "--set", "sim.t_final=1.0",
                 "--set", "schedule.clip_to_run=true"]) == 0
    assert not (run / "sync.mp4").exists()
    assert main(["snapshot", "--from", str(run), "--t", "0.6", "--out", str(tmp_path / "f.png"),
                 "--width", "200", "--height", "100"]) == 0
    assert iio.imread(tmp_path / "f.png").shape == (100, 200, 3)
    assert main(["video", "--from", str(run), "--out", str(tmp_path / "v.mp4"), "--width", "96", "--height", "64",
                 "--fps", "8"]) == 0
    assert len(read_frames(tmp_path / "v.mp4")[0]) == 8
    assert "8 frames" in capsys.readouterr().out


def test_pool_renders_the_same_frames(short_run):
    s, traj = short_run
    states = frame_states(s, traj, frame_times(0.0, 2.0, fps=3, speed=1.0), links=graph_links(traj))
    links = graph_links(traj)
    serial = list(_frames(s, links, states, 96, 64, None, 1))
    pooled = list(_frames(s, links, states, 96, 64, None, 2))
    assert len(pooled) == len(serial) == 6
    # llvmpipe's multithreaded rasteriser may flip a few anti-aliased edge pixels between
    # processes (seen: 18 of 18432 values, by <= 7 levels); the frames must otherwise be the
    # same and in order, which consecutive frames (differing far more) would expose
    for k, (a, b) in enumerate(zip(serial, pooled)):
        diff = np.abs(a.astype(int) - b.astype(int))
        assert (diff > 0).mean() < 0.005 and diff.max() <= 32, k
    for a, b in zip(serial, serial[1:]):
        assert (np.abs(a.astype(int) - b.astype(int)) > 0).mean() > 0.01


def test_cli_run_writes_the_video(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), "--no-figures", "--set", "sim.t_final=0.5",
                 "--set", "schedule.clip_to_run=true"]) == 0
    frames, meta = read_frames(out / "sync.mp4")
    assert len(frames) == 15 and meta["codec"] == "h264"  # 0.5 s of simulation, real time, 30 fps
    assert "sync.mp4: 15 frames" in capsys.readouterr().out


def test_diverging_run_is_filmed_up_to_the_divergence(tmp_path, capsys):
    out = tmp_path / "d.mp4"
    assert main(["video", "--out", str(out), "--width", "64", "--height", "48", "--fps", "100",
                 "--set", "gains.k1=1e4", "--set", "sim.dt=0.01"]) == 0
    err = capsys.readouterr().err
    assert "warning: simulation diverged" in err
    n = len(read_frames(out)[0])
    assert 1 <= n <= 10  # 100 fps of the < 0.1 s simulated before |tau| ran away


def test_clip_window(tmp_path, short_run):
    s, traj = short_run
    info = write_video(s, traj, tmp_path / "w.mp4", fps=10, width=64, height=48, t_start=0.5, t_end=1.5,
                       progress=False)
    assert info.frames == 10
    with pytest.raises(RenderError, match="within the run"):
        write_video(s, traj, tmp_path / "x.mp4", fps=10, width=64, height=48, t_start=1.5, t_end=3.0)


def test_saturated_joints_are_marked(paper):
    """With a torque limit, a joint whose motor clipped the law's torque carries a red ball:
    the flags come from tau != tau_command, and the marked frame has more strong red."""
    s = paper.replace({"sim.t_final": 0.3, "actuator.torque_limit": 10.0})
    traj = fts_mj.simulate(s).trajectory
    links = graph_links(traj)
    (state,) = frame_states(s, traj, [0.2], links=links)
    row = int(np.searchsorted(traj.t, 0.2 + 1e-9)) - 1
    np.testing.assert_array_equal(state.saturated, np.abs(traj.tau_command[row]) > 10.0)
    assert state.saturated.any()
    with SceneRenderer(s, links=links, width=W, height=H) as r:
        marked = r.render(state, hud=False)
        plain = r.render(dataclasses.replace(state, saturated=None), hud=False)

    def red(f):
        f = f.astype(int)
        return int(((f[..., 0] > 180) & (f[..., 1] < 60) & (f[..., 2] < 60)).sum())

    assert red(marked) > red(plain) + 20
    unlimited = fts_mj.simulate(paper.replace({"sim.t_final": 0.3})).trajectory
    assert frame_states(paper, unlimited, [0.2], links=links)[0].saturated is None


def test_a_row_of_jacos_is_framed_large_with_its_links_apart_and_the_leader_above_the_floor():
    """Four Jacos in a row on the floor: the arms span at least half the frame's height; the
    ring's links (1-2, 2-3, 3-4 and 4-1 along the row) are drawn apart (the middle of each is
    clear of every other by 10 px); the leader's marker is wholly above the floor."""
    from fts_mj.media.render import LEADER_RADIUS, FrameState

    jaco = fts_mj.load_scenario("jaco")
    links = [(0, 1), (1, 2), (2, 3), (3, 4), (1, 4)]
    x = np.array(jaco.initial.x, dtype=float)
    state = FrameState(t=0.0, x=x, x0=np.array(jaco.leader.position, dtype=float), links=np.zeros(len(links), bool),
                       schedule_up=False, error=0.0)
    with SceneRenderer(jaco, links=links, width=640, height=360) as r:
        r.render(state, hud=False)  # poses the arms (mj_forward)
        on_arms = r.model.geom_bodyid > 0  # every geom of a body, not the floor's
        rows = r.project(r.data.geom_xpos[on_arms])[:, 1]  # the geoms' centres: a lower bound of the extent
        assert 0 <= rows.min() and rows.max() <= r.height and rows.max() - rows.min() >= 0.5 * r.height, rows
        assert r.leader_pos[2] - LEADER_RADIUS > 0.0
        assert r.hidden_planes == []  # the arms stand on the floor: it is drawn, it hides what goes below it
        paths = {ab: r.project(r.link_path(*ab)) for ab in links[1:]}
        for ab, path in paths.items():
            middle = path[len(path) // 2] if len(path) > 2 else path.mean(axis=0)
            for other, q in paths.items():
                if other != ab:
                    dense = np.concatenate([np.linspace(p0, p1, 20) for p0, p1 in zip(q[:-1], q[1:])])
                    assert np.linalg.norm(dense - middle, axis=1).min() > 10.0, (ab, other)


def test_a_label_is_its_box_then_its_text():
    """draw_label's one pass gives the pixels of the box blended, then the text blended on
    it (fill_rect, draw_text), to the last bit, on a random frame, clipped at every edge."""
    from fts_mj.media.overlay import atlas, draw_text, fill_rect

    g = atlas(14)
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, (60, 90, 3), dtype=np.uint8)
    for x, y in ((5, 7), (-6, -4), (60, 45), (-200, 0)):
        for opacity in (0.45, 1.0):
            one, two = base.copy(), base.copy()
            box = draw_label(one, "arm 3: 1.2e-03", x, y, g, color=(20, 60, 150), background=(255, 255, 255),
                             opacity=opacity, pad=3)
            w, h = g.advance * 14, g.height
            fill_rect(two, x, y, w + 6, h + 6, (255, 255, 255), opacity)
            draw_text(two, "arm 3: 1.2e-03", x + 3, y + 3, g, (20, 60, 150))
            assert box == (x, y, w + 6, h + 6)
            assert np.array_equal(one, two), (x, y, opacity)
            assert not np.array_equal(one, base) or x < -100
