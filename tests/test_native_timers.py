"""MuJoCo's profiling timers are off while a run steps, and only then (fts_mj.model.native.timers_off).

The bindings install a clock as the global ``mjcb_time``, read around every stage of every
``mj_step``. A run does not read ``d.timer``, so it steps with ``mjcb_time`` NULL: the same
state bit for bit, less work per step. Outside a run MuJoCo is as the bindings left it."""
import contextlib

import mujoco
import numpy as np
import pytest

from fts_mj.model import native
from fts_mj.scenario import load_scenario
from fts_mj.simulation import run, setup

pytestmark = pytest.mark.skipif(native.available() is not None, reason="MuJoCo's library is not reachable")


def _slot():
    return native._time_slot().value


@pytest.fixture(scope="module")
def short():
    return load_scenario().replace({"sim.t_final": 2.1})  # past a progress report at k = 1000 and 2000


@pytest.mark.parametrize("loop", ["auto", "python"])
def test_the_timers_are_off_during_a_run_and_back_after(short, loop):
    before = _slot()
    assert before is not None, "the bindings install a clock as mjcb_time"
    seen = []
    r = run(setup(short), loop=loop, progress=lambda k, n: seen.append(_slot()))
    assert r.error is None
    assert seen[:-1] and all(v is None for v in seen[:-1])  # every report from inside the loop
    assert _slot() == before
    # and a user's own stepping is profiled again
    m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><joint/><geom size='.1'/></body></worldbody></mujoco>")
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d, nstep=20)
    assert d.timer[0].number == 20 and d.timer[0].duration > 0.0


def test_the_run_is_bitwise_the_same_with_the_timers_on(short, monkeypatch):
    off = run(setup(short)).trajectory
    monkeypatch.setattr(native, "timers_off", contextlib.nullcontext)
    on = run(setup(short)).trajectory
    for name in ("x", "xd", "tau", "vhat", "phi", "psi", "s"):
        np.testing.assert_array_equal(getattr(on, name), getattr(off, name), err_msg=name)


def test_nested_blocks_restore_once_the_last_one_ends():
    before = _slot()
    with native.timers_off():
        with native.timers_off():
            assert _slot() is None
        assert _slot() is None  # the inner block's end does not put the clock back
    assert _slot() == before


def test_a_failing_run_puts_the_clock_back(short):
    before = _slot()
    r = run(setup(short.replace({"sim.max_torque": 1.0})))
    assert r.error is not None
    assert _slot() == before
