"""The law kernel's tick is cheap: one power serves sig and dsig, reverse links share it, a
tick allocates nothing, and the threaded tick is bitwise the serial one (issue 25)."""
import os
import subprocess
import sys

import numpy as np
import pytest

from fts_mj.control.compiled import CompiledFollowers
from fts_mj.control.params import LawParams
from fts_mj.control.sig import chord, dsig, dsig1, floor_slope, sig, sig1, sig_dsig1
from fts_mj.network.graph import build_graph, estimator_graph


def _values(rng):
    """|z| over 30 decades, both signs, exact zeros, and values at the floor and the layer."""
    z = rng.normal(size=4000) * 10.0 ** rng.uniform(-20, 2, size=4000)
    return np.concatenate([z, [0.0, -0.0, 1e-3, -1e-3, 1e-2, -1e-2]])


@pytest.mark.parametrize("p, delta, floor", [(0.3, 0.0, 1e-3), (0.7, 0.0, 0.0), (0.3, 1e-2, 1e-3), (0.3, 0.0, 0.0)])
def test_one_power_gives_sig_and_dsig_bitwise(p, delta, floor):
    """sig_dsig1 (one pow) is bitwise (sig1, dsig1) and the reference's ufuncs; dsig is
    p |z|^(p-1) (floored, or the chord's slope in the layer) to 1e-15 relative (a few units in the last place: two roundings of pow and one of the quotient)."""
    z = _values(np.random.default_rng(3))
    cd, df = chord(p, delta), floor_slope(p, floor)
    pairs = np.array([sig_dsig1(v, p, delta, cd, floor, df) for v in z])
    np.testing.assert_array_equal(pairs[:, 0], [sig1(v, p, delta) for v in z])
    np.testing.assert_array_equal(pairs[:, 1], [dsig1(v, p, delta, floor) for v in z])
    np.testing.assert_array_equal(pairs[:, 0], sig(z, p, delta))
    np.testing.assert_array_equal(pairs[:, 1], dsig(z, p, delta, floor))
    a = np.abs(z)
    layer = (delta > 0) & (a < delta)
    # the exact slope in 80-bit long double: p - 1 rounded to a double would itself be off by
    # |ln z| 2^-54 relative (3e-15 at z = 1e-20), more than the one-power form's rounding
    lp = np.longdouble(p)
    with np.errstate(divide="ignore"):
        exact = np.where(layer, delta ** (p - 1.0) if delta > 0 else 0.0,
                         (lp * np.maximum(a, floor).astype(np.longdouble) ** (lp - 1)).astype(float))
    np.testing.assert_allclose(pairs[:, 1], exact, rtol=1e-15, atol=0)
    np.testing.assert_allclose(pairs[:, 0], np.where(layer, z * (delta ** (p - 1.0) if delta > 0 else 0.0),
                                                     np.sign(z) * a ** p), rtol=1e-15, atol=0)


def _followers(s, rng, dof, twins: bool):
    law = LawParams.from_scenario(s)
    g = build_graph(s.network, seed=s.sim.seed)
    b = estimator_graph(s.network, g, seed=s.sim.seed)
    c = CompiledFollowers(law, g.edges, b.edges, rng.normal(size=(g.n, dof)))
    if not twins:  # every link computes its own powers
        c.net = (*c.net[:6], np.full_like(c.net[6], -1), c.net[7])
    return c, g, b


@pytest.mark.parametrize("variant", [{}, {"controller.sig_delta": 1e-2}, {"controller.discretization": "implicit"}],
                         ids=["explicit", "layer", "implicit"])
def test_reverse_links_share_their_powers_bitwise(paper, variant):
    """A link and its reverse reading the same tick's data share one power (sig(-z) = -sig(z)):
    five ticks on a ring and a random graph with random states and link masks give bitwise the
    torques, φ, φ̇, ψ, s and v̂ of a kernel whose every link computes its own."""
    for topology, n in (("ring", 6), ("random", 9)):
        s = paper.replace({"network.n_agents": n, "network.topology": topology, "network.pins": "first 2", "initial.x": "random", "initial.xd": "random",
                           **variant})
        shared, g, b = _followers(s, np.random.default_rng(n), 2, True)
        own, _, _ = _followers(s, np.random.default_rng(n), 2, False)
        assert (shared.net[6] >= 0).sum() >= n  # the graph has reverse pairs to share
        rng = np.random.default_rng(7)
        for _ in range(5):
            x, xd, h = rng.normal(size=(3, n, 2))
            A = rng.normal(size=(n, 2, 2))
            M = A @ A.transpose(0, 2, 1) + np.eye(2)
            x0, xd0 = rng.normal(size=(2, 2))
            mask = rng.random(len(g.edges)) < 0.7
            bmask = rng.random(len(b.edges)) < 0.7
            args = (x, xd, M, h, x0, xd0, mask, bmask)
            np.testing.assert_array_equal(shared.torque(*args), own.torque(*args))
            for name in ("vhat", "phi", "phi_dot", "psi", "s"):
                np.testing.assert_array_equal(getattr(shared, name), getattr(own, name), err_msg=name)


_NO_ALLOC = r"""
import numpy as np
from numba import njit
from numba.core.runtime import rtsys
import fts_mj
from fts_mj.control.compiled import CompiledFollowers, tick
from fts_mj.control.params import LawParams
from fts_mj.network.delivery import new_delivery
from fts_mj.network.graph import build_graph

@njit
def ticks(count, src, net, dl, ring, x0, xd0, P, work, heard, log):
    for _ in range(count):
        tick(src, net, dl, ring, x0, xd0, P, work, heard, log, 0)

for disc in ("explicit", "implicit"):
    s = fts_mj.load_scenario().replace({"controller.discretization": disc})
    g = build_graph(s.network, seed=0)
    n = g.n
    c = CompiledFollowers(LawParams.from_scenario(s), g.edges, g.edges, np.full((n, 2), 0.1))
    rng = np.random.default_rng(0)
    src = (rng.normal(size=2 * n), rng.normal(size=2 * n), np.tile(np.eye(2).ravel(), n), rng.normal(size=2 * n),
           np.arange(2 * n).reshape(n, 2), np.arange(2 * n).reshape(n, 2), np.arange(4 * n).reshape(n, 2, 2))
    dl = new_delivery(len(g.edges), len(g.edges))
    for m in (dl.mask, dl.bmask, dl.smask):
        m[:] = True
    args = (src, c.net, dl, c.ring, np.zeros(2), np.full(2, 0.1), c.P, c.work, c.heard_prev, np.zeros((1, 7, n, 2)))
    ticks(1, *args)
    a0 = rtsys.get_allocation_stats().alloc
    ticks(1, *args)
    a1 = rtsys.get_allocation_stats().alloc
    ticks(101, *args)
    a2 = rtsys.get_allocation_stats().alloc
    print(disc, a1 - a0, a2 - a1)
"""


def test_a_tick_allocates_nothing():
    """100 more ticks from compiled code make no more of numba's allocations than none (the
    scratch lives in the law's bundle; np.empty per tick was ~130 ns of the paper's step)."""
    env = {**os.environ, "NUMBA_NRT_STATS": "1"}
    out = subprocess.run([sys.executable, "-c", _NO_ALLOC], env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = dict(line.split(" ", 1) for line in out.stdout.strip().splitlines())
    for disc in ("explicit", "implicit"):
        one, hundred_one = map(int, lines[disc].split())
        assert hundred_one == one, (disc, one, hundred_one)


def test_threaded_tick_is_bitwise_the_serial_one_for_any_thread_count(paper, monkeypatch):
    """A ring of 64 arms for 60 ms with a rest: the fused loop around the serial tick and around
    the threaded tick on 1 and on 2 of numba's threads log bitwise the same trajectory and
    torque peak (each agent writes its own rows only; the peak's max is taken serially)."""
    import numba

    from fts_mj import fused
    from fts_mj.simulation import run, setup

    s = paper.replace({"network.n_agents": 64, "network.topology": "ring", "initial.x": "random",
                       "initial.xd": "random", "sim.t_final": 0.06, "schedule.rest_intervals": [[0.02, 0.03]]})
    st = setup(s)
    monkeypatch.setattr(fused, "threaded", lambda n, probe=None: False)
    serial = run(st)
    assert serial.loop == "fused"
    monkeypatch.setattr(fused, "threaded", lambda n, probe=None: True)
    keep = numba.get_num_threads()
    runs = []
    try:
        for threads in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
            numba.set_num_threads(threads)
            runs.append(run(st))
    finally:
        numba.set_num_threads(keep)
    for r in runs:
        for name in ("x", "xd", "tau", "vhat", "phi", "psi", "s"):
            np.testing.assert_array_equal(getattr(r.trajectory, name), getattr(serial.trajectory, name), err_msg=name)
        assert r.max_abs_torque == serial.max_abs_torque


def test_threads_are_offered_to_large_teams_only_and_measured_once(paper, monkeypatch):
    """Below PARALLEL_MIN arms, or with one numba thread, a team is serial without measuring;
    above it the first probe times both ticks and its answer is kept for (N, threads)."""
    import numba

    from fts_mj.control import compiled

    calls = []
    monkeypatch.setattr(compiled, "_THREADED", {})
    monkeypatch.setattr(compiled, "_threaded_is_faster", lambda args: calls.append(args) or True)
    monkeypatch.setattr(compiled, "cores_free", lambda threads: True)
    n = compiled.PARALLEL_MIN
    assert not compiled.threaded(n - 1, probe=("args",))
    assert not compiled.threaded(n)  # not measured, no probe: serial
    keep = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        assert not compiled.threaded(n, probe=("args",))
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        if numba.get_num_threads() > 1:
            assert compiled.threaded(n, probe=("args",)) and compiled.threaded(n, probe=("args",))
            assert compiled.threaded(n)  # measured: kept
            assert calls == [("args",)]
    finally:
        numba.set_num_threads(keep)


def test_busy_cores_keep_a_large_team_serial_without_probing(monkeypatch):
    """With the other processes' load leaving fewer idle cores than threads, the team is serial
    and nothing is timed (nor the threaded kernel compiled); the choice is kept."""
    import os

    import numba

    from fts_mj.control import compiled

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one numba thread")
    calls = []
    monkeypatch.setattr(compiled, "_THREADED", {})
    monkeypatch.setattr(compiled, "_threaded_is_faster", lambda args: calls.append(args) or True)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    keep = numba.get_num_threads()
    try:
        numba.set_num_threads(2)
        monkeypatch.setattr(os, "getloadavg", lambda: (2.6, 2.0, 2.0))  # 1.6 cores busy besides this run
        assert not compiled.cores_free(2)
        assert not compiled.threaded(compiled.PARALLEL_MIN, probe=("args",)) and calls == []
        monkeypatch.setattr(os, "getloadavg", lambda: (0.2, 0.2, 0.2))  # kept, even once the load is gone
        assert not compiled.threaded(compiled.PARALLEL_MIN, probe=("args",)) and calls == []
        assert compiled.cores_free(2)
        monkeypatch.setattr(os, "getloadavg", lambda: (1.4, 1.0, 1.0))  # this run and 0.4 of a core besides
        assert compiled.cores_free(2)
    finally:
        numba.set_num_threads(keep)


def test_threads_need_a_clear_repeated_win():
    """The median of the rounds' threaded/serial ratios and the best-time ratio both at most
    CLEAR_WIN (0.7): one lucky round or a marginal gain does not choose threads."""
    from fts_mj.control.compiled import CLEAR_WIN, clear_win

    assert CLEAR_WIN == 0.7
    serial = [1.0, 1.1, 1.0, 1.2, 1.0, 1.0, 1.05]
    assert clear_win(serial, [0.5, 0.55, 0.5, 0.6, 0.5, 0.52, 0.5])  # 2x: threads
    assert not clear_win(serial, [0.8] * 7)  # 1.25x: not clear enough
    assert not clear_win(serial, [0.1, 3.0, 3.0, 0.1, 3.0, 3.0, 0.1])  # best time wins, typical round loses
    assert not clear_win([1.0] * 7, [0.65, 0.65, 0.65, 0.72, 0.72, 0.72, 0.72])  # median 0.72
    assert clear_win([1.0] * 4, [0.6, 0.6, 0.7, 0.9])  # even count: median of the middle two (0.65)
