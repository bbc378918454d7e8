"""A blow-up that MuJoCo sees first (its warnings) stops the run at that step, naming the agent
and the joint, in one line, without MuJoCo's own log lines; the log ends at the blow-up."""
import json
import subprocess
import sys

import numpy as np
import pytest

import fts_mj
from fts_mj.errors import DivergenceError

# a = 1e5 makes the torque grow ~1e5-fold a step: MuJoCo refuses a control above 1e10 N m at
# the third step (t = 2 ms), long before sim.max_torque (raised out of the way) would
BLOW = {"gains.a": 1e5, "sim.max_torque": 1e300, "sim.t_final": 1.0}


def test_blow_up_is_reported_at_its_step_with_agent_and_joint(paper):
    s = paper.replace(BLOW)
    with pytest.raises(DivergenceError) as info:
        fts_mj.simulate(s)
    err = info.value
    assert err.quantity == "mujoco_warning"
    assert err.time == pytest.approx(0.002, abs=1e-12)
    assert err.agent == 2 and "joint 1: arm2/shoulder" in str(err) and "CTRL" in str(err)
    traj = err.result.trajectory
    assert traj.t[-1] == pytest.approx(err.time)  # the partial log ends at the blow-up, not after
    assert len(traj) == 3
    assert err.result.metrics["complete"] is False
    # the logged torque is the one MuJoCo refused: above its 1e10 N m limit
    assert np.abs(traj.tau[-1]).max() > 1e10


def test_blow_up_through_the_cli_is_one_line_without_absl(tmp_path):
    args = [sys.executable, "-m", "fts_mj", "run", "--out", str(tmp_path / "r"), "--no-video", "--no-figures"]
    for k, v in BLOW.items():
        args += ["--set", f"{k}={v}"]
    r = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert not any("absl" in ln or "Traceback" in ln for ln in lines), r.stderr
    errors = [ln for ln in lines if ln.startswith("fts-mj run: error:")]
    assert len(errors) == 1 and "t = 0.0020 s" in errors[0] and "agent 2, joint 1" in errors[0]
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert metrics["complete"] is False and "agent 2" in metrics["error"]


def test_the_warning_handler_is_restored(paper):
    import mujoco

    before = mujoco.get_mju_user_warning()
    with pytest.raises(DivergenceError):
        fts_mj.simulate(paper.replace(BLOW))
    assert mujoco.get_mju_user_warning() is before
