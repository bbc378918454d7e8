"""A physics test for CI, as the how-to "A CI physics test" writes it: the law of
examples/my_law.py synchronizes the paper's four arms with continuous communication.

    python -m pytest -q examples/test_my_law.py
"""
import os

import numpy as np
import pytest

import fts_mj

LAW = "examples/my_law.py:SaturatedPD"
# FTS_MJ_BROKEN=1 breaks the law on purpose (no pull towards the leader): the first test must then fail
BROKEN = {"controller.params.kp": 0.0} if os.environ.get("FTS_MJ_BROKEN") else {}


@pytest.fixture(scope="module")
def result():
    scenario = fts_mj.load_scenario(overrides={"controller.law": LAW, "schedule.rest_intervals": [],
                                               "sim.t_final": 6.0, **BROKEN})
    return fts_mj.simulate(scenario)


def test_positions_synchronize_within_the_run(result):
    # settling: the first time after which every joint of every arm stays within 1e-2 rad of the leader
    assert result.metrics["settling_time_position"] is not None
    assert result.metrics["settling_time_position"] < 6.0


def test_the_command_is_saturated_as_declared(result):
    u_max = 20.0  # SaturatedPD's default u_max [rad/s^2]
    assert np.abs(result.trajectory.law["law_u"]).max() <= u_max + 1e-12


def test_the_torques_stay_finite_and_bounded(result):
    assert result.metrics["complete"]
    assert result.metrics["max_abs_torque"] < 1e3  # [N m]


def test_the_law_runs_compiled_in_the_step(result):
    # numba accepted it: the fused loop ran it (else loop_note says, in one line, what numba refused)
    assert result.metrics["loop"] == "fused", result.metrics.get("loop_note")
