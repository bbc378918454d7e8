"""fts_mj.envs: the PettingZoo environment and the Gymnasium wrapper, on the paper's scenario
and on a lossy Jaco scenario (short horizons: a few dozen ticks each)."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("pettingzoo")
pytest.importorskip("gymnasium")

import gymnasium  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402
from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402

import fts_mj  # noqa: E402
from fts_mj.envs import ENV_ID, LawPolicy, SingleArmEnv, SyncParallelEnv  # noqa: E402
from fts_mj.errors import ScenarioError  # noqa: E402
from fts_mj.simulation import run, setup  # noqa: E402

PAPER = fts_mj.load_scenario().replace({"sim.t_final": 0.05})
# the Jaco's six joints, every link losing 30 % of its messages, the last one held (its age
# observed), the motors limited: the action Box is the torque limit
JACO = fts_mj.load_scenario("jaco").replace({"sim.t_final": 0.02, "links.loss": "bernoulli", "links.loss_rate": 0.3,
                                             "links.stale": "hold", "actuator.torque_limit": 30.0})
CASES = pytest.mark.parametrize("scenario", [PAPER, JACO], ids=["paper", "jaco-lossy"])


@CASES
def test_pettingzoo_api_and_seed(scenario):
    parallel_api_test(SyncParallelEnv(scenario), num_cycles=60)
    parallel_seed_test(lambda: SyncParallelEnv(scenario), num_cycles=60)


@CASES
def test_gymnasium_check_env(scenario):
    check_env(SingleArmEnv(scenario, arm=2), skip_render_check=True)


def test_registered_and_default_is_the_paper():
    env = gymnasium.make(ENV_ID, scenario=PAPER)
    obs, _ = env.reset(seed=0)
    assert obs["state"].shape == (2, 2) and env.action_space.shape == (2,)
    assert env.unwrapped.scenario.network.n_agents == 4
    assert SyncParallelEnv().possible_agents == ["arm_1", "arm_2", "arm_3", "arm_4"]
    from fts_mj.scenario import scenario_file

    assert SyncParallelEnv(scenario_file("jaco")).action_space("arm_1").shape == (6,)  # a TOML path
    # without importing fts_mj.envs first: gymnasium's "module:id" form imports it
    code = ("import gymnasium; e = gymnasium.make('fts_mj.envs:fts_mj/SingleArm-v0'); "
            "print(e.reset(seed=0)[0]['state'].shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "(2, 2)", out.stderr[-2000:]


@pytest.mark.parametrize("scenario", [
    fts_mj.load_scenario().replace({"sim.t_final": 1.0}),  # through the rest [0.5, 2.0] s
    # delayed, lossy and held data: the law's two exchanges read the channel's slots
    fts_mj.load_scenario().replace({"sim.t_final": 0.3, "links.loss": "bernoulli", "links.loss_rate": 0.4,
                                    "links.delay": "uniform", "links.delay_min": 0.002, "links.delay_max": 0.006,
                                    "links.stale": "hold", "sim.seed": 3}),
    JACO,
], ids=["paper", "paper-delay-loss-hold", "jaco-lossy"])
def test_the_paper_law_as_a_policy_is_the_run(scenario):
    """The paper's law driven through the environment (LawPolicy) gives `fts-mj run`'s trajectory."""
    env = SyncParallelEnv(scenario)
    obs, _ = env.reset()
    policy = LawPolicy(env)
    ticks = 0
    while env.agents:
        obs, *_ = env.step(policy(obs))
        ticks += 1
    ref = run(setup(scenario)).trajectory
    got = env.trajectory()
    assert ticks == round(scenario.sim.t_final / scenario.sim.dt)
    assert len(got.t) == len(ref.t)
    for name in ("x", "xd", "tau", "vhat", "phi", "psi", "s"):
        np.testing.assert_allclose(getattr(got, name), getattr(ref, name), rtol=0, atol=1e-12, err_msg=name)
    np.testing.assert_array_equal(got.delivered, ref.delivered)


def test_observation_is_what_the_channel_delivered():
    """A slot shows the sender's measured state at the send tick of the data in use, its age is
    the delay, and nothing where the gate withholds (the paper's rest from 0.5 s)."""
    sc = fts_mj.load_scenario().replace({"sim.t_final": 0.7, "links.delay": "uniform", "links.delay_min": 0.002,
                                         "links.delay_max": 0.005, "links.stale": "hold", "sim.seed": 1})
    env = SyncParallelEnv(sc)
    obs, _ = env.reset()
    policy = LawPolicy(env)
    seen = []
    while env.agents:
        seen.append((env.core.k, obs))
        obs, *_ = env.step(policy(obs))
    traj = env.trajectory()
    edges = env.core.slot_edge
    send = env.core.send
    checked = 0
    for k, o in seen:
        for i in range(4):
            a = o[f"arm_{i + 1}"]
            for s_, e in enumerate(edges[i]):
                if e < 0 or not a["in_use"][s_]:
                    assert not a["payload"][s_].any() and a["age"][s_] == 0.0
                    continue
                sent = k - int(round(a["age"][s_] / sc.sim.dt))
                j = send[e]
                want = traj.x0[sent] if j == 0 else traj.x[sent, j - 1]
                np.testing.assert_array_equal(a["payload"][s_, 0], want)
                checked += 1
        if 0.5 + 0.006 <= k * sc.sim.dt < 0.7:  # in the rest: nothing new, every link holds data sent before 0.5 s
            for i in range(4):
                a, real = o[f"arm_{i + 1}"], edges[i] >= 0
                assert a["fresh"].sum() == 0 and (a["in_use"][real] == 1).all()
                assert (a["age"][real] >= k * sc.sim.dt - 0.5 - 1e-12).all()
    assert checked > 1000
    ages = np.concatenate([o[f"arm_{i + 1}"]["age"] for _, o in seen for i in range(4)])
    assert ages.max() >= 0.002 and np.isin(np.round(ages[ages > 0] / sc.sim.dt), np.arange(2, 700)).all()


def test_rest_withholds_everything():
    sc = fts_mj.load_scenario().replace({"sim.t_final": 0.6})
    env = SyncParallelEnv(sc)
    obs, _ = env.reset()
    zero = {a: np.zeros(2) for a in env.possible_agents}
    assert obs["arm_1"]["in_use"][0] == 1  # the leader pinned to follower 1, communicating at t = 0
    while env.core.k * sc.sim.dt < 0.55:
        obs, *_ = env.step(zero)
    for a in env.agents:
        assert not obs[a]["in_use"].any() and not obs[a]["payload"].any()


def test_seed_fixes_every_stream():
    """Same seed and actions: bitwise the same observations; another seed: other losses."""
    sc = JACO

    def episode(seed):
        env = SyncParallelEnv(sc)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        rng = np.random.default_rng(0)
        while env.agents:
            obs, *_ = env.step({a: rng.uniform(-5, 5, 6) for a in env.agents})
            out.append(obs)
        return out, env.trajectory().delivered

    a, da = episode(7)
    b, db = episode(7)
    c, dc = episode(8)
    for oa, ob in zip(a, b):
        for agent in oa:
            for key in oa[agent]:
                assert oa[agent][key].tobytes() == ob[agent][key].tobytes()
    assert (da == db).all() and not (da == dc).all()


def test_rewards_bounds_truncation_termination():
    env = SyncParallelEnv(PAPER)
    obs, _ = env.reset()
    bound = env.action_space("arm_1").high
    np.testing.assert_array_equal(bound, [PAPER.sim.max_torque] * 2)
    assert (SyncParallelEnv(JACO).action_space("arm_3").high == 30.0).all()
    obs, rew, term, trunc, info = env.step({a: np.zeros(2) for a in env.agents})
    x, x0 = env.core.st.plant.state()[0], env.core.lead.x0
    for i, a in enumerate(env.possible_agents):  # minus the tracking error at the tick the step ends on
        assert rew[a] == pytest.approx(-np.linalg.norm(x[i] - x0), rel=1e-15)
    steps = 1
    while env.agents:
        obs, rew, term, trunc, info = env.step({a: np.zeros(2) for a in env.agents})
        steps += 1
    assert steps == 50 and all(trunc.values()) and not any(term.values())
    with pytest.raises(ScenarioError, match="reset"):
        env.step({a: np.zeros(2) for a in env.possible_agents})
    env.reset()
    with pytest.raises(ScenarioError, match=r"arm_2': \(3,\).*\(2,\) \[N m\]"):
        env.step({a: np.zeros(3 if a == "arm_2" else 2) for a in env.possible_agents})
    with pytest.raises(ScenarioError, match="no action for arm_4"):
        env.step({a: np.zeros(2) for a in env.possible_agents[:3]})
    env.reset()
    bad = {a: np.zeros(2) for a in env.agents}
    bad["arm_3"] = np.array([0.0, 2e6])  # above sim.max_torque: the run diverges, every agent terminates
    obs, rew, term, trunc, info = env.step(bad)
    assert all(term.values()) and not any(trunc.values()) and env.agents == []
    assert "agent 3, joint 2" in info["arm_1"]["error"]


def test_custom_reward_and_single_arm_law():
    env = SyncParallelEnv(PAPER, reward=lambda x, xd, x0, xd0, tau: -np.abs(tau).sum(axis=1))
    env.reset()
    _, rew, *_ = env.step({a: np.full(2, i + 1.0) for i, a in enumerate(env.agents)})
    assert rew == {"arm_1": -2.0, "arm_2": -4.0, "arm_3": -6.0, "arm_4": -8.0}
    # the learning arm given the torque a second copy of the law computes for it: the paper's run
    single = SingleArmEnv(PAPER, arm=3)
    single.reset()
    mirror = LawPolicy(single.core)
    term = trunc = False
    while not (term or trunc):
        obs, r, term, trunc, _ = single.step(mirror.torques()[2])
    np.testing.assert_allclose(single.trajectory().x, run(setup(PAPER)).trajectory.x, rtol=0, atol=1e-12)
    with pytest.raises(ScenarioError, match="1..4"):
        SingleArmEnv(PAPER, arm=5)
    linear = SingleArmEnv(PAPER, law="linear")  # the others run the linear consensus law
    linear.reset()
    linear.step(np.zeros(2))
    assert linear.scenario.controller.law == "linear" and linear.policy.control is not None
    env.reset()
    env.step({a: np.zeros(2) for a in env.agents})
    assert env.trajectory().vhat is None and env.trajectory().x.shape == (1, 4, 2)  # no law ran: no v̂


def test_render_rgb_array():
    from fts_mj.media import glbackend

    if glbackend.problem:
        pytest.skip("no off-screen OpenGL library: rendering needs one")
    env = SyncParallelEnv(PAPER, render_mode="rgb_array", width=64, height=48)
    env.reset()
    env.step({a: np.zeros(2) for a in env.agents})
    frame = env.render()
    env.close()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 0
    single = SingleArmEnv(PAPER, render_mode="rgb_array", width=64, height=48)
    single.reset()
    single.step(np.zeros(2))
    other = single.render()
    assert other.shape == frame.shape and other.std() > 0
    single.close()


def test_bench_envs_reports_the_split():
    """`fts-mj bench --envs`'s figures exist and add up (their size is the benchmark's business)."""
    from fts_mj.studies.bench import env_benchmark

    b = env_benchmark(repeats=1, ticks=20)
    u = b["us_per_env_step"]
    assert b["n_agents"] == 4 and b["env_steps_per_s"] == pytest.approx(1e6 / u["env"])
    assert u["env"] == pytest.approx(u["physics"] + u["stages_outside_physics"] + u["pettingzoo_dicts"])
    assert b["share_outside_physics"] == pytest.approx(1 - u["physics"] / u["env"])
    assert b["env_over_native"] == pytest.approx(u["env"] / u["native"]) and u["native"] > 0
    assert b["load_average"] >= 0 and b["cpus"] >= 1


def _episode(scenario, seed, python_stages, monkeypatch):
    """Every step's (observations, rewards, terminations, truncations, infos) and the log of an
    episode with seeded random torques, on the compiled step or on the Python stages."""
    from fts_mj.envs.core import SyncCore

    with monkeypatch.context() as m:
        if python_stages:  # the stages driven one Python call at a time, as before the compiled step
            m.setattr(SyncCore, "_compiled_bundle", lambda self: None)
        env = SyncParallelEnv(scenario)
        obs, _ = env.reset(seed=seed)
        assert (env.core._fast is None) == python_stages
        bound = np.minimum(env.action_space("arm_1").high, 60.0) * 1.2  # beyond a torque limit: clipped
        rng = np.random.default_rng(seed)
        out = [obs]
        while env.agents:
            out.append(env.step({a: rng.uniform(-1, 1, bound.shape) * bound for a in env.agents}))
        traj = env.trajectory()
        env.close()
    return out, traj


@pytest.mark.parametrize("over", [
    # four physics steps per tick (the command held between ticks), noisy differenced sensors
    # with a filter, a log row every third step, a torque limit that clips
    {"sim.t_final": 0.2, "control.period": 0.004, "sensor.position_noise": 1e-3, "sensor.velocity_noise": 1e-2,
     "sensor.velocity": "difference", "sensor.velocity_cutoff": 50.0, "sim.log_every": 3,
     "actuator.torque_limit": 40.0},
    # lossy, delayed, held data with noisy sensors, through the start of the rest
    {"sim.t_final": 0.6, "links.loss": "bernoulli", "links.loss_rate": 0.3, "links.delay": "uniform",
     "links.delay_min": 0.002, "links.delay_max": 0.006, "links.stale": "hold", "sensor.position_noise": 1e-3},
], ids=["held-sensed-clipped", "delay-loss-hold"])
def test_the_compiled_step_is_the_python_stages(over, monkeypatch):
    """fts_mj.envs.advance gives, bitwise, what the stages driven from Python give: every
    observation, reward, end flag and info, and the episode's log."""
    sc = fts_mj.load_scenario().replace(over)
    fast, ft = _episode(sc, 5, False, monkeypatch)
    slow, st = _episode(sc, 5, True, monkeypatch)
    assert len(fast) == len(slow) == round(sc.sim.t_final / (sc.control.period or sc.sim.dt)) + 1
    for a, b in zip(fast, slow):
        oa, ob = (a, b) if isinstance(a, dict) else (a[0], b[0])
        for agent in ob:
            for key in ob[agent]:
                assert oa[agent][key].dtype == ob[agent][key].dtype
                assert oa[agent][key].tobytes() == ob[agent][key].tobytes(), (agent, key)
        if not isinstance(a, dict):
            assert a[1:] == b[1:]  # rewards (floats compared exactly), terminations, truncations, infos
    for name in ("x", "xd", "tau", "x0"):
        assert getattr(ft, name).tobytes() == getattr(st, name).tobytes(), name
    assert (ft.delivered == st.delivered).all()


def test_a_mujoco_warning_ends_the_episode_on_both_paths(monkeypatch, capfd):
    """A torque MuJoCo refuses (above 1e10 N m, sim.max_torque raised out of the way) terminates
    every agent at that tick with run()'s one-line reason, on the compiled step as on the Python
    stages, without MuJoCo's own log lines; closing the env gives the warning handler back."""
    import mujoco

    from fts_mj.envs.core import SyncCore

    import gc

    from fts_mj.envs.core import _ROUTER, SyncCore

    gc.collect()
    for core in list(_ROUTER.users):  # the earlier tests' environments, reset and never closed
        core.close()
    _ROUTER.uninstall()  # and those collected unclosed, which left the router installed: the baseline
    assert mujoco.get_mju_user_warning() is not _ROUTER
    sc = PAPER.replace({"sim.max_torque": 1e300})
    before = mujoco.get_mju_user_warning()
    ends = []
    for python_stages in (False, True):
        with monkeypatch.context() as m:
            if python_stages:
                m.setattr(SyncCore, "_compiled_bundle", lambda self: None)
            env = SyncParallelEnv(sc)
            env.reset()
            zero = {a: np.zeros(2) for a in env.agents}
            for _ in range(3):
                env.step(zero)
            bad = dict(zero, arm_2=np.array([1e11, 0.0]))
            obs, rew, term, trunc, info = env.step(bad)
            ends.append((env.core.k, info["arm_1"]["error"], obs["arm_2"]["state"].tobytes()))
            assert all(term.values()) and not any(trunc.values()) and env.agents == []
            env.close()
        assert mujoco.get_mju_user_warning() is before
    assert ends[0] == ends[1]
    first, second = SyncParallelEnv(PAPER), SyncParallelEnv(PAPER)  # two live envs: one closing keeps the other's
    first.reset(), second.reset()
    first.close()
    assert mujoco.get_mju_user_warning() is not before
    second.close()
    assert mujoco.get_mju_user_warning() is before
    assert ends[0][0] == 3 and "agent 2, joint 1" in ends[0][1] and "CTRL" in ends[0][1]
    err = capfd.readouterr().err
    assert "CTRL" not in err and "absl" not in err


def test_a_kept_observation_is_not_overwritten():
    """Each step's observations are arrays of their own: one kept by the caller (a replay
    buffer) does not change when the env steps on."""
    env = SyncParallelEnv(PAPER)
    obs, _ = env.reset()
    kept = {key: v.copy() for key, v in obs["arm_3"].items()}
    later, *_ = env.step({a: np.full(2, 50.0) for a in env.agents})
    for key, v in kept.items():
        np.testing.assert_array_equal(obs["arm_3"][key], v)
    assert not np.array_equal(later["arm_3"]["state"], kept["state"])
