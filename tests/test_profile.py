"""`fts-mj bench --profile` (fts_mj/studies/profile.py): the timed chunk steps the run's own
motion, every stage's timer lands in its own slot, the power count and the bound's arithmetic.
No assertion here is about speed: the figures are the benchmark's."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from fts_mj import fused
from fts_mj.scenario import load_scenario
from fts_mj.simulation import run, setup
from fts_mj.studies import profile as P


@pytest.fixture(scope="module")
def paper_st():
    return setup(load_scenario().replace({"sim.t_final": 0.05, "schedule.clip_to_run": True}))


def test_timed_chunk_steps_the_same_run(paper_st):
    """The chunk with every stage wrapped in a timer gives the plain chunk's trajectory bit for
    bit, and each stage's cycles land in its own column: the tick stages at every control tick,
    the physics at every step, nothing in the sensors' slot of a run without sensors."""
    steps = int(round(paper_st.scenario.sim.t_final / paper_st.scenario.sim.dt))
    plain = run(paper_st).trajectory
    buf = np.zeros((steps + 2, P._WIDTH), dtype=np.int64)
    saved = fused.chunk_for
    chunk = P.instrumented_chunk(buf)
    fused.chunk_for = lambda *a, **k: chunk
    try:
        timed = run(paper_st).trajectory
    finally:
        fused.chunk_for = saved
    for name in ("x", "xd", "vhat", "tau", "phi", "psi", "s"):
        assert np.array_equal(getattr(plain, name), getattr(timed, name)), name
    assert buf[0, 0] == steps  # one row per step
    rows = buf[1:steps + 1]
    col = dict(zip(P.STAGES, rows.T))
    for name in ("mj_step1", "mj_step2", "deliver", "law_tick", "actuate", "log"):
        assert np.all(col[name] > 0), name  # the paper's run ticks and logs at every step
    assert not col["sources"].any()  # no sensors, the plant's own model: that stage never runs
    # a half's slot holds the half, MuJoCo's call inside it
    assert np.all(col["physics_first_rest"] >= col["mj_step1"])
    assert np.all(col["physics_second_rest"] >= col["mj_step2"])
    assert np.all(np.diff(rows[:, P._START]) > 0)  # each step starts after the last


def test_powers_counted_from_the_links(paper_st):
    """The paper's ring of 4 with the leader pinned to arm 1: 9 links of G, 4 pairs of reverse
    links sharing a power, 2 joints; exchange 1 and 2 each take (9 - 4) x 2 powers and the
    estimator 4 x 2: 28 per tick."""
    got = P.law_profile(paper_st, ticks=3, repeats=1)
    assert (got["links"], got["n_agents"], got["dof"]) == (9, 4, 2)
    assert got["powers_per_tick"] == (9 - 4) * 2 * 2 + 4 * 2


def test_limit_arithmetic():
    """bound = native / (the split step + the in-loop tick per physics step); measured = native / median step."""
    stages = {"per_step_us": {"mj_step1": 2.0, "mj_step2": 1.0, "law_tick": 0.75}, "physics_steps_per_tick": 2,
              "step_us": 5.0}
    law = {"tick_us": 1.5, "powers_us": 1.0}
    got = P.limit({"mj_step": 3.3, "mj_step_timers_off": 2.9, "mj_step1_step2": 3.1}, law, stages)
    assert got["bound"] == pytest.approx(3.3 / (3.1 + 0.75))
    assert got["bound_timers_off"] == pytest.approx(2.9 / (3.1 + 0.75))
    assert got["without_powers"] == pytest.approx(3.3 / (3.1 + 0.75 - 0.5))
    assert got["measured"] == pytest.approx(3.3 / 5.0)
    assert got["loop_overhead_us"] == pytest.approx(5.0 - 3.0 - 0.75)


def test_cycle_counter_rate():
    """The cycle counter advances with time: its rate against perf_counter is positive and the
    same in two measurements (a constant-rate counter) within 20 %."""
    a, b = P.cycles_per_us(0.02), P.cycles_per_us(0.02)
    assert a > 1.0 and b > 1.0
    assert abs(a - b) / max(a, b) < 0.2


def test_profile_flag_in_cli(capsys):
    """`fts-mj bench --help` names --profile."""
    from fts_mj.cli import main

    with pytest.raises(SystemExit):
        with warnings.catch_warnings():
            main(["bench", "--help"])
    assert "--profile" in capsys.readouterr().out
