"""A fast warm `fts-mj run`: the figures drawn in a process forked before the run's imports,
the same files as drawn in the process itself; the trajectory and PNG files written at a
cheaper zlib level, the same arrays and pixels.

The worker starts only in a fresh process (one that has not imported matplotlib and runs no
other thread), so its checks run in a subprocess; the in-process path is what this process
draws."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from conftest import blank_trajectory

ROOT = Path(__file__).resolve().parent.parent

# a fresh process: start the worker before anything heavy, then hand it a trajectory
PROBE = r"""
import json, os, sys, warnings
from fts_mj.analysis.figure_worker import FigureWorker
w = FigureWorker.start()
assert w is not None, "the worker did not start in a fresh process"
import numpy as np
from fts_mj.trajectory import Trajectory
traj = Trajectory.load(sys.argv[1])
rest = json.loads(sys.argv[2])
if sys.argv[4] == "kill":  # the worker dies before its job: the figures are drawn here
    os.kill(w.pid, 9)
    os.waitpid(w.pid, 0)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    try:
        w.submit(traj, rest, sys.argv[3])
        paths = [str(p) for p in w.result()]
        error = None
    except Exception as exc:
        paths, error = [], f"{type(exc).__name__}: {exc}"
    finally:
        w.close()
print(json.dumps({"paths": paths, "error": error, "warnings": [str(c.message) for c in caught],
                  "matplotlib_here": "matplotlib" in sys.modules}))
"""


# the worker whatever the machine's load (the tests run beside each other): FTS_MJ_FIGURE_WORKER=on
ON = {"PYTHONPATH": str(ROOT), "FTS_MJ_FIGURE_WORKER": "on"}


def _probe(npz: Path, rest, out, mode: str = "") -> dict:
    env = {**os.environ, **ON}
    done = subprocess.run([sys.executable, "-c", PROBE, str(npz), json.dumps(rest), str(out), mode], env=env,
                          capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """A 3 s paper run's trajectory file and rest intervals."""
    import fts_mj

    r = fts_mj.simulate(fts_mj.load_scenario().replace({"sim.t_final": 3.0, "schedule.clip_to_run": True}))
    path = tmp_path_factory.mktemp("run") / "trajectory.npz"
    r.trajectory.save(path)
    return path, r.metrics["rest_intervals"]


def test_the_worker_writes_the_bytes_drawn_in_process(short_run, tmp_path):
    """The worker's three PNG files are byte for byte those paper_figures writes here, and the
    process that handed the job over never imported matplotlib (the worker drew them)."""
    from fts_mj.analysis.plots import paper_figures
    from fts_mj.runfolder import FIGURES
    from fts_mj.trajectory import Trajectory

    npz, rest = short_run
    got = _probe(npz, rest, tmp_path / "worker")
    assert got["error"] is None and not got["matplotlib_here"] and got["warnings"] == []
    assert [Path(p).name for p in got["paths"]] == [f"{f}.png" for f in FIGURES]
    here = paper_figures(Trajectory.load(npz), rest, tmp_path / "here")
    for a, b in zip(got["paths"], here):
        assert Path(a).read_bytes() == b.read_bytes(), f"{Path(a).name} differs"
    assert sorted(p.name for p in (tmp_path / "worker").iterdir()) == sorted(Path(p).name for p in got["paths"])


def test_an_error_in_the_worker_is_raised_by_the_run(short_run, tmp_path):
    """A folder that cannot be written (its parent is a file): the run gets the worker's error,
    in one line naming it, and nothing is written."""
    npz, rest = short_run
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    got = _probe(npz, rest, blocker / "out")
    assert got["paths"] == [] and got["error"] is not None
    assert "Not a directory" in got["error"] or "NotADirectoryError" in got["error"], got["error"]
    assert blocker.read_text() == "not a folder"


def test_a_dead_worker_leaves_the_figures_to_the_run(short_run, tmp_path):
    """The worker killed before its job: result() warns and draws them in the run's process."""
    npz, rest = short_run
    got = _probe(npz, rest, tmp_path / "out", "kill")
    assert got["error"] is None and len(got["paths"]) == 3 and all(Path(p).stat().st_size > 0 for p in got["paths"])
    assert any("figure worker ended" in w for w in got["warnings"]) and got["matplotlib_here"]


def test_no_worker_where_matplotlib_is_loaded_or_threads_run(monkeypatch):
    """In this process (pytest has imported matplotlib through the tests) no worker is forked,
    even with FTS_MJ_FIGURE_WORKER=on: the figures are drawn here. A value other than auto, on,
    off is refused in one line."""
    import matplotlib  # noqa: F401

    from fts_mj.analysis.figure_worker import FigureWorker
    from fts_mj.errors import OutputError

    monkeypatch.setenv("FTS_MJ_FIGURE_WORKER", "on")
    assert FigureWorker.start() is None
    monkeypatch.setenv("FTS_MJ_FIGURE_WORKER", "sometimes")
    with pytest.raises(OutputError, match="FTS_MJ_FIGURE_WORKER='sometimes': give auto"):
        FigureWorker.start()


WHEN = r"""
import json, os, sys
from fts_mj.analysis import figure_worker as fw
os.getloadavg = lambda: (float(sys.argv[1]), 0.0, 0.0)
import fts_mj.workers
fts_mj.workers.usable_cores = lambda: 2
fts_mj.workers.others_running = lambda: json.loads(sys.argv[2])
w = fw.FigureWorker.start()
print(json.dumps(w is not None))
if w is not None:
    w.close()
"""


@pytest.mark.parametrize("setting, load, now, started", [
    ("auto", 0.3, 1, True),  # the last minute left a core free
    ("auto", 1.5, 1, False),  # another job holds the other core, over the minute and now
    ("auto", 1.5, 0, True),  # the average still counts a job that has just ended (pip install): none runs now
    ("auto", 1.5, None, False),  # no /proc/loadavg: the average alone
    ("on", 3.0, 3, True), ("off", 0.0, 0, False)])
def test_the_worker_starts_where_a_core_is_free_or_where_told(setting, load, now, started):
    """auto: on two cores, only while the load average or the threads running now leave one
    free; on: whatever the load; off: never (a fresh process each)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "FTS_MJ_FIGURE_WORKER": setting}
    done = subprocess.run([sys.executable, "-c", WHEN, str(load), json.dumps(now)], env=env, capture_output=True,
                          text=True, timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.strip().splitlines()[-1]) is started


def test_the_cli_run_draws_through_the_worker_and_leaves_no_process(tmp_path):
    """`fts-mj run` in a fresh process: its figures are the files paper_figures draws from its
    trajectory, and when it returns no process it forked is left (none in its process group
    or the worker's)."""
    from fts_mj.analysis.plots import paper_figures
    from fts_mj.trajectory import Trajectory

    out = tmp_path / "run"
    env = {**os.environ, **ON}
    script = ("import os, sys, json\nfrom fts_mj.analysis import figure_worker as fw\nstarted = []\n"
              "orig = fw.FigureWorker.start.__func__\n"
              "def start(cls):\n    w = orig(cls)\n    started.append(None if w is None else w.pid)\n    return w\n"
              "fw.FigureWorker.start = classmethod(start)\nfrom fts_mj.cli import main\n"
              "rc = main(sys.argv[1:])\nprint(json.dumps({'rc': rc, 'worker': started}))\n")
    done = subprocess.run([sys.executable, "-c", script, "-q", "run", "--no-video", "--set", "sim.t_final=3",
                           "--set", "schedule.clip_to_run=true", "--out", str(out)], env=env, capture_output=True,
                          text=True, timeout=600, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout.strip().splitlines()[-1])
    (pid,) = got["worker"]
    assert got["rc"] == 0 and pid is not None
    with pytest.raises(ProcessLookupError):
        os.killpg(pid, 0)  # the worker's group (it and its helpers) is gone
    m = json.loads((out / "metrics.json").read_text())
    here = paper_figures(Trajectory.load(out / "trajectory.npz"), m["rest_intervals"], tmp_path / "here")
    for b in here:
        assert (out / b.name).read_bytes() == b.read_bytes(), f"{b.name} differs"


def test_trajectory_npz_is_deflated_and_reads_back_exactly(tmp_path):
    """trajectory.npz at zlib level 1: every array back bit for bit, through np.load as through
    Trajectory.load, each member deflated (the file smaller than its arrays)."""
    from fts_mj.trajectory import Trajectory

    rng = np.random.default_rng(5)
    traj = blank_trajectory(4000, 4)
    traj.t[:] = np.arange(4000) * 1e-3
    traj.x[:] = np.cumsum(rng.normal(size=traj.x.shape), axis=0)
    traj.delivered[:] = rng.random(traj.delivered.shape) < 0.5
    path = tmp_path / "trajectory.npz"
    traj.save(path)
    back = Trajectory.load(path)
    arrays = traj.arrays()
    with np.load(path) as z:
        assert sorted(z.files) == sorted(arrays)
        for k, v in arrays.items():
            assert z[k].dtype == np.asarray(v).dtype
            np.testing.assert_array_equal(z[k], v)
            np.testing.assert_array_equal(getattr(back, k), v)
    with zipfile.ZipFile(path) as zf:
        assert {i.compress_type for i in zf.infolist()} == {zipfile.ZIP_DEFLATED}
    assert path.stat().st_size < 0.8 * sum(np.asarray(v).nbytes for v in arrays.values())


def test_png_written_at_the_cheap_level_has_the_same_pixels(tmp_path):
    """save_figure's PNG (zlib level 1) holds the pixels of matplotlib's own PNG (level 6)."""
    import PIL.Image

    from fts_mj.analysis.figures import new_figure, save_figure

    fig = new_figure(figsize=(4, 3))
    ax = fig.subplots()
    ax.plot(np.linspace(0, 1, 200), np.sin(np.linspace(0, 9, 200)), label="arm 1")
    ax.set_ylabel(r"$x_i$ [rad]")
    ax.legend()
    (ours,) = save_figure(fig, tmp_path / "ours.png", dpi=120)
    fig.savefig(tmp_path / "mpl.png", format="png", dpi=120)
    a = np.asarray(PIL.Image.open(ours))
    b = np.asarray(PIL.Image.open(tmp_path / "mpl.png"))
    assert a.shape == b.shape and np.array_equal(a, b)
    with PIL.Image.open(ours) as im:
        assert im.format == "PNG"


def test_the_warm_phase_table_is_the_bench_objects():
    """docs/results/performance.md's phase table: one row per stored phase, as stored, the
    run's process in all last; a bench object without the profile says so."""
    from fts_mj.studies import numbers as N

    prof = {"load_average": 0.5, "cpus": 2, "phases": {"import numpy": {"wall_s": 0.123, "cpu_s": 0.111},
                                                       "loop (Run.wall_time_s)": {"wall_s": 0.3}},
            "total_in_this_process": {"wall_s": 2.5, "cpu_s": 2.25}}
    text = N.SPANS["bench_first_run_phases"].make(N.Ctx(bench={"first_run": {"warm_phases": prof}}))
    assert text.splitlines()[2:] == ["| import numpy | 0.12 | 0.11 |", "| loop (Run.wall_time_s) | 0.30 |  |",
                                     "| **the run's process in all** (load average 0.5 on 2 cores) | **2.50** | 2.25 |"]
    assert "no profile" in N.SPANS["bench_first_run_phases"].make(N.Ctx(bench={}))


# a run whose figures stall in the worker (a marker file once drawing has begun), to be interrupted
STALLED = r"""
import pathlib, sys, time
import fts_mj.analysis.plots as plots
def stalled(*a, **k):
    pathlib.Path(sys.argv[1]).touch()
    time.sleep(120)
plots.paper_figures = stalled
from fts_mj.cli import main
sys.exit(main(sys.argv[2:]))
"""


def _session(sid: int) -> list[int]:
    """Live processes of session ``sid`` (the worker and its helpers have groups of their own, not sessions)."""
    pids = []
    for d in os.listdir("/proc"):
        try:
            fields = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[3]) == sid and fields[0] != "Z":
            pids.append(int(d))
    return pids


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_run_interrupted_while_its_worker_draws_ends_it_and_keeps_the_old_run(tmp_path, sig):
    """Ctrl-C (or SIGTERM) to the run while the worker's processes draw: the run says so in one
    line and exits 130 (143), the folder keeps the run it held (no staging folder, no part file),
    and none of the processes it forked is left."""
    import signal
    import time

    out, marker = tmp_path / "run", tmp_path / "drawing"
    short = ["--no-video", "--set", "sim.t_final=0.2", "--set", "schedule.clip_to_run=true"]
    env = {**os.environ, **ON}
    first = subprocess.run([sys.executable, "-m", "fts_mj", "-q", "run", *short, "--no-figures", "--out", str(out)],
                           env=env, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert first.returncode == 0, first.stderr
    before = sorted(p.name for p in out.iterdir())
    p = subprocess.Popen([sys.executable, "-c", STALLED, str(marker), "-q", "run", *short, "--set", "gains.k1=9",
                          "--force", "--out", str(out)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, start_new_session=True, cwd=ROOT)
    try:
        deadline = time.monotonic() + 300
        while not marker.exists():
            assert p.poll() is None and time.monotonic() < deadline, p.stderr.read() if p.poll() is not None else ""
            time.sleep(0.02)
        deadline = time.monotonic() + 10
        while len(_session(p.pid)) < 4 and time.monotonic() < deadline:  # the run, the worker, its two helpers
            time.sleep(0.02)
        assert len(_session(p.pid)) == 4
        p.send_signal(getattr(signal, sig))
        err = p.communicate(timeout=60)[1]
        deadline = time.monotonic() + 10
        while _session(p.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _session(p.pid) == [], "processes left"
    finally:
        if _session(p.pid):
            for pid in _session(p.pid):
                os.kill(pid, signal.SIGKILL)
    assert p.returncode == (130 if sig == "SIGINT" else 143), err
    assert err.strip().splitlines()[-1] == f"fts-mj run: {'interrupted' if sig == 'SIGINT' else 'terminated'}", err
    assert sorted(p.name for p in out.iterdir()) == before
    assert not list(out.rglob("*.part")) and not list(out.glob(".staging-*"))
