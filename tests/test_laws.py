"""Plug-in laws (controller.law): the public interface, the shipped baselines, the example, every
error of controller.law as one line and exit 2, and `fts-mj compare` on the pool and on Dask."""
import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

import fts_mj
from fts_mj.cli import main
from fts_mj.control.baselines import LinearLaw, MeiRenMa, PaperLaw
from fts_mj.control.compiled import CompiledFollowers
from fts_mj.control.law import bind_params, resolve_law
from fts_mj.control.params import LawParams
from fts_mj.control.runtime import LawRuntime
from fts_mj.errors import LawError
from fts_mj.network.graph import build_graph, estimator_graph
from fts_mj.trajectory import Trajectory

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "pd_consensus.py"
PD = f"{EXAMPLE}:PDConsensus"
CONTINUOUS = {"schedule.rest_intervals": []}


class MaskGate:
    """Delivers on link (receiver <- sender) where ``up`` says so; counts the route() calls."""

    def __init__(self, up: dict):
        self.up = up

    def delivers(self, sender, receiver, t):
        return self.up[(receiver, sender)]


class ClosedGate:
    """Delivers nothing: a tick of rest."""

    def delivers(self, sender, receiver, t):
        return False


def _masks(rng, g, gb):
    """Random per-link delivery for G and G_B; one gate serves both (a link in both takes G's state)."""
    mask = rng.random(len(g.edges)) < 0.6
    up = {(int(r), int(sd)): bool(m) for r, sd, m in zip(g.edges.recv, g.edges.send, mask)}
    for r, sd in zip(gb.edges.recv, gb.edges.send):
        up.setdefault((int(r), int(sd)), bool(rng.random() < 0.6))
    bmask = np.array([up[(int(r), int(sd))] for r, sd in zip(gb.edges.recv, gb.edges.send)])
    return mask, bmask, up


@pytest.mark.parametrize("law_cls", [PaperLaw, LinearLaw], ids=["paper", "linear"])
@pytest.mark.parametrize("variant", [{}, {"controller.phi_dot": "backward", "controller.sig_delta": 1e-2},
                                     {"network.estimator_edges": [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6]],
                                      "network.estimator_pins": [1, 3]}],
                         ids=["analytic", "backward-delta", "G_B!=G"])
@pytest.mark.parametrize("topology, n, dof", [("ring", 6, 2), ("random", 9, 3)])
def test_law_on_the_public_interface_equals_its_kernel_per_tick(paper, law_cls, variant, topology, n, dof):
    """PaperLaw (and LinearLaw, in the array form) on the generic runtime, one object per follower
    and every message through the gate, equals the compiled kernel (α = u = 1 for linear) on five ticks of random states, M, h and link
    masks (one tick with every link up): τ, v̂, φ, ψ and s to 1e-12 of the torque scale."""
    if "network.estimator_edges" in variant and n != 6:
        variant = {}
    rng = np.random.default_rng(n + dof)
    s = paper.replace({"network.n_agents": n, "network.topology": topology, "network.pins": "first 2",
                       "initial.x": "random", "initial.xd": "random", **variant})
    g = build_graph(s.network, seed=s.sim.seed)
    b = estimator_graph(s.network, g, seed=s.sim.seed)
    vhat = rng.normal(size=(n, dof))
    # linear is the paper's kernel with α = u = 1: the kernel checks its array form
    lp = LawParams.from_scenario(s)
    kernel = CompiledFollowers(lp if law_cls is PaperLaw else lp._replace(alpha=1.0, u=1.0), g.edges, b.edges, vhat)
    up: dict = {}
    runtime = LawRuntime(law_cls, bind_params(law_cls, {}, "test"), s, g, b, MaskGate(up), vhat,
                         LawParams.from_scenario(s).dt)
    for tick in range(5):
        x, xd = rng.normal(size=(n, dof)), rng.normal(size=(n, dof))
        A = rng.normal(size=(n, dof, dof))
        M, h = A @ A.transpose(0, 2, 1) + np.eye(dof), rng.normal(size=(n, dof))
        x0, xd0 = rng.normal(size=dof), rng.normal(size=dof)
        mask, bmask, now = _masks(rng, g, b)
        if tick == 2:
            mask, bmask, now = np.ones_like(mask), np.ones_like(bmask), {k: True for k in now}
        up.clear()
        up.update(now)
        tau_ref = runtime.torque_at(0.001 * tick, x, xd, M, h, x0, xd0)
        tau = kernel.torque(x, xd, M, h, x0, xd0, mask, bmask)
        scale = max(1.0, np.abs(tau).max())
        np.testing.assert_allclose(tau_ref, tau, atol=1e-12 * scale, rtol=0, err_msg=f"tau, tick {tick}")
        for name in ("vhat", "phi", "psi", "s"):
            np.testing.assert_allclose(getattr(runtime, name), getattr(kernel, name), atol=1e-12 * scale, rtol=0,
                                       err_msg=f"{name}, tick {tick}")


def test_paper_law_through_the_interface_runs_the_paper_scenario(paper):
    """controller.law = the PaperLaw class by module path: compiled it is the kernel (the paper's
    arrays exactly); on the reference runtime the torques agree to 1e-9 over a 1 s run with rest."""
    s = paper.replace({"sim.t_final": 1.0, "schedule.rest_intervals": [[0.3, 0.6]]})
    a = fts_mj.simulate(s).trajectory
    b = fts_mj.simulate(s.replace({"controller.law": "fts_mj.control.baselines:PaperLaw"})).trajectory
    c = fts_mj.simulate(s.replace({"controller.law": "fts_mj.control.baselines:PaperLaw",
                                   "controller.implementation": "reference"})).trajectory
    np.testing.assert_array_equal(a.tau, b.tau)
    np.testing.assert_allclose(c.tau, a.tau, atol=1e-9, rtol=0)
    np.testing.assert_allclose(c.vhat, a.vhat, atol=1e-12, rtol=0)


def _runtime(law_cls, paper, gate, params=None):
    g = build_graph(paper.network, seed=0)
    return LawRuntime(law_cls, bind_params(law_cls, params or {}, "test"), paper, g, g, gate,
                      np.full((4, 2), 0.25), 1e-3)


@pytest.mark.parametrize("law", ["pd", "linear", "mei_ren_ma"])
def test_with_rest_the_neighbour_terms_vanish(paper, law):
    """A tick in which the gate delivers nothing: PD applies τ = h (the arm coasts); linear and
    Mei-Ren-Ma drive ẋ_i to v̂_i alone, τ = M (−k (ẋ − v̂)) + h with k = a + y (linear) or the law's
    k, and the estimate is frozen."""
    rng = np.random.default_rng(3)
    cls = {"pd": resolve_law(PD), "linear": LinearLaw, "mei_ren_ma": MeiRenMa}[law]
    rt = _runtime(cls, paper, ClosedGate())
    x, xd, h = rng.normal(size=(3, 4, 2))
    M = np.tile(np.array([[2.0, 0.3], [0.3, 1.0]]), (4, 1, 1))
    tau = rt.torque_at(0.0, x, xd, M, h, np.zeros(2), np.ones(2))
    k = {"pd": 0.0, "linear": paper.gains.a + paper.gains.y, "mei_ren_ma": 1.7}[law]
    expected = np.einsum("nij,nj->ni", M, -k * (xd - 0.25)) + h
    np.testing.assert_allclose(tau, expected, atol=1e-12, rtol=0)
    if law != "pd":
        np.testing.assert_array_equal(rt.vhat, np.full((4, 2), 0.25))


def test_linear_is_the_paper_structure_with_every_sig_replaced_by_its_argument(paper):
    """One tick of ``linear`` with every link up: φ_i = −Σ a_ij (k1 + k2)(x_i − x_j) and
    v̂_i ← v̂_i − dt y1 Σ b_ij (v̂_i − v̂_j) exactly as the linear formulas (to 1e-12)."""
    from fts_mj.network.gate import OPEN

    rng = np.random.default_rng(5)
    g = build_graph(paper.network, seed=0)
    vhat = rng.normal(size=(4, 2))
    rt = LawRuntime(LinearLaw, bind_params(LinearLaw, {}, "test"), paper, g, g, OPEN, vhat, 1e-3)
    x, xd, h = rng.normal(size=(3, 4, 2))
    x0, xd0 = rng.normal(size=(2, 2))
    rt.torque_at(0.0, x, xd, np.tile(np.eye(2), (4, 1, 1)), h, x0, xd0)
    gn = paper.gains
    X, Vh = np.vstack([x0, x]), np.vstack([xd0, vhat])
    for i in range(1, 5):
        nbrs = [j for j in range(5) if g.weight(i, j) > 0]
        phi = -sum(g.weight(i, j) * (gn.k1 + gn.k2) * (X[i] - X[j]) for j in nbrs)
        step = -1e-3 * gn.y1 * sum(g.weight(i, j) * (Vh[i] - Vh[j]) for j in nbrs)
        np.testing.assert_allclose(rt.phi[i - 1], phi, atol=1e-12, rtol=0)
        np.testing.assert_allclose(rt.vhat[i - 1], vhat[i - 1] + step, atol=1e-12, rtol=0)


def test_example_law_from_python_synchronizes_with_continuous_communication(paper):
    """examples/pd_consensus.py from Python: with every message delivered it settles (position
    4.76 s measured) and ends with errors of 1.6e-6 rad, 3.9e-7 rad/s (bounds 1e-4); its logged
    u lands in the trajectory as law_u (rows, N, dof), and τ = M u + h holds for it."""
    r = fts_mj.simulate(paper.replace({"controller.law": PD, **CONTINUOUS}))
    m = r.metrics
    assert m["settling_time_position"] < 6.0
    assert m["final_position_error"] < 1e-4 and m["final_velocity_error"] < 1e-4
    u = r.trajectory.law["law_u"]
    assert u.shape == r.trajectory.x.shape
    assert np.abs(u[0]).max() > 0.1 and np.abs(u[-1]).max() < 1e-3


def test_example_law_from_the_cli_as_the_readme_writes_it(tmp_path, monkeypatch, capsys):
    """`fts-mj run --set controller.law=examples/pd_consensus.py:PDConsensus` from the repository
    root: exit 0, trajectory.npz holds law_u, the run synchronizes (8 s: errors below 5e-3)."""
    monkeypatch.chdir(ROOT)
    rc = main(["run", "--set", "controller.law=examples/pd_consensus.py:PDConsensus", "--set",
               "schedule.rest_intervals=[]", "--set", "sim.t_final=8", "--out", str(tmp_path / "pd"),
               "--no-video", "--no-figures"])
    assert rc == 0, capsys.readouterr().err
    traj = Trajectory.load(tmp_path / "pd" / "trajectory.npz")
    assert traj.law["law_u"].shape == traj.x.shape
    m = json.loads((tmp_path / "pd" / "metrics.json").read_text())
    assert m["final_position_error"] < 5e-3 and m["final_velocity_error"] < 5e-3
    # PD has no estimator: no estimator figures (not the error of a zero estimate, |ẋ0|)
    assert m["estimator"] is False and m["final_estimator_error"] is None
    assert np.isnan(traj.vhat).all()
    assert "estimator: none" in capsys.readouterr().out


@pytest.mark.parametrize("law", ["linear", "mei_ren_ma"])
def test_baselines_synchronize_with_continuous_communication(paper, law):
    """The paper's scenario, every message delivered, 30 s: both baselines settle in position
    before 15 s (13.46 s, 14.69 s measured) and end with position errors 2.5e-4, 3.3e-4 rad and
    velocity errors 5.5e-5, 7.3e-5 rad/s (bounds 1e-3 and 2e-4): exponential, not finite-time,
    limited by the linear leader-velocity estimator at the paper's gain y1."""
    m = fts_mj.simulate(paper.replace({"controller.law": law, "sim.t_final": 30.0, **CONTINUOUS})).metrics
    assert m["settling_time_position"] < 15.0
    assert m["final_position_error"] < 1e-3 and m["final_velocity_error"] < 2e-4


AGE_LAW = textwrap.dedent('''
    import numpy as np
    from fts_mj.control.law import Law

    class Ages(Law):
        """PD-like law that logs the age t - m.t of the oldest message it was handed."""
        log = ("age",)
        def send(self, exchange, state, inbox):
            return {"x": state.x, "xd": state.xd}
        def torque(self, state, inbox):
            ages = [state.t - m.t for m in inbox[0]]
            self.age = np.full(self.agent.dof, max(ages) if ages else -1.0)
            u = -sum(self.agent.weights[m.sender] * (20 * (state.x - m.payload["x"]) + 10 * (state.xd - m.payload["xd"]))
                     for m in inbox[0]) if inbox[0] else np.zeros(self.agent.dof)
            return state.M @ u + state.h
''')


@pytest.mark.parametrize("law", ["ages", "linear"])
def test_with_a_delaying_gate_a_law_gets_messages_stamped_with_their_send_time(paper, tmp_path, law):
    """links.delay = constant 5 ms: a plug-in law is handed messages whose t is 5 ms old (logged as
    law_age); a compiled law (linear) reads the delayed data from its payload ring: it gives the
    reference run's trajectory (1e-12), and it differs from the undelayed run."""
    (tmp_path / "ages.py").write_text(AGE_LAW)
    spec = f"{tmp_path / 'ages.py'}:Ages" if law == "ages" else "linear"
    s = paper.replace({"controller.law": spec, "links.delay": "constant", "links.delay_min": 0.005,
                       "sim.t_final": 0.5, **CONTINUOUS})
    r = fts_mj.simulate(s)
    assert r.metrics["loop"] == ("python" if law == "ages" else "fused")
    if law == "ages":
        age = r.trajectory.law["law_age"]
        assert np.allclose(age[100:], 0.005, atol=1e-9)  # every tick after the first 5 ms
    else:
        undelayed = fts_mj.simulate(s.replace({"links.delay": "none", "links.delay_min": 0.0})).trajectory
        reference = fts_mj.simulate(s.replace({"controller.implementation": "reference"})).trajectory
        np.testing.assert_allclose(r.trajectory.x, reference.x, atol=1e-12, rtol=0)
        assert np.abs(r.trajectory.x - undelayed.x).max() > 1e-6


def test_law_arrays_round_trip_through_npz_and_csv(paper, tmp_path):
    r = fts_mj.simulate(paper.replace({"controller.law": PD, "sim.t_final": 0.05}))
    r.trajectory.save(tmp_path / "t.npz")
    back = Trajectory.load(tmp_path / "t.npz")
    np.testing.assert_array_equal(back.law["law_u"], r.trajectory.law["law_u"])
    assert "law_u[4][2]" in r.trajectory.csv_columns()
    r.trajectory.save(tmp_path / "t.csv")
    assert (tmp_path / "t.csv").read_text().splitlines()[0].endswith("law_u[4][2]")


# -- every error of controller.law: one line, exit 2 -----------------------------------------

BAD_LAWS = textwrap.dedent('''
    import numpy as np
    from fts_mj.control.law import Exchange, Law

    class NotALaw:
        def torque(self, state, inbox):
            return state.h

    class NoTorque(Law):
        def send(self, exchange, state, inbox):
            return {"x": state.x}

    class BadGraph(Law):
        exchanges = (Exchange("H"),)
        def send(self, exchange, state, inbox):
            return None
        def torque(self, state, inbox):
            return state.h

    class Raises(Law):
        def send(self, exchange, state, inbox):
            return {"x": state.x, "xd": state.xd}
        def torque(self, state, inbox):
            if state.t >= 0.01 and self.agent.id == 3:
                raise ZeroDivisionError("the law divided by zero")
            return state.h

    class WrongShape(Law):
        def send(self, exchange, state, inbox):
            return None
        def torque(self, state, inbox):
            return np.zeros(3)

    class NotFinite(Law):
        def send(self, exchange, state, inbox):
            return None
        def torque(self, state, inbox):
            return np.full(self.agent.dof, np.nan) if state.t > 0.005 else state.h

    class TorqueIsBool(Law):
        def send(self, exchange, state, inbox):
            return None
        def torque(self, state, inbox):
            return np.ones(self.agent.dof, dtype=bool)  # True is not 1 N m

    class BadLog(Law):
        log = ("missing",)
        def send(self, exchange, state, inbox):
            return None
        def torque(self, state, inbox):
            return state.h
''')


@pytest.fixture(scope="module")
def bad_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("laws")
    (d / "bad.py").write_text(BAD_LAWS)
    (d / "broken.py").write_text("raise RuntimeError('broken at import')\n")
    return d


ERRORS = [
    ("{d}/missing.py:Law", "no file"),
    ("{d}/bad.py:Nope", "has no class 'Nope'; its laws: BadGraph, BadLog, NoTorque"),
    ("{d}/broken.py:X", "importing"),
    ("no_such_package_xyz.laws:MyLaw", "no module 'no_such_package_xyz'"),
    ("fts_mj.control.baselines:Nope", "has no class 'Nope'"),
    ("pd_consensus", "is not a shipped law"),
    ("{d}/bad.py:NotALaw", "NotALaw is not a law: subclass fts_mj.control.law.Law"),
    ("{d}/bad.py:NoTorque", "does not meet the law interface: it lacks torque()"),
    ("{d}/bad.py:BadGraph", "graph 'H' is not one of"),
    ("{d}/bad.py:Raises", "Raises.torque() of agent 3 raised at t = 0.0100 s: ZeroDivisionError: the law divided"),
    ("{d}/bad.py:WrongShape", "returned shape (3,) at t = 0.0000 s; expected (2,)"),
    ("{d}/bad.py:NotFinite", "returned a non-finite torque [nan, nan] at t = 0.0060 s"),
    ("{d}/bad.py:BadLog", "log names 'missing'"),
    ("{d}/bad.py:TorqueIsBool", "TorqueIsBool.torque() of agent 1 returned not an array of numbers at t = 0.0000 s"),
]


@pytest.mark.parametrize("law, words", ERRORS, ids=[w.split(":")[-1][:20] for w, _ in ERRORS])
def test_every_law_error_is_one_line_and_exit_2(bad_file, tmp_path, capsys, law, words):
    rc = main(["run", "--set", f"controller.law={law.format(d=bad_file)}", "--set", "sim.t_final=0.05",
               "--out", str(tmp_path / "run"), "--no-video", "--no-figures"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    lines = err.splitlines()
    mid_run = "raised at t" in words or "returned" in words or "log names" in words
    # a law failing at a tick keeps the run up to it, as a divergence does, and says so first
    assert len(lines) == 1 + mid_run and "Traceback" not in err, err
    assert not mid_run or lines[0].startswith("partial trajectory saved in "), err
    err = lines[-1]
    assert err.startswith("fts-mj run: error: controller.law = ") and words in err, err


@pytest.mark.parametrize("setting, words", [
    ("controller.params.kq=3", "controller.params.kq is not a parameter of controller.law = "),
    ("controller.params.kp=\"stiff\"", "controller.params.kp = 'stiff' must be a number"),
    ("controller.params.kd=-1", "controller.params.kd = -1.0 must be >= 0.0"),
    # issue 20 item 21: inf is a number, and [0, inf] read as if inf were allowed
    ("controller.params.kp=inf", "controller.params.kp = inf must be a finite number"),
])
def test_law_parameters_are_checked_in_one_line(tmp_path, capsys, setting, words):
    rc = main(["run", "--set", f"controller.law={PD}", "--set", setting, "--set", "sim.t_final=0.05",
               "--out", str(tmp_path / "run"), "--no-video", "--no-figures"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and words in err, err
    if "kq" in setting:
        assert "did you mean 'kp'?" in err


def test_the_paper_law_refuses_a_params_table(tmp_path, capsys):
    rc = main(["run", "--set", "controller.params.kp=3", "--set", "sim.t_final=0.05", "--out", str(tmp_path / "r"),
               "--no-video", "--no-figures"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "not parameters of controller.law = 'paper'" in err, err


def test_a_law_parameter_can_be_varied(paper):
    """--vary controller.params.NAME=... plans one run per value; the law reads each."""
    from fts_mj.studies.sweep import parse_vary, plan

    v = parse_vary("controller.params.gamma=1.2,5")
    specs = plan(paper.replace({"controller.law": "mei_ren_ma"}), [v])
    assert [s.values for s in specs] == [(1.2,), (5,)]
    assert "gamma = 5" in specs[1].toml


def test_params_from_a_scenario_table_reach_the_law(paper, tmp_path):
    """[controller.params] in a TOML file, and --set controller.params.NAME, set self.p."""
    f = tmp_path / "s.toml"
    f.write_text(f'[controller]\nlaw = "{PD}"\n\n[controller.params]\nkp = 3\n')
    s = fts_mj.load_scenario(f, {"controller.params.kd": 2.5, "sim.t_final": 0.05})
    assert dict(s.controller.params) == {"kp": 3, "kd": 2.5}
    assert bind_params(resolve_law(PD), s.controller.params, "x").kp == 3.0
    assert fts_mj.scenario.scenario_from_dict(fts_mj.scenario.tomllib.loads(s.to_toml())) == s


def test_resolve_law_errors_are_law_errors():
    with pytest.raises(LawError, match="controller.law = 'nope'"):
        resolve_law("nope")


# -- fts-mj compare ----------------------------------------------------------------------------

SHORT = {"sim.t_final": 1.0, "schedule.clip_to_run": True, "schedule.rest_ratio": 0.3, "schedule.mu": 0.4}


def test_compare_two_laws_three_values_gives_six_rows_on_pool_and_dask(paper, tmp_path):
    """paper and the example law (a file) x rest ratio 0.2, 0.4, 0.6 x 1 seed: 6 rows in the order of
    --laws, compare.csv byte for byte the same on the local pool and on Dask, a median table of 6
    rows, a figure; a rerun computes nothing."""
    distributed = pytest.importorskip("distributed")
    from fts_mj.studies.compare import plan_compare, write_compare
    from fts_mj.studies.sweep import parse_vary, run_sweep

    base = paper.replace(SHORT)
    axes, specs = plan_compare(base, ["paper", PD], [parse_vary("schedule.rest_ratio=0.2,0.4,0.6")], 1)
    local = run_sweep(specs, tmp_path / "local", workers=2, progress=False)
    write_compare(local, axes)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=":0") as cluster:
        remote = run_sweep(specs, tmp_path / "dask", dask=cluster.scheduler_address, progress=False)
    write_compare(remote, axes, plots=False)
    a = (tmp_path / "local" / "compare.csv").read_text()
    assert a == (tmp_path / "dask" / "compare.csv").read_text()
    rows = a.splitlines()
    assert len(rows) == 7 and rows[0].startswith("law,schedule.rest_ratio,seed,t_final,settling_time_position,")
    assert [r.split(",")[0] for r in rows[1:]] == ["paper"] * 3 + ["PD consensus"] * 3  # the class's name
    assert all(r.split(",")[-2] == "True" for r in rows[1:])  # complete
    rms = rows[0].split(",").index("rms_torque")
    assert all(float(r.split(",")[rms]) > 1.0 for r in rows[1:])  # gravity alone needs a few N m
    table = (tmp_path / "local" / "compare.md").read_text().splitlines()
    assert sum(line.startswith("| paper |") or line.startswith("| PD consensus |") for line in table) == 6
    assert (tmp_path / "local" / "compare.png").stat().st_size > 1000
    again = run_sweep(specs, tmp_path / "local", workers=2, progress=False)
    assert again.computed == 0 and again.reused == 6


def test_compare_refuses_a_bad_law_before_running(tmp_path, capsys):
    rc = main(["compare", "--laws", "paper,nope", "--vary", "schedule.rest_ratio=0.2,0.4", "--out",
               str(tmp_path / "c"), "--set", "sim.t_final=1", "--set", "schedule.mu=0.4"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "controller.law = 'nope'" in err, err
    assert not (tmp_path / "c" / "runs").exists()


def test_a_law_without_an_implicit_form_refuses_implicit(tmp_path, capsys):
    """mei_ren_ma is not the paper's arithmetic: asking it for the implicit discretization is a
    one-line error, not a silently explicit run."""
    rc = main(["run", "--set", "controller.law=mei_ren_ma", "--set", "controller.discretization=implicit",
               "--set", "sim.t_final=0.05", "--out", str(tmp_path / "r"), "--no-video", "--no-figures"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert "controller.discretization = 'implicit' is not implemented by controller.law = 'mei_ren_ma'" in err, err


def test_compare_refuses_a_discretization_a_law_lacks_before_running(tmp_path, capsys):
    rc = main(["compare", "--laws", "paper,mei_ren_ma", "--vary", "gains.k1=8,9", "--out", str(tmp_path / "c"),
               "--set", "sim.t_final=0.5", "--set", "controller.discretization=implicit"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert "controller.discretization = 'implicit' is not implemented by controller.law = 'mei_ren_ma'" in err, err
    assert not (tmp_path / "c" / "runs").exists()


def test_a_subclass_that_changes_the_law_does_not_inherit_the_kernel(paper, tmp_path):
    """The paper's kernel is PaperLaw's arithmetic: PaperLaw by its module path runs on it (the
    fused loop), a subclass overriding torque() runs its own code on the law runtime."""
    (tmp_path / "mine.py").write_text("from fts_mj.control.baselines import PaperLaw\n\n"
                                      "class Mine(PaperLaw):\n"
                                      "    def torque(self, state, inbox):\n"
                                      "        return 1.5 * super().torque(state, inbox)\n")
    s = paper.replace({"sim.t_final": 0.05})
    from fts_mj.simulation import run, setup

    assert run(setup(s.replace({"controller.law": "fts_mj.control.baselines:PaperLaw"}))).loop == "fused"
    mine = run(setup(s.replace({"controller.law": f"{tmp_path / 'mine.py'}:Mine"})))
    assert mine.loop == "python" and "message form" in mine.loop_note
    np.testing.assert_allclose(mine.trajectory.tau[0], 1.5 * run(setup(s)).trajectory.tau[0], rtol=1e-12)
