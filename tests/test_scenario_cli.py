import json

import numpy as np
import pytest

import fts_mj
from fts_mj.cli import main
from fts_mj.errors import ScenarioError


def test_paper_defaults(paper):
    assert paper.gains.k1 == 8 and paper.gains.alpha == 0.3 and paper.leader.velocity == (0.2, 0.3)
    assert paper.initial.x[1] == (2.5, 2.26) and paper.sim.dt == 1e-3 and paper.sim.t_final == 15


def test_unknown_key_suggests(paper):
    with pytest.raises(ScenarioError, match=r"did you mean 'gains.k1'"):
        paper.replace({"gains.kk1": 3})


def test_unknown_key_in_file(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("[gains]\nalhpa = 0.4\n")
    with pytest.raises(ScenarioError, match="alpha"):
        fts_mj.load_scenario(p)


def test_round_trip_through_toml(tmp_path, paper):
    s = paper.replace({"gains.k1": 10.0, "sim.dt": 5e-4})
    p = tmp_path / "s.toml"
    p.write_text(s.to_toml())
    assert fts_mj.load_scenario(p) == s


def test_cli_run_writes_every_output(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["run", "--out", str(out), "--no-video", "--set", "sim.t_final=1.0", "--set", "schedule.rest_intervals=[[0.5, 0.8]]",
               "--set", "gains.k1=10", "--set", "sim.dt=5e-4"])
    assert rc == 0
    for name in ["metrics.json", "trajectory.npz", "scenario.toml", "fig3_estimator.png",
                 "fig4_position.png", "fig5_velocity.png"]:
        assert (out / name).stat().st_size > 0, name
    m = json.loads((out / "metrics.json").read_text())
    keys = ["n_agents", "dt", "t_final", "steps", "wall_time_s", "steps_per_second", "lambda_min_H",
            "rest_ratios", "rest_ratio_max", "rho", "mu", "epsilon_tolerable", "tolerance_position",
            "tolerance_velocity", "tolerance_estimator", "settling_time_position", "settling_time_velocity",
            "settling_time_estimator", "final_position_error", "final_velocity_error",
            "final_estimator_error", "max_abs_torque"]
    assert not set(keys) - set(m)
    assert m["steps"] == 2000 and m["dt"] == 5e-4
    with np.load(out / "trajectory.npz") as z:
        assert z["x"].shape == (2000, 4, 2) and z["x0"].shape == (2000, 2) and z["communicating"].dtype == bool
        assert set(["t", "x", "xd", "x0", "xd0", "vhat", "tau", "communicating"]) <= set(z.files)
    assert "gains" in (out / "scenario.toml").read_text() and "k1 = 10.0" in (out / "scenario.toml").read_text()
    assert "settling" in capsys.readouterr().out


def test_cli_error_is_one_line(capsys):
    rc = main(["run", "--set", "gains.alpha=1.5"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "gains.alpha" in err and "(0, 1)" in err


def test_export_model(tmp_path):
    import mujoco

    out = tmp_path / "scene.xml"
    assert main(["export-model", "--out", str(out)]) == 0
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.nu == 8 and m.nv == 8
