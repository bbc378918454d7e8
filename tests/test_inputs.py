"""Rules 4 and 7 of issue 10: bad inputs give one line on stderr and exit 2, no traceback, and
the line says the right thing."""
import os
import subprocess
import sys

import numpy as np
import pytest

from fts_mj.cli import main
from fts_mj.errors import GraphError, ScenarioError
from conftest import blank_trajectory
from fts_mj.trajectory import Trajectory


def _fails(capsys, argv, *words):
    """Run the CLI; it must exit 2 with one line on stderr holding every word."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)
    return err


# -- rule 4 ---------------------------------------------------------------------------------------

def test_config_that_is_not_utf8(tmp_path, capsys):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes("[gains]\n# gain réglé\nk1 = 9.0\n".encode("latin-1"))
    _fails(capsys, ["run", "--config", str(bad), "--out", str(tmp_path / "r")], "is not UTF-8", "latin1.toml")


@pytest.fixture
def run_dir(tmp_path, paper):
    d = tmp_path / "run"
    d.mkdir()
    (d / "scenario.toml").write_text(paper.to_toml())
    return d


def _video_from(capsys, run_dir, *words):
    return _fails(capsys, ["video", "--from", str(run_dir), "--out", str(run_dir.parent / "v.mp4")], *words)


def test_corrupt_trajectory_given_to_from(run_dir, capsys):
    (run_dir / "trajectory.npz").write_bytes(b"PK\x03\x04 not really a zip archive" * 10)
    _video_from(capsys, run_dir, "trajectory.npz", "corrupt or truncated")


def test_truncated_trajectory_given_to_from(run_dir, capsys):
    blank_trajectory(50, 4).save(run_dir / "full.npz")
    data = (run_dir / "full.npz").read_bytes()
    (run_dir / "trajectory.npz").write_bytes(data[: len(data) // 2])
    _video_from(capsys, run_dir, "trajectory.npz", "corrupt or truncated")


def test_incomplete_trajectory_given_to_from(run_dir, capsys):
    np.savez(run_dir / "trajectory.npz", t=np.zeros(5), x=np.zeros((5, 4, 2)))
    _video_from(capsys, run_dir, "incomplete", "lacks xd")


def test_inconsistent_trajectory_given_to_from(run_dir, capsys):
    arrays = blank_trajectory(5, 4).arrays()
    arrays["tau"] = np.zeros((4, 4, 2))
    np.savez(run_dir / "trajectory.npz", **arrays)
    _video_from(capsys, run_dir, "inconsistent arrays", "tau (4, 4, 2)")


def test_one_row_trajectory_gets_a_clear_message_from_video(run_dir, capsys):
    blank_trajectory(1, 4).save(run_dir / "trajectory.npz")
    _video_from(capsys, run_dir, "1 logged row", "at least two", "snapshot")


def test_dynamics_negative_seed(tmp_path, capsys):
    _fails(capsys, ["dynamics", "--seed", "-1", "--out", str(tmp_path / "d")], "--seed", "-1")


def test_bench_zero_repeats(capsys):
    _fails(capsys, ["bench", "--repeats", "0"], "--repeats", "at least 1")


def test_mujoco_gl_is_normalised_and_passed_on():
    from fts_mj.media.glbackend import choose

    env = {"MUJOCO_GL": " EGL "}
    assert choose(env, find_library=lambda name: "/lib/lib" + name) == "egl" and env["MUJOCO_GL"] == "egl"
    env = {"MUJOCO_GL": "OSMesa"}
    assert choose(env, find_library=lambda name: "/lib/lib" + name) == "osmesa" and env["MUJOCO_GL"] == "osmesa"
    env = {"MUJOCO_GL": " Disable "}
    assert choose(env, find_library=lambda name: None) == "disable"


def test_mujoco_gl_with_case_and_spaces_imports_mujoco():
    """In a fresh process, as a user's shell would set it: mujoco imports and sees the normalised value."""
    env = {**os.environ, "MUJOCO_GL": " EGL "}
    code = "import os, fts_mj, mujoco; print(os.environ['MUJOCO_GL'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr
    assert out.stdout.strip() in ("egl", "disable")  # disable: libEGL is not installed here


def test_video_fps_above_the_bound(tmp_path, capsys):
    _fails(capsys, ["video", "--fps", "1e9", "--out", str(tmp_path / "v.mp4")], "1000000000.0", "largest allowed, 240")


def test_video_with_too_many_frames(tmp_path, capsys):
    _fails(capsys, ["video", "--fps", "240", "--speed", "1e-4", "--out", str(tmp_path / "v.mp4")],
           "would have 3.6e+07 frames (15 s at speed 0.0001, 240 fps)", "1000000 allowed")


def test_vary_of_1e8_points(tmp_path, capsys):
    _fails(capsys, ["sweep", "--vary", "gains.k1=1:2:100000000", "--out", str(tmp_path / "s")],
           "100000000 values", "at most 100000 runs")


def test_sweep_plan_too_large(tmp_path, capsys):
    _fails(capsys, ["sweep", "--vary", "gains.k1=1:2:1000", "--vary", "gains.k2=1:2:200", "--seeds", "2",
                    "--out", str(tmp_path / "s")], "400000 runs", "1000 x 200 values x 2 seeds")


# -- rule 7 ---------------------------------------------------------------------------------------

def test_empty_estimator_pins_names_that_key(paper):
    with pytest.raises(GraphError, match="network.estimator_pins is empty"):
        paper.replace({"network.estimator_pins": []})


def test_edge_triple_says_an_edge_is_a_pair(paper):
    with pytest.raises(ScenarioError, match=r"an edge is a pair \[i, j\] of followers, got 3 numbers"):
        paper.replace({"network.topology": "custom", "network.edges": [[1, 2, 3]]})


@pytest.mark.parametrize("key, edges, words", [
    ("network.edges", [[1, 2], [2, 3], [3, 4], [2, 1]], r"network.edges lists the edge \[1, 2\] twice \(as \[1, 2\] and \[2, 1\]"),
    ("network.estimator_edges", [[1, 2], [2, 3], [3, 4], [3, 4]], r"network.estimator_edges lists the edge \[3, 4\] twice"),
])
def test_duplicate_edges_are_refused_like_duplicate_pins(paper, key, edges, words):
    with pytest.raises(GraphError, match="network.pins lists a follower twice"):
        paper.replace({"network.pins": [1, 1]})
    with pytest.raises(GraphError, match=words):
        paper.replace({key: edges} if key == "network.estimator_edges" else {"network.topology": "custom", key: edges})


def test_vary_empty_values_names_the_syntax(tmp_path, capsys):
    _fails(capsys, ["sweep", "--vary", "gains.k1=,", "--out", str(tmp_path / "s")],
           "value 1 is empty", "KEY=v1,v2,...", "leader.velocity=[0.2,0.3],[0.4,0.6]")


def test_vary_list_values_are_supported_or_told_the_syntax(tmp_path, capsys):
    from fts_mj.studies.sweep import parse_vary

    assert parse_vary("leader.velocity=[0.2,0.3],[0.4,0.6]").values == ([0.2, 0.3], [0.4, 0.6])
    _fails(capsys, ["sweep", "--vary", "leader.velocity=0.2,0.3", "--out", str(tmp_path / "s")],
           "must be a list of numbers", "leader.velocity=[0.2,0.3],[0.4,0.6]")


def test_vary_list_values_run(tmp_path, paper):
    from fts_mj.studies.sweep import parse_vary, plan

    specs = plan(paper.replace({"sim.t_final": 1.0}), [parse_vary("leader.velocity=[0.2,0.3],[0.4,0.6]")])
    assert [s.values for s in specs] == [([0.2, 0.3],), ([0.4, 0.6],)]
    assert paper.replace({"sim.t_final": 1.0, "leader.velocity": [0.4, 0.6]}).to_toml() == specs[1].toml


def test_export_model_out_folder(tmp_path, capsys):
    _fails(capsys, ["export-model", "--out", str(tmp_path)], "is a folder", "scene.xml")


def test_interval_ends_are_printed_at_full_precision(paper, capsys):
    # with :g both ends read "1": "[1, 2] overlaps ... ending at 1"
    _fails(capsys, ["run", "--set", "schedule.rest_intervals=[[0.5, 1.0000001], [1.00000005, 2.0]]",
                    "--out", "unused"], "[1.00000005, 2.0] overlaps", "ending at 1.0000001")


def test_a_log_that_would_not_fit_is_refused_before_simulating(tmp_path, capsys, paper, monkeypatch):
    """1e9 steps of 4 arms need ~450 GiB of log: refused at setup with the log_every that fits
    (with the per-step tables, 18 GiB: 100 GiB of memory assumed), and --force leaves the old
    run intact."""
    import fts_mj.simulation

    monkeypatch.setattr(fts_mj.simulation, "available_memory", lambda: 100 * 2**30)
    out = tmp_path / "r"
    assert main(["run", "--set", "sim.t_final=0.2", "--out", str(out), "--no-video", "--no-figures"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    capsys.readouterr()
    err = _fails(capsys, ["run", "--force", "--set", "sim.t_final=1e6", "--out", str(out), "--no-video"],
                 "GiB", "--set sim.log_every=")
    every = int(err.split("sim.log_every=")[1].split()[0])
    from fts_mj.simulation import available_memory, log_bytes, table_bytes

    fits = paper.replace({"sim.t_final": 1e6, "sim.log_every": every})
    assert log_bytes(fits, n_links=16) + table_bytes(fits, n_links=16) <= 0.8 * available_memory()  # it does fit
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before


def test_a_huge_log_every_logs_the_first_and_last_steps_as_floats(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", "--set", "sim.t_final=0.2", "--set", "sim.log_every=100000000000000000000",
                 "--out", str(out), "--no-video", "--no-figures"]) == 0
    traj = Trajectory.load(out / "trajectory.npz")
    assert traj.t.dtype == np.float64 and traj.t.tolist() == [0.0, 0.199]
