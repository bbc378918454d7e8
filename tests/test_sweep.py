"""Sweeps: planning, the local pool against Dask, and resuming an interrupted sweep."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from fts_mj.errors import ScenarioError
from fts_mj.studies.sweep import parse_vary, plan, run_sweep, write_results

# 1 s runs: cycles of at most 0.4 s so that a generated schedule fits
SHORT = {"sim.t_final": 1.0, "schedule.clip_to_run": True, "schedule.rest_ratio": 0.3, "schedule.mu": 0.4}


@pytest.fixture(scope="module")
def short(paper):
    return paper.replace(SHORT)


def test_parse_vary_range_and_list():
    v = parse_vary("schedule.rest_ratio=0.1:0.8:15")
    assert v.key == "schedule.rest_ratio" and len(v.values) == 15
    assert v.values[0] == 0.1 and v.values[1] == 0.15 and v.values[-1] == 0.8  # 12 digits, no 0.15000000000000002
    assert parse_vary("sim.dt=1e-4,2e-4,5e-4,1e-3").values == (1e-4, 2e-4, 5e-4, 1e-3)
    assert parse_vary("controller.phi_dot=analytic,backward").values == ("analytic", "backward")
    for bad in ("gains.k1", "gains.k1=1:2", "gains.k1=1,1", "gains.k1=1:2:0"):
        with pytest.raises(ScenarioError):
            parse_vary(bad)


def test_plan_is_the_product_times_seeds_and_validated(short):
    specs = plan(short, [parse_vary("gains.k1=6,8"), parse_vary("schedule.rest_ratio=0.2,0.4")], seeds=3)
    assert len(specs) == 12 and len({s.key for s in specs}) == 12
    assert [(s.values, s.seed) for s in specs[:4]] == [((6, 0.2), 0), ((6, 0.2), 1), ((6, 0.2), 2), ((6, 0.4), 0)]
    with pytest.raises(ScenarioError, match="rest_ratio"):  # every scenario is validated before any run
        plan(short, [parse_vary("schedule.rest_ratio=0.5,1.5")])


def _sweep_specs(short):
    return plan(short, [parse_vary("schedule.rest_ratio=0.2,0.6")], seeds=2)


def test_local_pool_and_dask_give_the_same_results_csv(short, tmp_path):
    distributed = pytest.importorskip("distributed")
    varies = [parse_vary("schedule.rest_ratio=0.2,0.6")]
    specs = _sweep_specs(short)
    local = run_sweep(specs, tmp_path / "local", workers=2, progress=False)
    write_results(local, varies, plots=True)
    assert local.computed == 4 and local.reused == 0
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=":0") as cluster:
        # the scheduler's address, as `fts-mj sweep --dask ADDRESS` passes it
        remote = run_sweep(specs, tmp_path / "dask", dask=cluster.scheduler_address, progress=False)
    write_results(remote, varies, plots=False)
    a = (tmp_path / "local" / "results.csv").read_text()
    b = (tmp_path / "dask" / "results.csv").read_text()
    assert a == b  # byte for byte: same runs, same numbers, same order
    rows = a.splitlines()
    assert len(rows) == 5 and rows[0].startswith("schedule.rest_ratio,seed,t_final,run,complete,")
    # the generated schedules meet their target (to a few ulps) and feed the bounds
    for spec in specs:
        m = local.records[spec.key]["metrics"]
        assert m["rest_ratio_max"] == pytest.approx(spec.values[0], rel=1e-12)
        assert (m["bound_T"] is not None) == (spec.values[0] < 2.1 / 3.7)
    assert (tmp_path / "local" / "settling_time.png").stat().st_size > 1000


def test_killed_sweep_resumes_and_computes_only_the_missing_runs(paper, tmp_path):
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "fts_mj", "sweep", "--vary", "schedule.rest_ratio=0.1:0.8:8",
           "--set", "sim.t_final=3", "--set", "schedule.clip_to_run=true", "--workers", "1",
           "--out", str(out), "--no-plots"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    runs = out / "runs"
    try:
        deadline = time.time() + 120
        while time.time() < deadline and proc.poll() is None:
            if runs.is_dir() and len(list(runs.glob("*.json"))) >= 2:
                break
            time.sleep(0.01)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its pool worker: the session we started
        proc.wait()
    done = {p.name: p.stat().st_mtime_ns for p in runs.glob("*.json")}
    assert 2 <= len(done) < 8, f"the sweep was not interrupted part-way ({len(done)} of 8 runs on disk)"
    for p in runs.glob("*.json"):
        json.loads(p.read_text())  # every file on disk is whole (atomic writes)

    specs = plan(paper.replace({"sim.t_final": 3.0, "schedule.clip_to_run": True}),
                 [parse_vary("schedule.rest_ratio=0.1:0.8:8")])
    again = run_sweep(specs, out, workers=1, progress=False)
    assert again.reused == len(done) and again.computed == 8 - len(done)
    assert {p.name: p.stat().st_mtime_ns for p in runs.glob("*.json") if p.name in done} == done  # untouched
    third = run_sweep(specs, out, workers=1, progress=False)
    assert third.computed == 0 and third.reused == 8


def test_a_diverging_run_is_a_record_not_a_crash(short):
    """A sweep maps where synchronization fails: a run stopped by sim.max_torque is recorded."""
    from fts_mj.studies.sweep import run_one

    toml = short.replace({"sim.max_torque": 1.0}).to_toml()  # the first tick needs ~665 N m
    rec = run_one(toml, 3.0)
    m = rec["metrics"]
    assert m["complete"] is False and "diverged" in rec["error"] and "sim.max_torque" in rec["error"]
    assert m["settling_time_position"] is None and "tail_velocity_error" not in m
    json_ok = __import__("json").dumps(rec, allow_nan=False)  # a record is always valid JSON
    assert json_ok


def test_sweep_command_takes_generator_targets_with_the_varied_rest_ratio(tmp_path, capsys):
    """--set schedule.mu needs schedule.rest_ratio set: the varied value provides it."""
    from fts_mj.cli import main

    rc = main(["sweep", "--vary", "schedule.rest_ratio=0.5", "--set", "schedule.mu=0.4", "--set", "sim.t_final=1",
               "--out", str(tmp_path), "--workers", "1", "--no-plots"])
    assert rc == 0, capsys.readouterr().err
    row = (tmp_path / "results.csv").read_text().splitlines()[1].split(",")
    assert row[0] == "0.5" and "1 computed" in capsys.readouterr().out


def test_warnings_that_differ_only_in_numbers_are_reported_once_with_a_count():
    """A warning repeated at every varied value (e.g. each loss rate) is one line, which says in
    how many runs it came up; different warnings stay apart."""
    from fts_mj.studies.sweep import counted_notes

    records = {"a": {"metrics": {"warnings": ["loss at rate 0.1: outside Theorem 2", "delay: outside Theorem 2"]}},
               "b": {"metrics": {"warnings": ["loss at rate 0.25: outside Theorem 2"]}},
               "c": {"metrics": {"warnings": ["loss at rate 3e-05: outside Theorem 2"]}},
               "d": {"metrics": {"warnings": []}}}
    out = counted_notes(records, lambda rec: rec["metrics"]["warnings"], 4)
    assert out == ["delay: outside Theorem 2 (in 1 of 4 runs)", "loss at rate 0.1: outside Theorem 2 (in 3 of 4 runs)"]


def test_a_far_off_bound_does_not_squash_the_measured_settling_times(tmp_path):
    """A bound of 1565 s beside settling times of 5-8 s in 15 s runs: the axis spans the data and
    the run's end, and the bound's legend entry says it runs off the axis and how far."""
    from fts_mj.studies.sweep import Vary, sweep_figures

    rows = [{"schedule.rest_ratio": eps, "seed": seed, "t_final": 15.0, "settling_time_position": 5.0 + eps + seed,
             "settling_time_velocity": 7.0 + eps, "bound_T": b, "bound_T_best": b / 2, "tail_velocity_error": 1e-3,
             "complete": True, "rest_ratio_max": None} for eps, b in ((0.2, 20.0), (0.5, 1565.0)) for seed in (0, 1)]
    ax = sweep_figures(rows, [Vary("schedule.rest_ratio", (0.2, 0.5))], tmp_path, paths=False)[0].axes[0]
    lo, hi = ax.get_ylim()
    assert lo == pytest.approx(5.2 / 1.6) and hi == pytest.approx(1.6 * 15.0)
    labels = [line.get_label() for line in ax.get_lines()]
    assert "bound (26), scenario's l1, l2 (off the axis, up to 1565 s)" in labels


def test_the_tail_figures_are_the_whole_runs_over_its_last_seconds(short):
    """run_one's tail figures, computed on the tail's rows alone, are the whole run's error and
    torque arrays taken over the rows of its last ``tail`` seconds, to the last bit."""
    import numpy as np

    from fts_mj.api import simulate
    from fts_mj.studies.sweep import run_one

    traj = simulate(short).trajectory
    for tail in (0.25, 0.5):
        rec = run_one(short.to_toml(), tail)
        win = traj.t >= traj.t[-1] - tail
        assert 0 < win.sum() < len(traj)
        m = rec["metrics"]
        assert m["tail_position_error"] == float(traj.position_error[win].max())
        assert m["tail_velocity_error"] == float(traj.velocity_error[win].max())
        assert m["tail_max_abs_torque"] == float(np.abs(traj.tau[win]).max())
    first = len(traj) // 3
    assert np.array_equal(traj.position_error_from(first), traj.position_error[first:])
    assert np.array_equal(traj.velocity_error_from(first), traj.velocity_error[first:])
    assert np.array_equal(traj.position_error, np.abs(traj.x - traj.x0[:, None, :]).max(axis=(1, 2)))


class _Inline:
    """A backend that runs each submitted run at once in this process and notes how many of
    its futures were unfinished business of the sweep (submitted, not yet collected)."""

    attributes = False

    def __init__(self, workers):
        self.workers, self.outstanding, self.most = workers, set(), 0

    def submit(self, fn, *args):
        from concurrent.futures import Future

        fut = Future()
        fut.set_result(fn(*args))
        self.outstanding.add(fut)
        self.most = max(self.most, len(self.outstanding))
        return fut

    def wait_any(self, futures):
        done = {next(iter(futures))}  # one at a time: the sweep refills before the next
        self.outstanding -= done
        return done

    def lost(self, fut):
        return None


def test_a_sweep_keeps_a_run_queued_behind_each_running_one(short, tmp_path):
    """A worker that finishes a run finds its next one waiting: the sweep hands the pool two
    runs per worker (QUEUED_PER_WORKER), not one, so no worker waits for this process to write
    a record and send the next run."""
    from fts_mj.studies.sweep import QUEUED_PER_WORKER

    specs = plan(short, [parse_vary("gains.k1=6,7,8,9,10,11")])
    backend = _Inline(2)
    res = run_sweep(specs, tmp_path / "s", backend=backend, progress=False, tail=0.1)
    assert res.computed == 6
    assert QUEUED_PER_WORKER == 2 and backend.most == 4
