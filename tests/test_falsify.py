"""fts-mj falsify: every sampled point is a legal scenario of its space (hypothesis), the
optimisers are deterministic, a killed search resumes to the same result, the best case
reproduces through fts-mj run and check."""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from fts_mj.network.schedule import schedule_from_intervals
from fts_mj.scenario import load_scenario
from fts_mj.studies.falsify import CMAES, LossSpace, RandomSearch, RestSpace, build_space

ROOT = Path(__file__).resolve().parent.parent


def unit_points(dim):
    return st.lists(st.floats(0.0, 1.0, allow_nan=False), min_size=dim, max_size=dim)


@st.composite
def rest_cases(draw):
    eps = draw(st.sampled_from([0.3, 0.5, 0.568, 0.7, 0.8, 0.836, 0.9, 0.95]))
    dt = draw(st.sampled_from([1e-3, 2e-3, 5e-3]))
    mu = draw(st.sampled_from([0.5, 1.0, 2.0, 3.3]))
    rho = draw(st.sampled_from([None, 0.05, 0.1 * mu]))
    cycles = draw(st.integers(1, 6))
    t_final = draw(st.sampled_from([3.0, 15.0]))
    rho = min(rho if rho is not None else 0.1 * mu, (1 - eps) * mu)
    space = RestSpace(eps, rho, mu, dt, t_final, cycles)
    return space, draw(unit_points(space.dim))


@settings(max_examples=300, deadline=None)
@given(rest_cases())
@example(case=(RestSpace(0.3, 0.33, 3.3, 1e-3, 3.0, 1), [1.0, 0.0]))  # a cycle longer than the run (found by CI)
def test_every_sampled_rest_schedule_is_in_the_papers_class(case):
    space, z = case
    n, rho_k, mu_k = space.steps
    rest = space.intervals(z)
    sched = schedule_from_intervals(rest, space.t_final, clip=False, dt=space.dt)  # raises if malformed
    assert len(sched.rest) == len(rest) >= 1
    for a, b in rest:  # whole steps of dt, each interval at least one step
        for v in (a, b):
            assert abs(v / space.dt - round(v / space.dt)) < 1e-9 * max(1, v / space.dt)
    prev = 0.0
    for t, s, e in sched.cycles:
        c, r = round((s - t) / space.dt), round((e - s) / space.dt)
        assert c >= rho_k and r >= 1 and c + r <= mu_k  # in whole steps, exactly
        assert r <= space.eps / (1 - space.eps) * c * (1 + 1e-9)  # rest ratio r / (c + r) <= eps
        # as the Schedule measures them from the float end points (to the rounding of k * dt)
        assert (e - s) / (e - t) <= space.eps * (1 + 1e-9)
        assert s - t >= space.rho * (1 - 1e-9) and e - t <= space.mu * (1 + 1e-9)
        assert t == prev
        prev = e
    assert rest[-1][1] <= space.t_final


@settings(max_examples=100, deadline=None)
@given(st.data())
def test_every_sampled_rest_schedule_is_a_legal_scenario(data):
    base = load_scenario(None, {"sim.t_final": 4.0})
    space = build_space(base, ["rest"], eps=data.draw(st.sampled_from([0.5, 0.8, 0.9])),
                        cycles=data.draw(st.integers(1, 4)))
    z = data.draw(unit_points(space.dim))
    s = base.replace(space.overrides(z))  # validated: sorted, disjoint, >= one step, within the run
    assert s.schedule.rest_ratio is None
    assert s.schedule.rest_intervals == tuple(tuple(p) for p in space.parts[0].intervals(z))


def test_one_cycle_spans_the_periodic_schedules():
    space = RestSpace(0.8, 0.2, 2.0, 1e-3, 15.0, cycles=1)
    lo, hi = space.length_range
    assert (lo, hi) == (201, 2000)  # a cycle needs 200 steps of communication and one of rest
    # length 1000 steps (u picks the 800th of 1800 lengths), the most rest it allows (v = 1): 800 steps
    rest = space.intervals([799.5 / 1800, 1.0])
    assert rest[:2] == [[0.2, 1.0], [1.2, 2.0]] and len(rest) == 15  # P = 1 s at rest ratio 0.8
    assert space.intervals([1.0, 1.0])[:1] == [[0.4, 2.0]]  # the longest cycle, mu, at ratio 0.8


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 6), st.sampled_from([0.01, 0.1, 0.3]), st.data())
def test_every_sampled_loss_pattern_keeps_its_budget(count, rate, data):
    links = ("0-1", "1-2", "2-3", "1-4")
    space = LossSpace(links, count, rate, 1e-3, 5.0)
    wins = space.windows(data.draw(unit_points(space.dim)))
    lost = 0.0
    for link, pairs in wins.items():
        assert link in links
        sched = schedule_from_intervals(pairs, 5.0, clip=False, dt=1e-3)  # sorted, disjoint, separated
        lost += sum(e - s for s, e in sched.rest)
    assert sum(len(p) for p in wins.values()) <= count
    assert lost <= rate * len(links) * 5.0 * (1 + 1e-9) + 1e-3 * count  # at least one step per window


@pytest.mark.parametrize("cls", [RandomSearch, CMAES])
def test_optimisers_are_deterministic_given_seed_and_values(cls):
    def trace(seed):
        opt, out = cls(5, seed, 30), []
        while pts := opt.ask():
            vals = [float(np.sum((p - 0.3) ** 2)) for p in pts]
            np.random.random(3)  # another user of numpy's global generator changes nothing
            opt.tell(pts, vals)
            out += [p.tolist() for p in pts]
        return out

    a, b = trace(0), trace(0)
    assert a == b and len(a) == 30
    assert trace(1) != a
    assert all(0.0 <= v <= 1.0 for p in a for v in p)


def test_cma_beats_random_search_on_a_smooth_bowl():
    def best(cls):
        opt, b = cls(4, 0, 120), math.inf
        while pts := opt.ask():
            vals = [float(np.sum((p - 0.8) ** 2)) for p in pts]
            b = min(b, *vals)
            opt.tell(pts, vals)
        return b

    cma_best, random_best = best(CMAES), best(RandomSearch)
    assert cma_best < 0.02 < 0.36  # from its start at 0.5 (a squared distance of 0.36)
    assert cma_best < random_best


def _falsify_cmd(out):
    return [sys.executable, "-m", "fts_mj", "falsify", "--set", "sim.t_final=1.2", "--set",
            "schedule.clip_to_run=true", "--space", "rest", "--eps", "0.8", "--mu", "0.6", "--require",
            "late: always[0.8, end] (e_x <= 1.5)", "--budget", "8", "--workers", "1", "--out", str(out)]


def test_a_killed_search_resumes_to_the_same_result(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONWARNINGS": "ignore"}
    whole = tmp_path / "whole"
    subprocess.run(_falsify_cmd(whole), check=True, env=env, capture_output=True, timeout=900)
    killed = tmp_path / "killed"
    proc = subprocess.Popen(_falsify_cmd(killed), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.time() + 600
    while time.time() < deadline and len(list((killed / "runs").glob("*.json"))) < 3:
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)  # the search and its pool's workers, mid-search
    proc.wait()
    done = len(list((killed / "runs").glob("*.json")))
    assert 3 <= done and not (killed / "summary.json").exists()
    out = subprocess.run(_falsify_cmd(killed), check=True, env=env, capture_output=True, text=True, timeout=900)
    assert f"found in {killed / 'runs'}" in out.stdout
    a = json.loads((whole / "summary.json").read_text())
    b = json.loads((killed / "summary.json").read_text())
    assert b["runs_reused"] >= done
    for s in (a, b):
        s.pop("runs_computed"), s.pop("runs_reused")
        for o in s["optimisers"].values():
            o.pop("wall_s")
    assert a == b
    assert (whole / "trace.csv").read_text() == (killed / "trace.csv").read_text()
    assert (whole / "best.toml").read_text() == (killed / "best.toml").read_text()


def test_best_case_reproduces_through_run_and_check(tmp_path):
    from fts_mj.cli import main

    out = tmp_path / "f"
    assert main(_falsify_cmd(out)[3:]) == 0
    s = json.loads((out / "summary.json").read_text())
    best = s["best"]
    rec = json.loads((out / "runs" / f"{best['run']}.json").read_text())
    run = tmp_path / "run"
    assert main(["run", "--config", str(out / "best.toml"), "--out", str(run), "--no-video", "--no-figures"]) == 0
    m = json.loads((run / "metrics.json").read_text())
    assert m["requirements"]["late"] == rec["metrics"]["requirements"]["late"] == best["robustness"]  # bit for bit
    assert m["final_position_error"] == rec["metrics"]["final_position_error"]
    assert main(["check", "--config", str(out / "best.toml")]) == (1 if best["violates"] else 0)


def test_falsify_help_ends_with_the_eps_08_case(capsys):
    from fts_mj.cli import main

    with pytest.raises(SystemExit):
        main(["falsify", "--help"])
    last = capsys.readouterr().out.strip().splitlines()[-1].strip()
    assert last == ("fts-mj falsify --space rest --eps 0.8 --require 'sync: eventually[0, 10] always (e_x <= 0.01)' "
                    "--budget 300 --out runs/falsify-eps08")


def test_pool_and_dask_give_the_same_search(tmp_path):
    distributed = pytest.importorskip("distributed")
    from fts_mj.studies.falsify import falsify, trace_rows

    base = load_scenario(None, {"sim.t_final": 0.6, "schedule.clip_to_run": True}).replace(
        {"requirements": [{"name": "late", "formula": "always[0.3, end] (e_x <= 2.4)"}]})
    space = build_space(base, ["rest"], eps=0.8, mu=0.3)
    local = falsify(base, space, "late", tmp_path / "local", budget=3, workers=1, progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=":0") as cluster:
        remote = falsify(base, space, "late", tmp_path / "dask", budget=3, dask=cluster.scheduler_address,
                         progress=False)
    assert trace_rows(local) == trace_rows(remote)
    assert len(local.evaluations) == 6 and local.computed >= 2
