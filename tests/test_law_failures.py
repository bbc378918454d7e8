"""A plug-in law's failures are failures of its run (issue 20, items 13, 14 and 19): a law that
calls sys.exit, raises, returns NaN or sets a NaN estimate mid-run stops its run with one line
naming the law, the agent and the time, and the trajectory up to that tick is kept, as for a
divergence; in a sweep or a comparison it is a failed record and the other runs are kept. What a
law is given is read-only: it cannot rewrite the saved trajectory."""
import csv
import json
from pathlib import Path

import numpy as np
import pytest

import fts_mj
from fts_mj.cli import main
from fts_mj.errors import LawError

# the misbehaving laws, shared with the attack harness (scripts/attacks/law.toml)
LAWS = Path(__file__).resolve().parent.parent / "scripts" / "attacks" / "laws.py"
T_FAIL = 0.1  # [s] when they misbehave (on agent 2), as laws.py says
SHORT = {"sim.t_final": 0.3, "schedule.clip_to_run": True}


@pytest.fixture(scope="module")
def laws():
    return LAWS


def failing(laws, name, **over):
    """The LawError of running law ``name``, with its partial result."""
    scenario = fts_mj.load_scenario(None, {**SHORT, "controller.law": f"{laws}:{name}", **over})
    with pytest.raises(LawError) as err:
        fts_mj.simulate(scenario)
    return err.value


@pytest.mark.parametrize("name, says", [("Exit0", "sys.exit(0)"), ("Exit3", "sys.exit(3)"),
                                        ("Raise", "RuntimeError: boom"), ("NaNTorque", "non-finite torque"),
                                        ("NaNVhat", ".vhat is not finite")])
def test_a_law_failing_mid_run_is_named_and_keeps_its_partial_trajectory(laws, name, says):
    exc = failing(laws, name)
    text = str(exc)
    assert says in text and "agent 2" in text and f"t = {T_FAIL:.4f} s" in text and name in text, text
    assert "\n" not in text
    partial = exc.result
    assert partial.complete is False and partial.metrics["complete"] is False and partial.metrics["error"] == text
    t = partial.trajectory.t
    assert abs(t[-1] - T_FAIL) < 1e-9 and len(t) > 50  # every logged row up to the failing tick
    x = partial.trajectory.x
    assert np.isfinite(x).all() and np.abs(x[-1]).max() > 0  # the state it failed in, not a zero row
    # the same trajectory as the sound law up to the tick before the failure
    sound = fts_mj.simulate(fts_mj.load_scenario(None, {**SHORT, "controller.law": f"{laws}:Base",
                                                        "sim.t_final": T_FAIL - 0.01}))
    n = len(sound.trajectory.t)
    np.testing.assert_array_equal(partial.trajectory.x[:n], sound.trajectory.x)


def test_a_compiled_law_that_raises_is_a_failed_run(laws):
    exc = failing(laws, "CompiledRaise", **{"controller.implementation": "compiled"})
    assert "a compiled law raised" in str(exc) and "compiled code" in str(exc) and "t = 0.0000 s" in str(exc)
    assert "\n" not in str(exc) and exc.result.complete is False


def test_what_a_law_is_given_is_read_only(laws):
    exc = failing(laws, "Write")
    assert "read-only" in str(exc) and "agent 1" in str(exc)
    assert not (exc.result.trajectory.x == 99.0).any()  # the log was not rewritten


@pytest.mark.parametrize("name, code", [("Exit0", 0), ("Exit3", 3)])
def test_run_of_a_law_calling_sys_exit_exits_2_with_one_line_and_keeps_the_partial_run(laws, tmp_path, capsys,
                                                                                       name, code):
    out = tmp_path / "r"
    rc = main(["run", "--out", str(out), "--no-video", "--no-figures", "--set", "sim.t_final=0.3",
               "--set", f"controller.law={laws}:{name}"])
    assert rc == 2
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if "error:" in ln]
    assert len(err) == 1 and f"sys.exit({code})" in err[0] and "agent 2" in err[0], err
    assert abs(np.load(out / "trajectory.npz")["t"][-1] - T_FAIL) < 1e-9
    assert json.loads((out / "metrics.json").read_text())["complete"] is False


def test_a_sweep_record_of_a_law_calling_sys_exit_is_a_failed_record(laws):
    from fts_mj.studies.sweep import run_one

    toml = fts_mj.load_scenario(None, {**SHORT, "controller.law": f"{laws}:Exit3"}).to_toml()
    rec = run_one(toml, 3.0)
    assert "sys.exit(3)" in rec["error"] and rec["metrics"]["complete"] is False
    assert rec["metrics"]["steps"] == round(T_FAIL / 1e-3)  # the partial run's metrics are kept
    json.dumps(rec, allow_nan=False)


def test_compare_keeps_the_paper_laws_rows_when_another_law_exits(laws, tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["compare", "--set", "sim.t_final=0.3", "--laws", f"paper,{laws}:Exit0", "--vary", "gains.k1=6,8",
                 "--workers", "1", "--no-plots", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "compare.csv").open()))
    paper = [r for r in rows if r["law"] == "paper"]
    exited = [r for r in rows if r["law"] != "paper"]
    assert len(paper) == 2 and all(r["complete"] == "True" and r["error"] == "" for r in paper), paper
    assert len(exited) == 2 and all("sys.exit(0)" in r["error"] for r in exited), exited


def test_a_result_of_a_law_without_an_estimate_prints_no_estimator_settling():
    """The PD example has no v̂: its Result says so instead of 'estimator never' (a failure to settle)."""
    import fts_mj

    r = fts_mj.simulate(fts_mj.load_scenario(overrides={
        "controller.law": str(Path(__file__).resolve().parent.parent / "examples" / "pd_consensus.py") + ":PDConsensus",
        "sim.t_final": 0.05, "controller.implementation": "reference"}))  # the Result's text, not the compiled path
    text = repr(r)
    assert "estimator none (the law has no v̂)" in text and "estimator never" not in text
