"""The compiled and numpy fast paths equal the per-agent reference; N arms scale."""
import mujoco
import numpy as np
import pytest

import fts_mj
from fts_mj.control.reference import FollowerAgent, leader_s_message, leader_state_message
from fts_mj.control.batch import BatchFollowers
from fts_mj.network.gate import Message
from fts_mj.network.graph import build_graph
from fts_mj.control.compiled import CompiledFollowers
from fts_mj.control.params import Law


def reference_torques(law, graph, vhat, x, xd, M, h, x0, xd0, up):
    """Per-agent reference for one tick, with links delivered where ``up[(recv, send)]``."""
    agents = []
    for i in range(1, graph.n + 1):
        w = {j: graph.weight(i, j) for j in [0, *graph.neighbours(i)] if graph.weight(i, j) > 0}
        agents.append(FollowerAgent(i, law, weights=w, estimator_weights=w, vhat0=vhat[i - 1]))
    box = {a.id: [] for a in agents}
    for a in agents:
        for j in sorted(a.contacts):
            if up[(a.id, j)]:
                box[a.id].append(leader_state_message(a.id, 0.0, x0, xd0) if j == 0
                                 else agents[j - 1].state_message(a.id, 0.0, x[j - 1], xd[j - 1]))
    for a in agents:
        a.virtual_error(x[a.id - 1], xd[a.id - 1], box[a.id])
    sbox = {a.id: [leader_s_message(a.id, 0.0) if j == 0 else agents[j - 1].s_message(a.id, 0.0)
                   for j in sorted(a.weights) if up[(a.id, j)]] for a in agents}
    tau = np.array([a.torque(xd[a.id - 1], M[a.id - 1], h[a.id - 1], sbox[a.id]) for a in agents])
    return tau, np.array([a.vhat for a in agents])


@pytest.mark.parametrize("topology, n", [("ring", 4), ("random", 9), ("grid", 12), ("star", 5), ("complete", 6)])
@pytest.mark.parametrize("variant", [{}, {"controller.sig_delta": 1e-2, "controller.estimator_sig_delta": 1e-3}])
def test_fast_paths_equal_reference_on_random_states(paper, topology, n, variant):
    rng = np.random.default_rng(n)
    s = paper.replace({"network.n_agents": n, "network.topology": topology, "initial.x": "random",
                       "initial.xd": "random", "network.pins": "first 2", **variant})
    law, g = Law.from_scenario(s), build_graph(s.network, seed=s.sim.seed)
    for trial in range(5):
        x, xd, vhat = rng.normal(size=(n, 2)), rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
        # random SPD-like blocks and biases; the law does not care where they come from
        A = rng.normal(size=(n, 2, 2))
        M, h = A @ A.transpose(0, 2, 1) + np.eye(2), rng.normal(size=(n, 2))
        x0, xd0 = rng.normal(size=2), rng.normal(size=2)
        mask = rng.random(len(g.edges)) < 0.6  # random gate state per link
        up = {(int(r), int(sd)): bool(m) for r, sd, m in zip(g.edges.recv, g.edges.send, mask)}
        ref, ref_v = reference_torques(law, g, vhat, x, xd, M, h, x0, xd0, up)
        for cls in (BatchFollowers, CompiledFollowers):
            c = cls(law, g.edges, g.edges, vhat)
            tau = c.torque(x, xd, M, h, x0, xd0, mask, mask)
            scale = max(1.0, np.abs(ref).max())
            np.testing.assert_allclose(tau, ref, atol=1e-12 * scale, rtol=0, err_msg=cls.__name__)
            np.testing.assert_allclose(c.vhat, ref_v, atol=1e-12, rtol=0)


@pytest.mark.parametrize("impl", ["batch", "agents"])
def test_simulation_paths_agree(paper, impl):
    s = paper.replace({"sim.t_final": 1.0, "schedule.rest_intervals": [[0.3, 0.6]], "controller.sig_delta": 1e-2})
    a = fts_mj.simulate(s).trajectory
    b = fts_mj.simulate(s.replace({"controller.implementation": impl})).trajectory
    np.testing.assert_allclose(a.tau, b.tau, atol=1e-9, rtol=0)
    np.testing.assert_allclose(a.x, b.x, atol=1e-12, rtol=0)
    np.testing.assert_array_equal(a.communicating, b.communicating)


def test_sixteen_arm_random_graph_synchronizes_without_dense_M(paper, monkeypatch):
    calls = []
    real = mujoco.mj_fullM
    monkeypatch.setattr(mujoco, "mj_fullM", lambda *a: (calls.append(1), real(*a))[1])
    s = paper.replace({"network.n_agents": 16, "network.topology": "random", "network.pins": "first 2",
                       "initial.x": "random", "initial.xd": "random", "sim.seed": 3, "sim.log_every": 10})
    r = fts_mj.simulate(s)
    assert r.metrics["final_position_error"] < 1e-2
    assert r.trajectory.x.shape == (1501, 16, 2)  # decimated log, plus the last step
    assert r.trajectory.t[-2] == 14.99 and r.trajectory.t[-1] == 14.999
    assert calls == []  # per-arm blocks of the sparse M, never the dense nv x nv matrix


def test_scene_places_arms_on_a_grid(paper):
    from fts_mj.model.scene import compile_scene

    sc = compile_scene(paper.replace({"network.n_agents": 9, "initial.x": "random", "initial.xd": "random"}))
    d = mujoco.MjData(sc.model)
    mujoco.mj_forward(sc.model, d)
    bases = d.xpos[sc.body_ids("base")]
    assert len({round(v, 6) for v in bases[:, 0]}) == 3 and len({round(v, 6) for v in bases[:, 2]}) == 3
    assert np.allclose(bases[:, 1], 0.0)
    assert sc.model.nu == 18
