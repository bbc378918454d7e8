"""Run folders are safe: one writer, --force never loses the old run, kills and full disks
leave a folder the identical rerun completes, killing a sweep ends its workers."""
import errno
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fts_mj.cli import main
from fts_mj.runfolder import LOCK, MANIFEST, folder_state, read_manifest, recover

SHORT = ["--no-video", "--no-figures", "--set", "sim.t_final=0.2", "--set", "schedule.clip_to_run=true"]

# a writer that stops inside the writing of trajectory.npz (a .part on disk) until killed
STALL = r"""
import sys, time
import fts_mj.trajectory as T
from fts_mj.atomic import atomic_path

def save(self, path):
    with atomic_path(path) as tmp:
        open(tmp, "wb").write(b"half a trajectory")
        open(sys.argv[1], "w").close()
        time.sleep(120)

T.Trajectory.save = save
from fts_mj.cli import main
sys.exit(main(sys.argv[2:]))
"""


def fts(*args, **kw):
    return subprocess.run([sys.executable, "-m", "fts_mj", *args], capture_output=True, text=True, **kw)


def stalled_writer(tmp_path, out, *extra):
    """A ``fts-mj run --force`` into ``out`` (a folder already holding this run would be left as it
    is without), stopped while writing its outputs (lock held)."""
    flag = tmp_path / f"writing-{time.monotonic_ns()}"
    p = subprocess.Popen([sys.executable, "-c", STALL, str(flag), "run", "--out", str(out), *SHORT, "--force", *extra],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not flag.exists():
        assert p.poll() is None and time.monotonic() < deadline, p.stderr.read() if p.poll() is not None else "slow"
        time.sleep(0.05)
    return p


def snapshot(folder: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.iterdir()
            if p.is_file() and p.name != LOCK}


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# ---- one writer per folder ----------------------------------------------------------------------
def test_a_second_writer_is_refused_with_the_folder_and_the_holders_pid(tmp_path):
    out = tmp_path / "run"
    first = stalled_writer(tmp_path, out)
    try:
        for cmd in (["run", "--out", str(out), *SHORT],
                    ["video", "--out", str(out / "sync.mp4"), "--width", "64", "--height", "48"],
                    ["sweep", "--vary", "gains.k1=6,8", "--out", str(out), "--no-plots"]):
            p = fts(*cmd, timeout=60)
            line = one_line(p.stderr)
            assert p.returncode == 2 and f"pid {first.pid}" in line and str(out) in line, (cmd, line)
        assert first.poll() is None  # the holder was not disturbed
    finally:
        first.kill()
        first.wait()
    # the kernel dropped the killed holder's lock: the next writer proceeds
    assert main(["run", "--out", str(out), *SHORT]) == 0


def test_two_writers_at_once_never_mix_their_outputs(tmp_path):
    out = tmp_path / "run"
    cmds = [[sys.executable, "-m", "fts_mj", "run", "--out", str(out), "--force", *SHORT, "--set", f"sim.t_final={t}"]
            for t in (0.2, 0.3)]
    procs = [subprocess.Popen(c, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True) for c in cmds]
    errs = [p.communicate(timeout=120)[1] for p in procs]
    codes = [p.returncode for p in procs]
    assert 0 in codes and set(codes) <= {0, 2}, errs
    for code, err in zip(codes, errs):
        if code == 2:
            assert "being written by another fts-mj process" in one_line(err)
    m = read_manifest(out)  # one whole set: every file listed, at its size and hash
    assert m is not None and snapshot(out) == {n: f["sha256"] for n, f in m["files"].items()} | {
        MANIFEST: hashlib.sha256((out / MANIFEST).read_bytes()).hexdigest()}
    t_final = float(next(l for l in (out / "scenario.toml").read_text().splitlines()
                         if l.startswith("t_final")).split("=")[1])
    with np.load(out / "trajectory.npz") as z:
        assert len(z["t"]) == round(t_final / 1e-3)  # the trajectory of the scenario beside it
    assert json.loads((out / "metrics.json").read_text())["t_final"] == t_final


# ---- a rerun of a complete folder ---------------------------------------------------------------
def test_a_complete_folder_is_not_recomputed_and_no_lock_file_is_left(tmp_path, capsys, monkeypatch):
    """The same scenario, code and outputs: "already complete", exit 0, not a byte rewritten
    (metrics.json holds the wall time, so a recompute would change it). --force, another
    output asked for, or other code (another fingerprint) recompute."""
    import fts_mj.studies.sweep as sweep

    out = tmp_path / "run"
    assert main(["run", "--out", str(out), *SHORT]) == 0
    assert not (out / LOCK).exists()  # the writer removed its lock file
    before = snapshot(out)
    capsys.readouterr()
    assert main(["run", "--out", str(out), *SHORT]) == 0
    assert "already complete" in capsys.readouterr().out and snapshot(out) == before
    assert sorted(p.name for p in out.iterdir()) == sorted(before)
    assert main(["run", "--out", str(out), *SHORT, "--force"]) == 0
    assert "already complete" not in capsys.readouterr().out and snapshot(out)["metrics.json"] != before["metrics.json"]
    again = snapshot(out)
    assert main(["run", "--out", str(out), *SHORT, "--csv"]) == 0  # an output the set lacks
    assert "trajectory.csv" in snapshot(out) and snapshot(out)["metrics.json"] != again["metrics.json"]
    again = snapshot(out)
    monkeypatch.setattr(sweep, "code_fingerprint", lambda: "other code")
    assert main(["run", "--out", str(out), *SHORT, "--csv"]) == 0
    assert "already complete" not in capsys.readouterr().out and snapshot(out)["metrics.json"] != again["metrics.json"]


# ---- --force and failed runs --------------------------------------------------------------------
def test_force_with_a_failing_run_keeps_the_old_run_byte_identical(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), "--no-video", "--set", "sim.t_final=0.2",
                 "--set", "schedule.clip_to_run=true"]) == 0
    before = snapshot(out)
    assert {"trajectory.npz", "metrics.json", "scenario.toml", "fig4_position.png", MANIFEST} <= set(before)
    capsys.readouterr()
    # diverges within 0.1 s (|tau| past sim.max_torque)
    assert main(["run", "--out", str(out), "--no-video", "--force", "--set", "gains.k1=1e4",
                 "--set", "sim.dt=0.01"]) == 2
    err = capsys.readouterr().err
    assert "diverged" in err and f"the run in {out} is kept" in err
    assert snapshot(out) == before
    assert sorted(p.name for p in out.iterdir()) == sorted(before)  # no staging left, no lock file


def test_force_replaces_the_old_set_entirely(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), "--no-video", "--set", "sim.t_final=0.2",
                 "--set", "schedule.clip_to_run=true"]) == 0
    assert main(["run", "--out", str(out), *SHORT, "--set", "gains.k1=9"]) == 2  # another scenario
    assert main(["run", "--out", str(out), *SHORT, "--set", "gains.k1=9", "--force"]) == 0
    assert not (out / "fig4_position.png").exists()  # no file of the old run beside the new one
    assert "k1 = 9.0" in (out / "scenario.toml").read_text() and folder_state(out)[0] == "complete"


# ---- kills during the writing ------------------------------------------------------------------
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT", "SIGKILL"])
def test_killed_while_writing_then_the_identical_rerun_succeeds(tmp_path, sig):
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), *SHORT]) == 0
    before = snapshot(out)
    p = stalled_writer(tmp_path, out)  # the same scenario, rewriting the folder
    p.send_signal(getattr(signal, sig))
    err = p.communicate(timeout=30)[1]
    if sig == "SIGKILL":
        assert p.returncode == -signal.SIGKILL
        assert list(out.glob(".staging-*"))  # what a SIGKILL leaves, for the rerun to clear
    else:
        assert p.returncode == (143 if sig == "SIGTERM" else 130)
        assert one_line(err) == f"fts-mj run: {'terminated' if sig == 'SIGTERM' else 'interrupted'}"
        assert not list(out.rglob("*.part")) and not list(out.glob(".staging-*"))
    assert snapshot(out) == before  # the interrupted run left the old one whole
    assert main(["run", "--out", str(out), *SHORT]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(before) and folder_state(out)[0] == "complete"
    same = lambda d: {k: v for k, v in d.items() if k not in ("metrics.json", MANIFEST)}  # noqa: E731 (wall time)
    assert same(snapshot(out)) == same(before)


def test_an_incomplete_set_is_completed_by_the_same_scenario(tmp_path, capsys):
    """A folder of outputs without a manifest (an older writer killed part-way)."""
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), *SHORT]) == 0
    toml = (out / "scenario.toml").read_text()
    (out / MANIFEST).unlink()  # cut before the manifest, scenario.toml there
    assert folder_state(out)[0] == "incomplete"
    assert main(["run", "--out", str(out), *SHORT, "--set", "gains.k1=9"]) == 2
    assert "incomplete set of a different run" in capsys.readouterr().err
    assert main(["run", "--out", str(out), *SHORT]) == 0 and folder_state(out)[0] == "complete"
    (out / MANIFEST).unlink()
    (out / "scenario.toml").unlink()  # nothing names a run: as likely a user's own files, refused
    kept = snapshot(out)
    assert main(["run", "--out", str(out), *SHORT, "--force"]) == 2
    assert "did not write as a run" in capsys.readouterr().err and snapshot(out) == kept
    (out / "scenario.toml").write_text(toml)  # named again: the same scenario completes it
    assert main(["run", "--out", str(out), *SHORT]) == 0
    assert (out / "scenario.toml").read_text() == toml and folder_state(out)[0] == "complete"


def test_a_publish_cut_by_sigkill_is_finished_by_the_next_writer(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), *SHORT]) == 0
    files = snapshot(out)
    # the state between the moves of a publish: old set partly aside, new set partly in
    staged, old = out / ".staging-99999", out / ".old-99999"
    staged.mkdir()
    old.mkdir()
    for name in ("scenario.toml", MANIFEST):
        os.replace(out / name, staged / name)
    (old / "metrics.json").write_text("{}")
    assert folder_state(out)[0] == "incomplete"
    recover(out)
    assert snapshot(out) == files and not staged.exists() and not old.exists()


# ---- a full disk ---------------------------------------------------------------------------------
def test_a_full_disk_is_one_line_naming_the_file(tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), *SHORT]) == 0
    before = snapshot(out)
    capsys.readouterr()

    def full(*a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    import fts_mj.trajectory

    monkeypatch.setattr(fts_mj.trajectory, "write_npz", full)  # what Trajectory.save writes the archive with
    assert main(["run", "--out", str(out), *SHORT, "--set", "gains.k1=9", "--force"]) == 2
    line = one_line(capsys.readouterr().err)
    assert line == f"fts-mj run: error: cannot write {str(out / 'trajectory.npz')!r}: No space left on device"
    assert snapshot(out) == before and not list(out.glob(".staging-*")) and not list(out.rglob("*.part"))


# ---- sweeps ------------------------------------------------------------------------------------
def _session_pids(sid: int) -> list[int]:
    pids = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                if os.getsid(int(d)) == sid:
                    pids.append(int(d))
            except (ProcessLookupError, PermissionError):
                pass
    return pids


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_a_killed_sweep_ends_its_workers_and_resumes(tmp_path, paper, sig):
    from fts_mj.studies.sweep import parse_vary, plan, run_sweep

    out = tmp_path / "sweep"
    vary = "schedule.rest_ratio=0.1:0.8:8"
    p = subprocess.Popen([sys.executable, "-m", "fts_mj", "sweep", "--vary", vary, "--set", "sim.t_final=3",
                          "--set", "schedule.clip_to_run=true", "--workers", "2", "--out", str(out), "--no-plots"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while len(list((out / "runs").glob("*.json"))) < 2:
            assert p.poll() is None and time.monotonic() < deadline, p.stderr.read() if p.poll() is not None else ""
            time.sleep(0.02)
        assert len(_session_pids(p.pid)) >= 3  # the sweep, its workers, the resource tracker
        p.send_signal(getattr(signal, sig))  # to the sweep's process only, as `kill PID` does
        err = p.communicate(timeout=30)[1]
        deadline = time.monotonic() + 10
        while _session_pids(p.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = _session_pids(p.pid)
        assert left == [], f"processes left after {sig}: {left}"
    finally:
        if _session_pids(p.pid):
            os.killpg(p.pid, signal.SIGKILL)
    if sig == "SIGTERM":
        assert p.returncode == 143 and err.strip().splitlines()[-1] == "fts-mj sweep: terminated", err
        assert "Traceback" not in err
    done = len(list((out / "runs").glob("*.json")))
    assert 2 <= done < 8
    specs = plan(paper.replace({"sim.t_final": 3.0, "schedule.clip_to_run": True}), [parse_vary(vary)])
    again = run_sweep(specs, out, workers=2, progress=False)
    assert again.reused == done and again.computed == 8 - done


def test_a_failing_run_is_a_row_naming_its_value_seed_and_message(tmp_path, capsys):
    out = tmp_path / "sweep"
    rc = main(["sweep", "--vary", "model.arm=arm.xml,missing.xml", "--seeds", "2", "--set", "sim.t_final=0.2",
               "--set", "schedule.clip_to_run=true", "--workers", "2", "--out", str(out), "--no-plots"])
    text = capsys.readouterr().out
    assert rc == 0 and "2 of 4 runs failed" in text and "model.arm=missing.xml, seed 0" in text
    import csv

    rows = list(csv.DictReader((out / "results.csv").open()))
    bad = [r for r in rows if r["model.arm"] == "missing.xml"]
    assert [r["seed"] for r in bad] == ["0", "1"]
    assert all(r["complete"] == "False" and "missing.xml" in r["error"] and "does not exist" in r["error"]
               for r in bad)
    assert all(r["complete"] == "True" and r["error"] == "" for r in rows if r["model.arm"] == "arm.xml")
    rec = json.loads(next((out / "runs").glob(f"{bad[0]['run']}.json")).read_text())
    assert rec["values"] == ["missing.xml"] and rec["seed"] == 0 and "does not exist" in rec["error"]


def test_a_schedule_refused_for_some_seeds_is_a_record_not_a_stop(paper, monkeypatch, tmp_path):
    """A generated schedule refused for one seed (e.g. an interval shorter than dt) stops no
    sweep: planning makes it a failed run; a value refused for every seed is refused up front."""
    import fts_mj.network.build
    from fts_mj.errors import ScheduleError
    from fts_mj.studies.sweep import parse_vary, plan, results_rows, run_sweep

    real = fts_mj.network.build.build_schedule

    def flaky(config, *, t_final, seed, **k):
        if config.rest_ratio is not None and seed == 1:
            raise ScheduleError("the rest interval [0.1, 0.1004] s is shorter than sim.dt = 0.001 s")
        return real(config, t_final=t_final, seed=seed, **k)

    monkeypatch.setattr(fts_mj.network.build, "build_schedule", flaky)
    short = paper.replace({"sim.t_final": 0.2, "schedule.clip_to_run": True})
    varies = [parse_vary("schedule.rest_ratio=0.2,0.3")]
    base = short.replace({"schedule.rest_ratio": 0.2, "schedule.mu": 0.1})
    specs = plan(base, varies, seeds=2)
    assert len(specs) == 4 and [s.seed for s in specs if s.error] == [1, 1]
    # the refused seeds are records at once; the others run in the pool (unpatched, they pass)
    result = run_sweep(specs, tmp_path, workers=1, progress=False)
    assert result.computed == 2 and result.reused == 0
    rows = results_rows(result, varies)
    assert [(r["schedule.rest_ratio"], r["seed"], r["complete"]) for r in rows] == [
        (0.2, 0, True), (0.2, 1, False), (0.3, 0, True), (0.3, 1, False)]
    rows = [r for r in rows if not r["complete"]]
    assert [(r["schedule.rest_ratio"], r["seed"], r["complete"]) for r in rows] == [(0.2, 1, False), (0.3, 1, False)]
    assert all("shorter than sim.dt" in r["error"] for r in rows)
    with pytest.raises(ScheduleError, match="must lie in"):  # refused for every seed
        plan(base, [parse_vary("schedule.rest_ratio=0.5,1.5")], seeds=2)


def test_a_schedule_refused_in_a_run_is_a_record(paper, monkeypatch):
    """The worker side: a ScheduleError raised while running is a record, not an exception."""
    import fts_mj.network.build
    from fts_mj.errors import ScheduleError
    from fts_mj.studies.sweep import run_one

    toml = paper.replace({"sim.t_final": 0.2, "schedule.clip_to_run": True, "sim.seed": 3}).to_toml()

    def refuse(*a, **k):
        raise ScheduleError("rest interval [0.1, 0.1004] is shorter than sim.dt = 0.001")

    monkeypatch.setattr(fts_mj.network.build, "build_schedule", refuse)  # every caller's schedule is built there
    rec = run_one(toml, 3.0)
    assert rec["metrics"]["complete"] is False and "shorter than sim.dt" in rec["error"] and rec["seed"] == 3
    json.dumps(rec, allow_nan=False)
