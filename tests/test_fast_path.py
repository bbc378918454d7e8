"""The compiled fast path equals the per-agent reference, tick by tick; N arms scale."""
import mujoco
import numpy as np
import pytest

import fts_mj
from fts_mj.control.compiled import CompiledFollowers
from fts_mj.control.params import LawParams
from fts_mj.control.runtime import paper_reference
from fts_mj.network.graph import build_graph, estimator_graph


class MaskGate:
    """A gate that delivers on link (receiver <- sender) where ``up`` says so."""

    def __init__(self, up: dict):
        self.up = up

    def delivers(self, sender, receiver, t):
        return self.up[(receiver, sender)]


def _masks(rng, g, gb, same):
    mask = rng.random(len(g.edges)) < 0.6  # random gate state per link
    up = {(int(r), int(sd)): bool(m) for r, sd, m in zip(g.edges.recv, g.edges.send, mask)}
    if same:
        return mask, mask, up
    bmask = rng.random(len(gb.edges)) < 0.6
    for r, sd, m in zip(gb.edges.recv, gb.edges.send, bmask):
        # one gate serves both graphs: a link in both takes G's state
        up.setdefault((int(r), int(sd)), bool(m))
    bmask = np.array([up[(int(r), int(sd))] for r, sd in zip(gb.edges.recv, gb.edges.send)])
    return mask, bmask, up


PHI_DOT = [{"controller.phi_dot": "analytic"},
           {"controller.phi_dot": "analytic", "controller.sig_delta": 1e-2, "controller.estimator_sig_delta": 1e-3},
           {"controller.phi_dot": "backward"},
           {"controller.phi_dot": "backward", "controller.sig_delta": 1e-2},
           {"controller.discretization": "implicit"},
           {"controller.discretization": "implicit", "controller.sig_delta": 1e-2,
            "controller.estimator_sig_delta": 1e-3}]
GB = {"G_B = G": lambda n: {},  # G_B a path over the followers, pinned at 1 and 3
      "G_B != G": lambda n: {"network.estimator_edges": [[i, i + 1] for i in range(1, n)],
                             "network.estimator_pins": [1, 3]}}


@pytest.mark.parametrize("topology, n", [("ring", 6), ("random", 9), ("star", 6), ("complete", 6)])
@pytest.mark.parametrize("variant", PHI_DOT, ids=lambda v: "-".join(f"{k.split('.')[1]}={w}" for k, w in v.items()))
@pytest.mark.parametrize("gb", list(GB), ids=str)
@pytest.mark.parametrize("dof", [2, 3, 6], ids=lambda d: f"{d}dof")
def test_compiled_equals_reference_per_tick(paper, topology, n, variant, gb, dof):
    """Five ticks in a row on random states, M, h and link masks: torques, v̂, φ, φ̇, ψ and s
    agree to 1e-12 (relative to the torque scale) on every tick, so memory (the backward φ̇,
    the estimator) is carried alike; for the paper's 2 joints per arm, a 3-joint arm and a
    6-joint one (the Jaco's count)."""
    rng = np.random.default_rng(n)
    s = paper.replace({"network.n_agents": n, "network.topology": topology, "initial.x": "random",
                       "initial.xd": "random", "network.pins": "first 2", **variant, **GB[gb](n)})
    law = LawParams.from_scenario(s)
    g = build_graph(s.network, seed=s.sim.seed)
    b = estimator_graph(s.network, g, seed=s.sim.seed)
    assert (b is g) == (gb == "G_B = G")
    vhat = rng.normal(size=(n, dof))
    compiled = CompiledFollowers(law, g.edges, b.edges, vhat)
    up = {}
    ref = None
    for tick in range(5):
        x, xd = rng.normal(size=(n, dof)), rng.normal(size=(n, dof))
        A = rng.normal(size=(n, dof, dof))  # random SPD blocks and biases: the law does not care
        M, h = A @ A.transpose(0, 2, 1) + np.eye(dof), rng.normal(size=(n, dof))
        x0, xd0 = rng.normal(size=dof), rng.normal(size=dof)
        mask, bmask, up_now = _masks(rng, g, b, b is g)
        if tick == 2:  # one tick with every link up, so backward differences are exercised
            mask, bmask = np.ones_like(mask), np.ones_like(bmask)
            up_now = {k: True for k in up_now}
        up.clear()
        up.update(up_now)
        if ref is None:
            ref = paper_reference(law, g, b, MaskGate(up), vhat)
        tau_ref = ref.torque_at(0.001 * tick, x, xd, M, h, x0, xd0)
        tau = compiled.torque(x, xd, M, h, x0, xd0, mask, bmask)
        assert tau.shape == (n, dof)
        scale = max(1.0, np.abs(tau_ref).max())
        np.testing.assert_allclose(tau, tau_ref, atol=1e-12 * scale, rtol=0, err_msg=f"tau, tick {tick}")
        for name in ("vhat", "phi", "phi_dot", "psi", "s"):
            np.testing.assert_allclose(getattr(compiled, name), getattr(ref, name), atol=1e-12 * scale, rtol=0,
                                       err_msg=f"{name}, tick {tick}")


def test_rates_are_the_tick_without_memory(paper):
    """CompiledFollowers.rates gives tick's torque and (v̂_next − v̂)/dt, and leaves v̂ alone."""
    rng = np.random.default_rng(1)
    law = LawParams.from_scenario(paper)
    g = build_graph(paper.network, seed=0)
    n = g.n
    x, xd, vhat = rng.normal(size=(3, n, 2))
    M, h = np.tile(np.eye(2), (n, 1, 1)) * 2.0, rng.normal(size=(n, 2))
    mask = np.ones(len(g.edges), dtype=bool)
    c = CompiledFollowers(law, g.edges, g.edges, vhat)
    tau, rate = c.rates(x, xd, vhat, M, h, np.zeros(2), np.ones(2), mask, mask)
    stepped = CompiledFollowers(law, g.edges, g.edges, vhat)
    np.testing.assert_array_equal(stepped.torque(x, xd, M, h, np.zeros(2), np.ones(2), mask, mask), tau)
    np.testing.assert_allclose((stepped.vhat - vhat) / law.dt, rate, rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="analytic"):
        CompiledFollowers(law._replace(phi_dot=1), g.edges, g.edges, vhat).rates(x, xd, vhat, M, h, np.zeros(2),
                                                                                  np.ones(2), mask, mask)


@pytest.mark.parametrize("variant, tau_tol, x_tol", [
    ({"controller.sig_delta": 1e-2}, 1e-9, 1e-12),
    # implicit: the two paths sum in different orders and solve the scalar equations by
    # iteration, so the runs are not bit for bit equal; they separate by rounding that the
    # resumption of communication at 0.6 s amplifies (1e-11 rad before it, 2e-9 after), and the
    # torque, M (x⁺ - x - dt x') / dt², shows a position difference of 1e-11 rad as ~1e-5 N m
    ({"controller.discretization": "implicit"}, 1e-4, 1e-8)], ids=["explicit-delta", "implicit"])
def test_simulation_paths_agree(paper, variant, tau_tol, x_tol):
    """A 1 s run with a rest interval: the compiled and the reference path give the same
    torques [N m] and positions [rad] to the stated tolerances."""
    s = paper.replace({"sim.t_final": 1.0, "schedule.rest_intervals": [[0.3, 0.6]], **variant})
    a = fts_mj.simulate(s).trajectory
    b = fts_mj.simulate(s.replace({"controller.implementation": "reference"})).trajectory
    np.testing.assert_allclose(a.tau, b.tau, atol=tau_tol, rtol=0)
    np.testing.assert_allclose(a.x, b.x, atol=x_tol, rtol=0)
    np.testing.assert_array_equal(a.communicating, b.communicating)
    np.testing.assert_array_equal(a.delivered, b.delivered)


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
