"""Nothing a user gives makes a command run on, or deaf to Ctrl-C and SIGTERM (issue 20
items 10 and 20): a config read is capped, a blocked one still ends on a signal, and a
video's workers are capped at the cores and the frames."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fts_mj.errors import ScenarioError
from fts_mj.scenario import MAX_CONFIG_BYTES, load_scenario

REPO = Path(__file__).resolve().parent.parent


def test_an_endless_config_is_refused_after_the_cap():
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError, match=r"'/dev/zero' holds more than 4 MiB"):
        load_scenario("/dev/zero")
    assert MAX_CONFIG_BYTES == 4 * 2**20


def test_a_config_just_under_the_cap_is_read(tmp_path):
    f = tmp_path / "big.toml"
    f.write_text("# padding\n" * ((MAX_CONFIG_BYTES - 100) // 10) + "[gains]\nk1 = 7.0\n")
    assert f.stat().st_size <= MAX_CONFIG_BYTES
    assert load_scenario(f).gains.k1 == 7.0
    f.write_text("# padding\n" * (MAX_CONFIG_BYTES // 10 + 1))
    with pytest.raises(ScenarioError, match="more than 4 MiB"):
        load_scenario(f)


def _blocked_on(pid: int, fifo: Path) -> bool:
    """Whether process ``pid`` sleeps in open() of a FIFO (no writer yet). Linux names that
    wait ``wait_for_partner`` in /proc/PID/wchan (no fd exists while open() waits, so the fds
    cannot tell; the test once waited its full 120 s for a sign that never came). Whatever
    vanishes while /proc is read is "not yet" (CI saw an fd closed between listing and reading)."""
    try:
        wchan = Path(f"/proc/{pid}/wchan").read_text()
        if wchan == "wait_for_partner" or "fifo" in wchan:
            return True
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                if os.readlink(f"/proc/{pid}/fd/{fd}") == os.path.realpath(fifo):
                    return True
            except FileNotFoundError:
                continue
    except (FileNotFoundError, ProcessLookupError):
        pass
    return False


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_sigterm_ends_a_config_read_blocked_on_a_fifo(tmp_path):
    fifo = tmp_path / "f"
    os.mkfifo(fifo)
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl"}
    p = subprocess.Popen([sys.executable, "-m", "fts_mj", "run", "--config", str(fifo), "--out", str(tmp_path / "r")],
                         env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:  # wait until it blocks in open() on the FIFO (its start-up takes seconds on a loaded machine)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and p.poll() is None:
            if _blocked_on(p.pid, fifo):
                break
            time.sleep(0.01)
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=30)
    finally:
        p.kill()
    assert p.returncode == 143 and err.strip().splitlines()[-1] == "fts-mj run: terminated", err
    assert not (tmp_path / "r").exists()


def test_video_workers_are_capped_at_the_cores_and_the_frames(monkeypatch, tmp_path, blank_run):
    """--workers 500 for a clip of a few frames started 500 renderer processes (470 s at
    load 268, Ctrl-C took 170 s): the pool is now min(workers, cores, frames)."""
    import fts_mj.media.video as video
    import fts_mj.workers

    monkeypatch.setattr(fts_mj.workers, "usable_cores", lambda: 2)
    with pytest.warns(UserWarning, match=r"--workers 500: rendering with 2 \(the clip has 9 frames"):
        assert video.capped_workers(500, 9) == 2
    with pytest.warns(UserWarning, match="rendering with 1"):
        assert video.capped_workers(500, 1) == 1
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning where nothing is capped
        assert video.capped_workers(1, 9) == 1 and video.capped_workers(2, 9) == 2

    seen = []
    real = video._frames

    def spy(scenario, links, states, width, height, samples, workers, renderer=None, *rest, **kw):
        seen.append((workers, len(states)))
        return real(scenario, links, states, width, height, samples, 1, renderer, *rest, **kw)

    monkeypatch.setattr(video, "_frames", spy)
    scenario, traj = blank_run
    with pytest.warns(UserWarning, match="--workers 500"):
        video.write_video(scenario, traj, tmp_path / "v.mp4", fps=30, width=64, height=48, workers=500, progress=False,
                          t_end=0.1)
    assert seen == [(2, 3)] and (tmp_path / "v.mp4").stat().st_size > 0


@pytest.fixture
def blank_run():
    """The paper's scenario and a short real trajectory of it (0.1 s)."""
    import fts_mj

    sc = fts_mj.load_scenario(None, {"sim.t_final": 0.1})
    return sc, fts_mj.simulate(sc).trajectory
