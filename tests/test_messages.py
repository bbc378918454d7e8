"""Messages a user can act on (issue 20 item 21): each says what was wrong and what to do, in
one line, before anything is computed."""
import os
import subprocess
import sys
import time

import pytest

from fts_mj.cli import main
from fts_mj.errors import OutputError


def _err(capsys, argv, rc=2):
    capsys.readouterr()
    assert main(argv) == rc
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


RUN = ["--set", "sim.t_final=0.05", "--no-video", "--no-figures"]


@pytest.mark.parametrize("arm, words", [
    ('""', "is a folder, not an .xml file (an empty model.arm"),
    ('"/tmp"', "is a folder, not an .xml file"),
    ('"/dev/null"', "is not a regular file (a device or a pipe)"),
])
def test_an_arm_that_is_no_file_says_so(tmp_path, capsys, arm, words):
    # dm_control said "could not find decoder for resource '.../models'"
    err = _err(capsys, ["run", "--set", f"model.arm={arm}", *RUN, "--out", str(tmp_path / "r")])
    assert words in err and "decoder" not in err, err


def test_an_empty_arm_file_says_so(tmp_path, capsys):
    (tmp_path / "empty.xml").write_text("")
    err = _err(capsys, ["run", "--set", f"model.arm=\"{tmp_path / 'empty.xml'}\"", *RUN, "--out", str(tmp_path / "r")])
    assert "is empty" in err


def test_a_frame_rate_ffmpeg_cannot_take_is_refused_before_simulating(tmp_path, capsys):
    err = _err(capsys, ["video", "--fps", "1e-09", "--set", "sim.t_final=0.05", "--out", str(tmp_path / "v.mp4")])
    assert "fps = 1e-09 is below the smallest allowed, 1 frame per second" in err and "--speed" in err
    assert not (tmp_path / "v.mp4").exists()


def test_a_huge_run_says_shorten_it_in_a_few_digits(tmp_path, capsys):
    # sim.t_final = 1e300 printed 300-digit GiB figures and a 300-digit sim.log_every
    err = _err(capsys, ["run", "--set", "sim.t_final=1e300", *RUN[2:], "--out", str(tmp_path / "r")])
    assert "shorten sim.t_final (1e+300 s is 1e+303 steps of sim.dt)" in err and len(err) < 300, err


def test_schedule_mu_auto_is_documented_as_the_generator_computes_it():
    # rho = 3 printed "mu = 30 s" where `keys` said auto means 2 s
    from fts_mj.network.generator import default_targets
    from fts_mj.scenario import schema

    doc = {r["key"]: r["doc"] for r in schema()}["schedule.mu"]
    assert "2 s, or max(10 ρ, ρ / (1 − ε)) when schedule.rho is set" in doc
    assert default_targets(0.3, None, None)[1] == 2.0 and default_targets(0.3, 3.0, None)[1] == 30.0
    assert default_targets(0.95, 3.0, None)[1] == pytest.approx(3.0 / 0.05)


def test_a_law_file_is_a_value_of_vary_not_a_range():
    from fts_mj.studies.sweep import parse_vary

    v = parse_vary("controller.law=examples/pd_consensus.py:PDConsensus,paper")
    assert v.values == ("examples/pd_consensus.py:PDConsensus", "paper")
    assert parse_vary("model.arm=dm_control:third_party/kinova/jaco_arm.xml").values == \
        ("dm_control:third_party/kinova/jaco_arm.xml",)
    with pytest.raises(Exception, match="a range is start:stop:count"):
        parse_vary("gains.k1=1:2")


def test_an_empty_manifest_is_named_as_such(tmp_path, capsys):
    out = tmp_path / "r"
    out.mkdir()
    (out / "manifest.json").write_text('{"fts_mj": "0.1.0", "files": {}}')
    err = _err(capsys, ["run", *RUN, "--out", str(out)])
    assert "holds a manifest.json that lists no files" in err and "()" not in err


@pytest.mark.parametrize("command", ["run", "sweep"])
def test_a_symlink_loop_as_out_is_named_as_such(tmp_path, capsys, command):
    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    argv = ["run", *RUN] if command == "run" else ["sweep", "--vary", "gains.k1=8,9", "--set", "sim.t_final=0.05"]
    err = _err(capsys, [*argv, "--out", str(loop)])
    assert "is a symbolic link to nothing, or a loop of links" in err and "File exists" not in err


def test_a_sweep_whose_runs_is_a_file_is_refused_before_computing(tmp_path, capsys):
    out = tmp_path / "sw"
    out.mkdir()
    (out / "runs").write_text("mine")
    err = _err(capsys, ["sweep", "--vary", "gains.k1=8,9", "--set", "sim.t_final=0.05", "--out", str(out),
                        "--no-plots"])
    assert "is a file, not a folder" in err
    assert not list(out.glob("*.csv")) and (out / "runs").read_text() == "mine"  # nothing computed or written


def test_a_lock_held_by_a_forked_child_says_what_holds_it(tmp_path):
    """A process that holds the folder's lock file but left no pid in it (a plug-in law's child
    that inherited the lock of a writer killed before it could release) is named as such."""
    import fcntl

    from fts_mj.runfolder import LOCK, FolderLock

    folder = tmp_path / "r"
    folder.mkdir()
    (folder / LOCK).write_text("")
    pid = os.fork()
    if pid == 0:  # the child holds the lock of the file, with no pid written in it
        fd = os.open(folder / LOCK, os.O_RDWR)
        fcntl.flock(fd, fcntl.LOCK_EX)
        time.sleep(30)
        os._exit(0)
    try:
        for _ in range(100):  # until the child holds it
            try:
                fd = os.open(folder / LOCK, os.O_RDWR)
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                fcntl.flock(fd, fcntl.LOCK_UN)
                os.close(fd)
                time.sleep(0.05)
            except BlockingIOError:
                os.close(fd)
                break
        with pytest.raises(OutputError) as exc:
            FolderLock(folder, option="--out").acquire()
        assert "locked by a process that left no pid" in str(exc.value) and "unknown" not in str(exc.value)
    finally:
        os.kill(pid, 9)
        os.waitpid(pid, 0)


def test_a_child_that_inherited_a_released_lock_does_not_block_the_next_writer(tmp_path):
    """A writer removes its lock file on release: a forked child still holding the old file's
    lock holds nothing a later writer waits for."""
    from fts_mj.runfolder import FolderLock

    folder = tmp_path / "r"
    folder.mkdir()
    lock = FolderLock(folder, option="--out").acquire()
    pid = os.fork()
    if pid == 0:
        time.sleep(30)
        os._exit(0)
    try:
        lock.release()
        FolderLock(folder, option="--out").acquire().release()
    finally:
        os.kill(pid, 9)
        os.waitpid(pid, 0)


def test_warnings_of_sweep_workers_are_one_line_each(tmp_path):
    law = tmp_path / "warns.py"
    law.write_text("import numpy as np\nfrom fts_mj.control.law import Law\nclass Warns(Law):\n"
                   "    def send(self, exchange, state, inbox):\n        return None\n"
                   "    def torque(self, state, inbox):\n        np.float64(1e308) * 10.0\n        return state.h\n")
    env = {**os.environ, "PYTHONWARNINGS": "default"}
    p = subprocess.run([sys.executable, "-m", "fts_mj", "sweep", "--vary", "gains.k1=8,9", "--set",
                        f"controller.law={law}:Warns", "--set", "sim.t_final=0.05", "--out", str(tmp_path / "sw"),
                        "--no-plots"], capture_output=True, text=True, timeout=300, env=env)
    assert p.returncode == 0, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if "overflow" in ln]
    assert lines == ["fts-mj sweep: warning: RuntimeWarning: overflow encountered in scalar multiply "
                     "(in 2 of 2 runs)"], p.stderr
    assert "np.float64(1e308)" not in p.stderr  # no source line
