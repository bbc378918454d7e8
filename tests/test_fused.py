"""The fused loop (fts_mj.fused) gives bitwise the trajectory of the Python loop, for every
feature it covers; runs it does not cover fall back, saying why; Ctrl-C stops it cleanly."""
import os
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

import fts_mj
from fts_mj.errors import DivergenceError, ScenarioError
from fts_mj.fused import FusedLoopWarning, fallback_reason
from fts_mj.simulation import run, setup

ARRAYS = ("t", "x", "xd", "x0", "xd0", "vhat", "tau", "phi", "psi", "s", "communicating", "schedule_up", "delivered",
          "estimator_delivered", "delivered_s", "tau_command", "x_measured", "xd_measured")

SHORT = {"sim.t_final": 0.6, "schedule.clip_to_run": True, "schedule.rest_intervals": [[0.1, 0.25], [0.4, 0.5]]}
CASES = {
    "paper": {},
    "log_every": {"sim.log_every": 7},
    "ring16_random_GB": {"network.n_agents": 16, "network.topology": "random", "network.pins": "first 2",
                         "initial.x": "random", "initial.xd": "random",
                         "network.estimator_edges": [[i, i + 1] for i in range(1, 16)],
                         "network.estimator_pins": [1, 3]},
    "backward_phi_dot": {"controller.phi_dot": "backward", "controller.sig_delta": 1e-2},
    "three_joint_arm": {"model.arm": "arm3.xml", "initial.x": "random", "initial.xd": "random",
                        "leader.position": [0.0, 0.0, 0.0], "leader.velocity": [0.2, 0.3, 0.1]},
    "mixed_arms": {"model.arm": ["arm.xml", "arm_heavy.xml", "arm.xml", "arm_heavy.xml"], "model.spacing": 3.0,
                   "model.base_height": 1.6},
    "sine_leader": {"leader.kind": "sine", "leader.offset": [0.1, 0.2], "leader.amplitude": [0.5, 0.3],
                    "leader.frequency": [0.4, 0.7], "leader.phase": [0.0, 1.0]},
    "per_link_loss": {"links.schedule": "per_link", "schedule.rest_ratio": 0.4, "schedule.rest_intervals": [],
                      "schedule.rho": 0.02, "schedule.mu": 0.1,
                      "links.loss": "gilbert_elliott", "links.loss_rate": 0.2, "links.burst_length": 3.0},
    "bernoulli_loss": {"links.loss": "bernoulli", "links.loss_rate": 0.3},
    "link_rest_intervals": {"links.rest_intervals": {"2-1": [[0.05, 0.2]], "0-1": [[0.3, 0.45]]}},
    "zoh": {"control.period": 0.005},
    "torque_limit": {"actuator.torque_limit": 40.0},
    "zoh_limit_loss_log": {"control.period": 0.003, "actuator.torque_limit": [60.0, 20.0], "sim.log_every": 5,
                           "links.loss": "bernoulli", "links.loss_rate": 0.2},
    "bias_passive_damping": {"plant.compensate": "bias+passive", "plant.joint_damping": 0.3,
                             "plant.frictionloss": 0.2, "plant.payload": 0.5},
    "no_gravity": {"plant.gravity": "none"},
    "linear_law": {"controller.law": "linear"},
    "implicit": {"controller.discretization": "implicit"},
    "sensors_all": {"sensor.position_noise": 1e-4, "sensor.velocity_noise": 1e-3, "sensor.encoder_resolution": 1e-4,
                    "sensor.velocity": "difference", "sensor.velocity_cutoff": 50.0, "control.period": 0.002,
                    "sim.log_every": 3},
    "sensor_noise": {"sensor.position_noise": 1e-4},
    "printed_gravity": {"plant.gravity": "paper"},
    "printed_gravity_passive_zoh": {"plant.gravity": "paper", "plant.compensate": "bias+passive",
                                    "plant.joint_damping": 0.2, "control.period": 0.002},
    "nominal_payload": {"controller.model": "nominal", "plant.payload": 0.5},
    "nominal_passive_sensors": {"controller.model": "nominal", "plant.compensate": "bias+passive",
                                "plant.joint_damping": 0.3, "plant.mass_scale": 1.2,
                                "sensor.position_noise": 1e-4, "sensor.velocity": "difference"},
    "delay_hold_loss": {"links.delay": "uniform", "links.delay_min": 0.0, "links.delay_max": 0.01,
                        "links.stale": "hold", "links.loss": "bernoulli", "links.loss_rate": 0.3},
    "linear_zoh_loss": {"controller.law": "linear", "control.period": 0.002, "links.loss": "bernoulli",
                        "links.loss_rate": 0.3},  # a compiled plug-in law (its own stage), its own constants
    "mei_ren_ma_delay_hold": {"controller.law": "mei_ren_ma", "links.delay": "constant", "links.delay_min": 0.004,
                              "links.stale": "hold", "links.loss": "bernoulli", "links.loss_rate": 0.3},
}


def both(s, **kw):
    """(fused Run, Python-loop Run) of scenario ``s``."""
    a = run(setup(s), loop="fused", **kw)
    b = run(setup(s), loop="python", **kw)
    return a, b


def assert_same(a, b):
    assert a.loop == "fused" and b.loop == "python"
    for name in ARRAYS:
        u, v = getattr(a.trajectory, name, None), getattr(b.trajectory, name, None)
        assert (u is None) == (v is None), name
        if u is not None:
            assert u.shape == v.shape and np.array_equal(u, v), f"{name} differs"
    assert a.steps_done == b.steps_done
    assert a.max_abs_torque == b.max_abs_torque
    assert (a.error is None) == (b.error is None)
    if a.error is not None:
        assert str(a.error) == str(b.error)
    if b.constraint_peak is not None:
        assert np.array_equal(a.constraint_peak, b.constraint_peak)


@pytest.mark.parametrize("case", list(CASES))
def test_fused_loop_is_bitwise_the_python_loop(paper, case):
    """Every logged array, the steps, the torque peak and the constraint peak: bitwise equal."""
    s = paper.replace({**SHORT, **CASES[case]})
    a, b = both(s)
    assert a.complete
    assert_same(a, b)


def test_jaco_scene_with_limits_and_friction_is_bitwise(paper):
    """Six joints, armature, friction loss, joint limits, contacts (the constraint peak is tracked)."""
    s = fts_mj.load_scenario("jaco").replace({"sim.t_final": 0.3, "schedule.clip_to_run": True})
    a, b = both(s)
    assert a.constraint_peak.max() > 0
    assert_same(a, b)


@pytest.mark.parametrize("over", [{"gains.k1": 1e4, "sim.dt": 0.01},  # |tau| past sim.max_torque
                                  {"gains.a": 1e5, "sim.max_torque": 1e300, "sim.t_final": 1.0},  # MuJoCo's warning
                                  {"gains.k1": 1e4, "sim.dt": 0.01, "control.period": 0.02,
                                   "actuator.torque_limit": 1e9}])
def test_divergence_stops_both_loops_at_the_same_step(paper, over):
    a, b = both(paper.replace(over))
    assert isinstance(a.error, DivergenceError) and a.error.time == b.error.time
    assert a.error.quantity == b.error.quantity and a.error.agent == b.error.agent
    assert_same(a, b)


def test_fused_runs_are_identical_run_to_run(paper):
    s = paper.replace({**SHORT, **CASES["per_link_loss"]})
    a, b = run(setup(s)), run(setup(s))
    assert a.loop == b.loop == "fused"
    for name in ("x", "tau", "vhat", "delivered"):
        assert np.array_equal(getattr(a.trajectory, name), getattr(b.trajectory, name))


@pytest.mark.parametrize("case", ["sensors_all", "delay_hold_loss", "zoh_limit_loss_log", "mei_ren_ma_delay_hold"])
def test_a_run_in_short_chunks_is_bitwise_the_same(paper, case, monkeypatch):
    """A large team's compiled calls are shorter (fused.chunk_steps). Chunks of 7 steps, which
    split control ticks, the sensors' noise draws and the delays across calls, give every logged
    array, the steps and the peaks bitwise as chunks of 1000 do, and the same progress calls."""
    from fts_mj import fused

    s = paper.replace({**SHORT, **CASES[case]})
    seen = {1000: [], 7: []}
    a = run(setup(s), loop="fused", progress=lambda k, n: seen[1000].append(k))
    monkeypatch.setattr(fused, "CHUNK_ARM_STEPS", 7 * s.network.n_agents)
    assert fused.chunk_steps(s.network.n_agents) == 7
    b = run(setup(s), loop="fused", progress=lambda k, n: seen[7].append(k))
    for name in ARRAYS:
        u, v = getattr(a.trajectory, name, None), getattr(b.trajectory, name, None)
        assert (u is None) == (v is None), name
        if u is not None:
            assert np.array_equal(u, v), f"{name} differs"
    assert (a.steps_done, a.max_abs_torque) == (b.steps_done, b.max_abs_torque)
    assert seen[1000] == seen[7]


def test_a_divergence_in_a_short_chunk_stops_at_the_same_step(paper, monkeypatch):
    from fts_mj import fused

    s = paper.replace({"gains.k1": 1e4, "sim.dt": 0.01})
    a = run(setup(s), loop="fused")
    monkeypatch.setattr(fused, "CHUNK_ARM_STEPS", 3 * s.network.n_agents)
    b = run(setup(s), loop="fused")
    assert isinstance(a.error, DivergenceError) and str(a.error) == str(b.error) and a.steps_done == b.steps_done


def test_a_large_team_is_stepped_in_short_chunks():
    """Ctrl-C is seen between compiled calls: a call of 1024 arms is at most CHUNK_ARM_STEPS arm-steps."""
    from fts_mj.fused import CHUNK, CHUNK_ARM_STEPS, chunk_steps

    assert chunk_steps(4) == CHUNK
    assert chunk_steps(1024) * 1024 <= CHUNK_ARM_STEPS and chunk_steps(1024) >= 1
    assert chunk_steps(10 ** 9) == 1


def test_paper_run_takes_the_fused_loop_and_says_so(paper):
    r = fts_mj.simulate(paper.replace(SHORT))
    assert r.metrics["loop"] == "fused"


def test_progress_is_called_as_by_the_python_loop(paper):
    s = paper.replace({"sim.t_final": 2.5})
    calls = {"fused": [], "python": []}
    for loop, seen in calls.items():
        run(setup(s), loop=loop, progress=lambda k, n, seen=seen: seen.append((k, n)))
    assert calls["fused"] == calls["python"] == [(0, 2500), (1000, 2500), (2000, 2500), (2500, 2500)]


@pytest.mark.parametrize("over, why", [
    ({"controller.model": "paper"}, "controller.model"),
    ({"plant.gravity": "paper", "controller.model": "nominal"}, "controller.model"),
])
def test_uncovered_runs_fall_back_with_a_warning(paper, over, why):
    s = paper.replace({**SHORT, **over})
    with pytest.warns(FusedLoopWarning, match=why):
        r = run(setup(s))
    assert r.loop == "python" and why in r.loop_note
    with pytest.raises(ScenarioError, match=why):
        run(setup(s), loop="fused")


def test_an_analytic_plant_takes_the_python_loop_silently(paper):
    s = paper.replace({**SHORT, "plant.kind": "analytic"})
    with warnings.catch_warnings():
        warnings.simplefilter("error", FusedLoopWarning)
        r = run(setup(s))
    assert r.loop == "python" and "plant.kind" in r.loop_note


def test_a_python_law_takes_the_python_loop_silently(paper, tmp_path):
    """A law in the message form runs its own Python code on the law runtime, never the
    paper's kernel; a law in the array form (mei_ren_ma) takes the fused loop."""
    (tmp_path / "coast.py").write_text("from fts_mj.control.law import Law\n\nclass Coast(Law):\n"
                                       "    def send(self, exchange, state, inbox):\n        return None\n"
                                       "    def torque(self, state, inbox):\n        return state.h\n")
    s = paper.replace({**SHORT, "controller.law": f"{tmp_path / 'coast.py'}:Coast"})
    with warnings.catch_warnings():
        warnings.simplefilter("error", FusedLoopWarning)
        r = run(setup(s))
        assert run(setup(paper.replace({**SHORT, "controller.law": "mei_ren_ma"}))).loop == "fused"
    assert r.loop == "python" and "message form" in r.loop_note
    with pytest.raises(ScenarioError, match="controller.law"):
        run(setup(s), loop="fused")


def test_the_reference_implementation_falls_back_silently(paper):
    s = paper.replace({**SHORT, "controller.implementation": "reference"})
    st = setup(s)
    assert "reference" in fallback_reason(st, model=None)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FusedLoopWarning)
        r = run(st)
    assert r.loop == "python"


def test_ctrl_c_stops_a_long_fused_run_and_keeps_the_old_outputs(tmp_path):
    """SIGINT while the fused loop runs (a 10 min run of 64 arms): the process exits 130 with one
    line, well before the run could have finished, and the folder's previous run is untouched."""
    out = tmp_path / "run"
    team = ["--no-video", "--no-figures", "--set", "network.n_agents=64", "--set", "initial.x=random",
            "--set", "initial.xd=random", "--set", "sim.log_every=1000", "--set", "schedule.rest_intervals=[]"]
    # the same team for 2 s first: its chunk is compiled and cached, so that the signal below
    # reaches the loop, not numba's compile (which a loaded machine stretches past any wait)
    first = subprocess.run([sys.executable, "-m", "fts_mj", "run", "--out", str(out), *team, "--set", "sim.t_final=2"],
                           capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    p = subprocess.Popen([sys.executable, "-m", "fts_mj", "run", "--out", str(out), "--force", *team,
                          "--set", "sim.t_final=600"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    time.sleep(8.0)  # imports, set-up, the cached chunk loaded: the loop is running
    assert p.poll() is None, p.stderr.read()
    os.kill(p.pid, signal.SIGINT)
    err = p.communicate(timeout=60)[1]
    assert p.returncode == 130, err
    assert err.strip().splitlines()[-1] == "fts-mj run: interrupted"
    after = {q.name: q.read_bytes() for q in out.iterdir() if q.is_file()}
    assert {k: v for k, v in after.items() if not k.startswith(".")} == \
        {k: v for k, v in before.items() if not k.startswith(".")}


def test_schedule_tabulated_per_step_is_the_schedule():
    """Schedule.communicating_at (the fused loop's per-step table) answers as communicating(t)
    does, at the loop's times and on both sides of every interval end."""
    from fts_mj.network.schedule import Schedule

    rng = np.random.default_rng(0)
    for _ in range(100):
        pts = np.sort(rng.uniform(0, 10, 2 * rng.integers(0, 6)))
        s = Schedule(tuple((pts[i], pts[i + 1]) for i in range(0, len(pts), 2)), 10.0)
        t = np.concatenate([np.arange(10000) * 1e-3, pts, np.nextafter(pts, 0), np.nextafter(pts, 20)])
        assert np.array_equal(s.communicating_at(t), np.array([s.communicating(v) for v in t]))
