"""Ctrl-C and SIGTERM at any moment of a command's start-up give "interrupted" (130) or
"terminated" (143), one line, and leave the folder as it was (issue 20 item 12).

A KeyboardInterrupt landing inside an extension's initialisation or call is not one any
more by the time it reaches Python (ImportError, TypeError, swallowed); fts_mj.interrupts
holds the signal back through the imports and the scene build and raises it after."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fts_mj.interrupts import deferred
from fts_mj.runfolder import Terminated, handle_sigterm

REPO = Path(__file__).resolve().parent.parent


def test_a_signal_inside_the_block_is_raised_at_its_end():
    reached = []
    with pytest.raises(KeyboardInterrupt):
        with deferred():
            with deferred():  # nested: only the outermost end raises
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)  # the signal is handled by now (main thread, between bytecodes)
                reached.append("inner")
            reached.append("outer")
    assert reached == ["inner", "outer"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_sigterm_raises_terminated_at_the_end_and_ignored_signals_stay_ignored():
    old_term, old_int = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    try:
        handle_sigterm()
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a pool worker's Ctrl-C
        with pytest.raises(Terminated):
            with deferred():
                os.kill(os.getpid(), signal.SIGINT)  # ignored, not deferred
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        with deferred():  # nothing received: nothing raised
            pass
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)


def _interrupt_when_mapped(tmp_path, library: str, sig=signal.SIGINT) -> tuple[subprocess.CompletedProcess, Path]:
    """Start `fts-mj run` and send ``sig`` the moment ``library`` appears among its mapped
    files (its import has begun): a start-up moment hit on purpose, not by a timer."""
    out = tmp_path / "i"
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl"}
    p = subprocess.Popen([sys.executable, "-m", "fts_mj", "run", "--set", "sim.t_final=2", "--no-video",
                          "--no-figures", "--out", str(out)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    maps = Path(f"/proc/{p.pid}/maps")
    deadline = time.monotonic() + 120
    try:
        while p.poll() is None and time.monotonic() < deadline:
            try:
                if library in maps.read_text():
                    break
            except OSError:
                pass
            time.sleep(0.001)
        assert p.poll() is None, f"the run ended before {library} was loaded"
        p.send_signal(sig)
        stdout, stderr = p.communicate(timeout=120)
    finally:
        p.kill()
    return subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr), out


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc")
@pytest.mark.parametrize("library", ["mujoco/_specs", "libllvmlite"])
def test_ctrl_c_while_the_extensions_load_is_an_interruption(tmp_path, library):
    p, out = _interrupt_when_mapped(tmp_path, library)
    assert "Traceback" not in p.stderr and "Fatal Python error" not in p.stderr, p.stderr
    assert p.returncode == 130, p.stderr
    assert p.stderr.strip().splitlines()[-1] == "fts-mj run: interrupted"
    assert not out.exists()  # the folder as it was: there was none


@pytest.mark.parametrize("argv0, held", [("/usr/bin/fts-mj", True), ("/usr/bin/python-script", False)])
def test_only_the_fts_mj_process_holds_signals_from_its_first_import(argv0, held):
    """The console script holds Ctrl-C back from `import fts_mj` on (cli.main releases it); a
    library import (a notebook, pytest) leaves the handlers alone."""
    code = (f"import sys; sys.argv = [{argv0!r}]; import signal, fts_mj, fts_mj.interrupts as i; "
            "print(i.holding(), signal.getsignal(signal.SIGINT) is signal.default_int_handler)")
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl"}
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert p.stdout.split() == [str(held), str(not held)], p.stderr
    assert not fts_mj_holding_here()


def fts_mj_holding_here() -> bool:
    from fts_mj import interrupts

    return interrupts.holding()


def test_ctrl_c_while_the_video_starts_ffmpeg_is_an_interruption(tmp_path):
    """imageio-ffmpeg starts ffmpeg with a preexec_fn, so Python runs its at-fork hooks there,
    and a KeyboardInterrupt raised in one of them is only printed ("Exception ignored"): the
    video went on to the end with exit status 0. A SIGINT sent from an at-fork hook lands in
    exactly that window; the video must end interrupted (130), no video written."""
    run = tmp_path / "r"
    subprocess.run([sys.executable, "-m", "fts_mj", "-q", "run", "--set", "sim.t_final=0.2", "--no-figures",
                    "--no-video", "--out", str(run)], check=True, capture_output=True, cwd=REPO)
    video = tmp_path / "v.mp4"
    code = ("import os, signal, sys\n"
            "os.register_at_fork(before=lambda: os.kill(os.getpid(), signal.SIGINT))\n"
            "from fts_mj.cli import main\n"
            f"sys.argv = ['fts-mj', 'video', '--from', {str(run)!r}, '--out', {str(video)!r}, '--workers', '1',"
            " '--width', '160', '--height', '120']\n"
            "sys.exit(main())\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert "Exception ignored" not in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert p.returncode == 130, p.stderr
    assert p.stderr.strip().splitlines()[-1] == "fts-mj video: interrupted", p.stderr  # ffmpeg killed, said once
    assert not video.exists()
