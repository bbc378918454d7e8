"""Rules 1 and 2 of issue 10: schedules are cut at the end of a short run, and generated
schedules live on the time grid (ends k * dt, no interval shorter than one step)."""
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fts_mj.errors import ScheduleError
from fts_mj.network.schedule import schedule_from_intervals
from fts_mj.network.generator import generate_schedule
from fts_mj.studies.sweep import parse_vary


def _grid_facts(s, dt):
    """(largest |end / dt - k| relative, shortest interval) over every communication and rest."""
    ends = [v for pair in s.rest for v in pair]
    off = max((abs(v / dt - round(v / dt)) / max(1.0, round(v / dt)) for v in ends), default=0.0)
    lengths = [b - a for t, sm, e in s.cycles for a, b in ((t, sm), (sm, e))]
    return off, min(lengths, default=math.inf)


@settings(max_examples=300, deadline=None)
@given(eps=st.floats(0.05, 0.9), mu=st.floats(0.2, 3.0), frac=st.floats(0.05, 1.0),
       dt=st.sampled_from([1e-3, 5e-4, 2e-3, 1e-2, 0.003]), steps=st.integers(0, 20000),
       seed=st.integers(0, 2 ** 32 - 1))
def test_generated_schedule_is_on_the_grid(eps, mu, frac, dt, steps, seed):
    rho = frac * (1 - eps) * mu
    t_final = (math.ceil(2 * mu / dt) + steps) * dt
    try:
        s = generate_schedule(rest_ratio=eps, rho=rho, mu=mu, t_final=t_final, seed=seed, dt=dt)
    except ScheduleError as exc:  # targets the grid cannot hold (a rest < one step): said so
        assert "time grid" in str(exc) or "too short" in str(exc)
        return
    off, shortest = _grid_facts(s, dt)
    assert off <= 1e-9
    assert shortest >= dt * (1 - 1e-9)
    assert s.rest[-1][1] <= t_final and s.rest[0][0] > 0
    # the generator's guarantees, in whole steps (to the rounding of k * dt: 1e-9 relative)
    assert s.rest_ratio_max <= eps * (1 + 1e-9)
    assert s.rho >= rho * (1 - 1e-9) and s.mu <= mu * (1 + 1e-9)
    # and the targets are attained to one step
    assert s.rho - rho < dt * (1 + 1e-9) and mu - s.mu < dt * (1 + 1e-9)
    # (two steps: one from eps * mu_k, one when rho = (1 - eps) mu leaves no room)
    assert eps - s.rest_ratio_max < 2.0 / math.floor(mu / dt * (1 + 1e-9)) + 1e-9
    assert generate_schedule(rest_ratio=eps, rho=rho, mu=mu, t_final=t_final, seed=seed, dt=dt).rest == s.rest


def test_the_readme_rest_ratio_sweep_is_valid_for_every_value_and_seed(paper):
    """All 300 (value, seed) pairs of `--vary schedule.rest_ratio=0.1:0.8:15 --seeds 20`, seeds
    3, 4, 11, 12, 16 among them (they made a rest shorter than sim.dt before)."""
    for eps in parse_vary("schedule.rest_ratio=0.1:0.8:15").values:
        for seed in range(20):
            sc = paper.replace({"schedule.rest_ratio": eps, "sim.seed": seed})  # validates against dt
            from fts_mj.network.build import build_schedule

            s = build_schedule(sc.schedule, t_final=sc.sim.t_final, seed=seed, dt=sc.sim.dt)
            off, shortest = _grid_facts(s, sc.sim.dt)
            assert off <= 1e-9 and shortest >= sc.sim.dt * (1 - 1e-9)
            assert s.rest_ratio_max <= eps * (1 + 1e-9)


def test_a_rest_ratio_the_grid_cannot_hold_is_a_one_line_error():
    with pytest.raises(ScheduleError, match="time grid") as info:
        generate_schedule(rest_ratio=0.01, mu=0.05, t_final=1.0, seed=0, dt=1e-3)
    assert "\n" not in str(info.value)


# -- rule 1: short runs ---------------------------------------------------------------------------

def test_short_run_cuts_the_rest_intervals(paper):
    sc = paper.replace({"sim.t_final": 3.0})  # no extra key
    assert sc.schedule.clip_to_run is True
    from fts_mj.network.build import build_schedule

    s = build_schedule(sc.schedule, t_final=3.0, seed=0, dt=sc.sim.dt)
    assert s.rest == ((0.5, 2.0), (2.5, 3.0))  # [2.5, 3.5] cut at 3, the later two dropped


def test_clip_to_run_false_keeps_the_strict_check(paper):
    with pytest.raises(ScheduleError, match=r"reaches past the end.*clip_to_run"):
        paper.replace({"sim.t_final": 3.0, "schedule.clip_to_run": False})


def test_a_cut_shorter_than_one_step_is_dropped():
    s = schedule_from_intervals([(0.5, 1.0), (1.9995, 3.0)], 2.0, dt=1e-3)
    assert s.rest == ((0.5, 1.0),)
    s = schedule_from_intervals([(0.5, 1.0), (1.999, 3.0)], 2.0, dt=1e-3)  # exactly one step: kept
    assert s.rest == ((0.5, 1.0), (1.999, 2.0))


def test_interval_ends_print_so_that_different_numbers_read_differently():
    with pytest.raises(ScheduleError) as info:
        schedule_from_intervals([(0.5, 0.50000001), (0.5000000099, 1.0)], 2.0)
    assert "0.50000001" in str(info.value) and "0.5000000099" in str(info.value)


def test_run_with_a_short_t_final_records_the_intervals_used(tmp_path):
    from fts_mj.cli import main

    assert main(["run", "--set", "sim.t_final=3", "--no-figures", "--no-video", "--out", str(tmp_path / "r")]) == 0
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert metrics["rest_intervals"] == [[0.5, 2.0], [2.5, 3.0]]
    assert np.isclose(metrics.get("t_final", 3.0), 3.0)
