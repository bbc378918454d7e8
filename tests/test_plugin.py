"""Plug-in laws in the array form (fts_mj.control.plugin): compiled inside the step, the same
numbers as the same functions on the Python runtime (every message through the gate), under
loss, delay, held data and sensor noise; a law numba refuses runs in Python and says why."""
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest

import fts_mj
from fts_mj.fused import FusedLoopWarning
from fts_mj.simulation import run, setup

ROOT = Path(__file__).resolve().parent.parent
PD = f"{ROOT / 'examples' / 'pd_consensus.py'}:PDConsensus"
LAWS = {"pd": PD, "mei_ren_ma": "mei_ren_ma", "linear": "linear"}
FEATURES = {
    "plain": {},
    "loss": {"links.loss": "bernoulli", "links.loss_rate": 0.3},
    "delay": {"links.delay": "constant", "links.delay_min": 0.001},
    "hold": {"links.stale": "hold", "links.loss": "bernoulli", "links.loss_rate": 0.3},
    "noise": {"sensor.position_noise": 1e-4, "sensor.velocity": "difference"},
}


def _run(scenario):
    with warnings.catch_warnings():
        warnings.simplefilter("error", FusedLoopWarning)  # a compiled law must not fall back
        return run(setup(scenario))


@pytest.mark.parametrize("feature", list(FEATURES))
@pytest.mark.parametrize("law", list(LAWS))
def test_a_compiled_law_equals_its_python_runtime(paper, law, feature):
    """The law compiled in the fused step and the same functions on the per-agent Python runtime
    (messages routed through the gate, inboxes built from them) give the same trajectory: x, ẋ,
    τ, v̂, s and the law's logged rows bitwise (the same arithmetic, in the same order), over
    0.3 s with a rest from 0.1 to 0.2 s."""
    s = paper.replace({"controller.law": LAWS[law], "sim.t_final": 0.3, "schedule.rest_intervals": [[0.1, 0.2]],
                       **FEATURES[feature]})
    comp = _run(s)
    ref = run(setup(s.replace({"controller.implementation": "reference"})))
    assert comp.loop == "fused" and comp.loop_note is None and comp.complete
    assert ref.loop == "python" and ref.complete
    for name in ("x", "xd", "tau", "vhat", "s"):
        a, b = getattr(comp.trajectory, name), getattr(ref.trajectory, name)
        assert (a is None) == (b is None), name
        if a is not None:
            np.testing.assert_array_equal(a, b, err_msg=name)
    logged = comp.trajectory.law or {}
    assert logged.keys() == (ref.trajectory.law or {}).keys()
    for key in logged:
        np.testing.assert_array_equal(comp.trajectory.law[key], ref.trajectory.law[key], err_msg=key)
    assert np.abs(comp.trajectory.tau).max() > 1.0  # a run that did something


def test_the_python_loop_runs_the_same_compiled_stage(paper):
    """loop = "python" calls the compiled law stage tick by tick from Python: bitwise the fused run."""
    s = paper.replace({"controller.law": "mei_ren_ma", "sim.t_final": 0.2, **FEATURES["hold"]})
    a, b = run(setup(s)), run(setup(s), loop="python")
    assert (a.loop, b.loop) == ("fused", "python")
    np.testing.assert_array_equal(a.trajectory.x, b.trajectory.x)
    np.testing.assert_array_equal(a.trajectory.law["law_xr_dot"], b.trajectory.law["law_xr_dot"])


def test_the_pd_example_keeps_the_numbers_of_its_message_form(paper, tmp_path):
    """The README's PD law in the array form gives bitwise the trajectory of the same law in the
    message form (a copy of the earlier example, on the Python runtime) under loss and delay."""
    (tmp_path / "pd_messages.py").write_text(textwrap.dedent('''
        import numpy as np
        from fts_mj.control.law import Exchange, Law, Param

        class PD(Law):
            exchanges = (Exchange("G"),)
            params = {"kp": Param(20.0), "kd": Param(10.0)}
            log = ("u",)
            def setup(self):
                self.u = np.zeros(self.agent.dof)
            def send(self, exchange, state, inbox):
                return {"x": state.x, "xd": state.xd}
            def torque(self, state, inbox):
                u = np.zeros(self.agent.dof)
                for m in inbox[0]:
                    a = self.agent.weights[m.sender]
                    u -= a * (self.p.kp * (state.x - m.payload["x"]) + self.p.kd * (state.xd - m.payload["xd"]))
                self.u = u
                return state.M @ u + state.h
    '''))
    s = paper.replace({"sim.t_final": 0.3, "links.loss": "bernoulli", "links.loss_rate": 0.3,
                       "links.delay": "constant", "links.delay_min": 0.001})
    new = _run(s.replace({"controller.law": PD}))
    old = run(setup(s.replace({"controller.law": f"{tmp_path / 'pd_messages.py'}:PD"})))
    assert old.loop == "python" and "message form" in old.loop_note
    np.testing.assert_array_equal(new.trajectory.x, old.trajectory.x)
    np.testing.assert_array_equal(new.trajectory.law["law_u"], old.trajectory.law["law_u"])


REFUSED = textwrap.dedent('''
    import numpy as np
    from fts_mj.control.law import ArrayLaw, Exchange

    class Dicty(ArrayLaw):
        """PD on x alone, its gains looked up in a dict keyed by an id and by a name: a dict numba
        cannot type (its keys are an int and a str)."""
        exchanges = (Exchange("G", payload=("x",)),)

        @staticmethod
        def send(k, me, mem, inbox, p, out):
            out[0] = me.x

        @staticmethod
        def torque(me, mem, inbox, p):
            gains = {}
            gains[me.id] = 20.0
            gains["damping"] = 10.0
            m = inbox[0]
            u = -gains["damping"] * me.xd
            for d in range(m.used.shape[0]):
                if m.used[d]:
                    u -= m.a[d] * 20.0 * (me.x - m.payload[d, 0])
            return me.M @ u + me.h
''')


def test_a_law_numba_refuses_runs_on_the_python_runtime_and_says_why_in_one_line(paper, tmp_path):
    """A law whose torque builds a dict numba cannot type runs on the Python runtime: the run
    warns once (FusedLoopWarning) and records in loop_note and metrics, in one line, that numba
    refused it and where (the law's file and line); its numbers are the reference run's."""
    path = tmp_path / "dicty.py"
    path.write_text(REFUSED)
    s = paper.replace({"controller.law": f"{path}:Dicty", "sim.t_final": 0.2})
    with pytest.warns(FusedLoopWarning) as rec:
        r = fts_mj.simulate(s)
    note = r.metrics["loop_note"]
    assert r.metrics["loop"] == "python" and r.complete
    assert "\n" not in note and "numba refused Dicty" in note, note
    line = next(n for n, ln in enumerate(REFUSED.splitlines(), 1) if 'gains["damping"] = 10.0' in ln)
    assert f"{path}:{line}" in note and 'gains["damping"] = 10.0' in note, note
    assert sum("numba refused Dicty" in str(w.message) for w in rec) == 1
    ref = fts_mj.simulate(s.replace({"controller.implementation": "reference"}))
    np.testing.assert_array_equal(r.trajectory.x, ref.trajectory.x)


def test_a_compiled_law_is_cached_per_law_file(paper, tmp_path):
    """The compiled stage and chunk are cached on disk under a digest of the law's file: the same
    file gives the same digest in another process, an edit of it another digest."""
    import subprocess
    import sys

    from fts_mj.control.law import resolve_law
    from fts_mj.control.plugin import _digest

    path = tmp_path / "pd.py"
    path.write_text((ROOT / "examples" / "pd_consensus.py").read_text())
    here = _digest(resolve_law(f"{path}:PDConsensus"))
    code = (f"from fts_mj.control.law import resolve_law; from fts_mj.control.plugin import _digest; "
            f"print(_digest(resolve_law({str(path) + ':PDConsensus'!r})))")
    there = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert there == here
    path.write_text(path.read_text().replace("kp = 20.0", "kp = 20.0  # edited"))
    path.write_text(path.read_text() + "\n# edited\n")
    assert _digest(resolve_law(f"{path}:PDConsensus")) != here


DIVIDES = textwrap.dedent('''
    from fts_mj.control.law import ArrayLaw, Exchange

    class DivZero(ArrayLaw):
        exchanges = (Exchange("G", payload=("x",)),)

        @staticmethod
        def send(k, me, mem, inbox, p, out):
            out[0] = me.x

        @staticmethod
        def torque(me, mem, inbox, p):
            tau = me.h.copy()
            if me.t >= 0.01 and me.id == 3:
                tau[0] = tau[0] / (me.x[0] - me.x[0])  # a float division by zero
            return tau
''')


def test_a_compiled_law_dividing_by_zero_stops_the_run_where_it_divided(paper, tmp_path):
    """The law's stage is compiled with numba's "python" error model, apart from the chunk
    (which takes "numpy"): a float division by zero in the law's code raises ZeroDivisionError
    at that tick, and the run stops there with a one-line LawError, instead of running on with
    an inf torque clipped or caught later."""
    path = tmp_path / "divides.py"
    path.write_text(DIVIDES)
    s = paper.replace({"controller.law": f"{path}:DivZero", "sim.t_final": 0.1, "schedule.clip_to_run": True})
    r = _run(s)
    assert r.loop == "fused" and not r.complete
    assert "DivZero's compiled code raised at t = 0.0100 s: ZeroDivisionError" in str(r.error), r.error
    assert r.steps_done == 10
