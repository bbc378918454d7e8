"""Inputs that used to reach the user as a traceback end in one line naming the value and
what is allowed (issue 20 items 6-11)."""
from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from fts_mj.media import glbackend

REPO = Path(__file__).resolve().parent.parent


# -- item 8: PYOPENGL_PLATFORM disagreeing with MUJOCO_GL --------------------------------------------

def test_a_pyopengl_platform_other_than_the_backend_disables_rendering(monkeypatch):
    monkeypatch.setattr(glbackend, "problem", None)
    monkeypatch.setattr(glbackend, "hint", None)
    have = lambda name: f"lib{name}.so"  # noqa: E731  (every library installed)
    env = {"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "osmesa"}
    assert glbackend.choose(env, have) == "disable" and env["MUJOCO_GL"] == "disable"
    assert glbackend.problem == "MUJOCO_GL=egl but PYOPENGL_PLATFORM=osmesa"
    assert glbackend.hint == "unset PYOPENGL_PLATFORM, or set it to egl"
    env = {"PYOPENGL_PLATFORM": "osmesa"}  # MUJOCO_GL unset: the platform picks the backend
    assert glbackend.choose(env, have) == "osmesa" and glbackend.problem is None
    env = {"PYOPENGL_PLATFORM": " EGL "}  # normalised: dm_control compares it as it is
    assert glbackend.choose(env, have) == "egl" and env["PYOPENGL_PLATFORM"] == "egl"
    env = {"PYOPENGL_PLATFORM": "glx"}
    assert glbackend.choose(env, have) == "disable" and "glx" in glbackend.problem
    env = {"MUJOCO_GL": "glfw", "PYOPENGL_PLATFORM": "glx"}  # an on-screen choice of the user's: kept
    assert glbackend.choose(env, have) == "glfw"


def test_the_simulation_stack_imports_with_a_disagreeing_pyopengl_platform():
    """dm_control's EGL module raised an ImportError at import, taking simulation down."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "osmesa"}
    code = ("import fts_mj, os, dm_control.mjcf, mujoco; from fts_mj.media import glbackend; "
            "print(os.environ['MUJOCO_GL'], '|', glbackend.problem)")
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "disable | MUJOCO_GL=egl but PYOPENGL_PLATFORM=osmesa"


# -- item 11: the theory's formulas at extreme gains; a law's unsound Param ---------------------------

@pytest.mark.parametrize("over", [{"gains.k1": 1e200}, {"gains.k1": 1.7e308}, {"gains.k3": 1e300},
                                  {"gains.a": 1.7e308}, {f"gains.{k}": 1e300 for k in ("k1", "k2", "k3", "k4", "a", "y")},
                                  {"gains.k1": 1e300, "gains.k3": 1e-300}])
def test_the_theory_of_extreme_gains_is_numbers_not_an_exception(over):
    import math
    import warnings

    import fts_mj
    from fts_mj.analysis.theory import analyse

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the reference law at 1e300 gains overflows in numpy
        report = analyse(fts_mj.load_scenario(None, over)).as_dict()
    eps = report["epsilon_max_feasible"]
    assert eps is None or 0.0 <= eps <= 1.0


def test_l1_upper_is_the_smaller_root_without_overflow_or_cancellation():
    """(A − l1)(B − l1) = 1 at l1 = l1_upper, checked in exact rationals; as A grows the root
    tends to B − 1/A (the old form cancelled to 0 at k1 = 1e17 and overflowed at 1e200)."""
    from fractions import Fraction
    from types import SimpleNamespace

    from fts_mj.analysis.theory import l1_upper

    lam = 0.38
    for k1 in (8.0, 0.01, 1e5, 1e17, 1e200, 1e307):
        g = SimpleNamespace(k1=k1, k3=3.0, a=0.5, y=1.2)
        A, B = 2.0 * k1 * lam, 2.0 * 3.0 * lam + 2.0 * (0.5 + 1.2)
        l1 = l1_upper(lam, g)
        if k1 <= 1e5:  # the defining equation, to a few ulps of its terms
            residual = (Fraction(A) - Fraction(l1)) * (Fraction(B) - Fraction(l1)) - 1
            assert abs(float(residual)) < 1e-12 * max(A, B) ** 2
        else:  # the limit B − 1/A
            assert l1 == pytest.approx(B - 1.0 / A, rel=1e-15)


def test_theory_json_at_k1_1e200(capsys):
    import json

    from fts_mj.cli import main

    assert main(["theory", "--json", "--set", "gains.k1=1e200"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["epsilon_max_feasible"] == pytest.approx(out["epsilon_max_feasible"])  # a number (or null)


@pytest.mark.parametrize("decl, words", [('Param("abc", "a text", low=0.0)', "bounds apply to int or float"),
                                         ('Param(1.0, "x", low="0")', "low = '0' must be a number"),
                                         ('Param(1.0, "x", low=2.0, high=1.0)', "low = 2.0 is above high = 1.0")])
def test_a_law_declaring_unsound_bounds_is_refused_in_one_line(tmp_path, decl, words):
    from fts_mj.errors import LawError
    import fts_mj

    f = tmp_path / "badparam.py"
    f.write_text("from fts_mj.control.law import Exchange, Law, Param\n"
                 "class Bad(Law):\n"
                 "    exchanges = (Exchange('G'),)\n"
                 f"    params = {{'name': {decl}}}\n"
                 "    def send(self, exchange, state, inbox):\n        return {'x': state.x}\n"
                 "    def torque(self, state, inbox):\n        return state.h\n")
    with pytest.raises(LawError, match=words) as info:
        fts_mj.simulate(fts_mj.load_scenario(None, {"controller.law": f"{f}:Bad", "sim.t_final": 0.01}))
    assert "Bad.params['name']" in str(info.value) and "\n" not in str(info.value)


# -- item 9: an arm file whose <option> conflicts with the scene's -----------------------------------

@pytest.mark.parametrize("option, shown", [('gravity="0 0 -1"', "is [0.0, 0.0, -1.0] but the scene's is [0.0, 0.0, -9.8]"),
                                           ('integrator="RK4"', "is RK4 but the scene's is EULER")])
@pytest.mark.parametrize("command", ["export-model", "run"])
def test_an_arm_option_conflicting_with_the_scene_is_refused_by_run_and_export(tmp_path, capsys, option, shown, command):
    from fts_mj.cli import main

    arm = (REPO / "models" / "arm.xml").read_text().replace('<mujoco model="arm">', f'<mujoco model="arm"><option {option}/>')
    (tmp_path / "arm.xml").write_text(arm)
    out = tmp_path / ("scene.xml" if command == "export-model" else "r")
    extra = ["--no-video", "--no-figures", "--set", "sim.t_final=0.05"] if command == "run" else []
    assert main([command, "--set", f"model.arm={tmp_path / 'arm.xml'}", "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"<option {option.split('=')[0]}=...> {shown}" in err[0], err
    assert not out.exists()


def test_an_arm_option_equal_to_the_scenes_is_accepted():
    import fts_mj
    from fts_mj.model.scene import compose, compose_spec

    arm = (REPO / "models" / "arm.xml").read_text().replace('<mujoco model="arm">',
                                                             '<mujoco model="arm"><option gravity="0 0 -9.8" integrator="Euler"/>')
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "arm.xml").write_text(arm)
        sc = fts_mj.load_scenario(None, {"model.arm": str(Path(d) / "arm.xml")})
        compose(sc)
        compose_spec(sc)


# -- item 7: a worker that dies does not end the sweep ----------------------------------------------

LAW = """import os, signal
from pathlib import Path
from fts_mj.control.law import Exchange, Law, Param
class Die(Law):
    exchanges = (Exchange("G"),)
    params = {{"die": Param(0, "1: os._exit(3); 2: SIGKILL itself once (as kill -9 by a user)")}}
    def send(self, exchange, state, inbox):
        return {{"x": state.x, "xd": state.xd}}
    def torque(self, state, inbox):
        if self.p.die == 1:
            os._exit(3)
        marker = Path({marker!r})
        if self.p.die == 2 and not marker.exists():
            marker.write_text("killed once")
            os.kill(os.getpid(), signal.SIGKILL)
        return state.h
"""


def _die_specs(tmp_path, values: str):
    import fts_mj
    from fts_mj.studies.sweep import parse_vary, plan

    law = tmp_path / "die.py"
    law.write_text(LAW.format(marker=str(tmp_path / "killed")))
    base = fts_mj.load_scenario(None, {"controller.law": f"{law}:Die", "sim.t_final": 0.05})
    with warnings.catch_warnings():  # "every seed gives the same run": two seeds make two distinct runs all the same
        warnings.simplefilter("ignore", UserWarning)
        return plan(base, [parse_vary(f"controller.params.die={values}")], seeds=2)


def test_a_law_calling_os_exit_is_one_failed_record_and_the_others_complete(tmp_path):
    from fts_mj.studies.sweep import run_sweep

    specs = _die_specs(tmp_path, "0,1")
    result = run_sweep(specs, tmp_path / "s", workers=2, progress=False)
    assert result.computed == 4
    for spec in specs:
        rec = result.records[spec.key]
        assert rec["values"] == list(spec.values) and rec["seed"] == spec.seed
        if spec.values[0] == 1:
            assert rec["metrics"]["complete"] is False
            assert "its worker process died (exit status 3)" in rec["error"]
        else:
            assert rec["error"] is None and rec["metrics"]["complete"] is True
    assert len(list((tmp_path / "s" / "runs").glob("*.json"))) == 4  # the lost runs are records on disk too


def test_a_worker_killed_once_is_rerun_and_every_run_completes(tmp_path):
    """kill -9 on a pool worker: the runs in flight are rerun alone in a rebuilt pool."""
    from fts_mj.studies.sweep import run_sweep

    specs = _die_specs(tmp_path, "0,2")
    result = run_sweep(specs, tmp_path / "s", workers=2, progress=False)
    assert (tmp_path / "killed").exists()  # a worker was killed
    assert all(result.records[s.key]["error"] is None for s in specs), [result.records[s.key]["error"] for s in specs]


def test_a_pool_that_broke_between_two_submits_gives_a_failed_future_not_an_exception():
    """A worker that dies while the sweep submits its next run breaks the pool under the next
    submit (seen under load: the sweep raised BrokenProcessPool and lost every record). The
    submit now returns a failed future, which the sweep handles as it handles the runs in flight."""
    import os
    from concurrent.futures.process import BrokenProcessPool

    from fts_mj.studies.sweep import LocalPool

    pool = LocalPool(1)
    try:
        first = pool.submit(os._exit, 3)
        assert isinstance(first.exception(timeout=120), BrokenProcessPool)
        second = pool.submit(os._exit, 0)  # the pool is broken already
        assert isinstance(second.exception(timeout=5), BrokenProcessPool)
        assert "its worker process died" in pool.lost(second)
    finally:
        pool.close()


def test_dask_killed_worker_is_a_failed_record(tmp_path):
    distributed = pytest.importorskip("distributed")
    import dask

    from fts_mj.studies.sweep import run_sweep

    specs = _die_specs(tmp_path, "0,1")[1:3]  # die=0 seed 1, die=1 seed 0
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), \
            distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        result = run_sweep(specs, tmp_path / "s", dask=cluster.scheduler_address, progress=False)
    ok, dead = (result.records[s.key] for s in specs)
    assert ok["error"] is None
    assert "KilledWorker" in dead["error"] and dead["values"] == [1] and dead["seed"] == 0


# -- item 6: every allocation that scales with a user's number is checked before it is made ---------

def test_per_step_tables_are_counted_before_the_schedule_is_built(paper, monkeypatch):
    """t_final = 1e7 s with log_every = 1e5 logs 1e5 rows (a few MiB) but steps 1e10 times:
    the fused loop's delivery table (74.5 GiB) was allocated past the log-only check."""
    import fts_mj.simulation as sim
    from fts_mj.errors import ScenarioError

    def never(*a, **k):
        raise AssertionError("the schedule was built before the memory check")

    monkeypatch.setattr(sim, "available_memory", lambda: 64 * 2**30)
    monkeypatch.setattr(sim, "run_schedule", never)
    s = paper.replace({"sim.t_final": 1e7, "sim.log_every": 100000})
    assert sim.log_bytes(s, n_links=16) < 2**30 < sim.table_bytes(s, n_links=16)
    with pytest.raises(ScenarioError, match=r"tables of 1e\+10 steps: 177 GiB.*shorten sim.t_final .* or raise sim.dt"):
        sim.setup(s)


def test_table_bytes_grow_with_the_links_models(paper):
    from fts_mj.simulation import table_bytes

    s = paper.replace({"sim.t_final": 1.0})  # 1000 steps
    assert table_bytes(s, n_links=16) == 1000 * 19
    lossy = s.replace({"links.loss": "bernoulli", "links.loss_rate": 0.1})
    assert table_bytes(lossy, n_links=16) == 1000 * (19 + 32 + 5 * 16)
    delayed = s.replace({"links.delay": "constant", "links.delay_min": 0.01})
    assert table_bytes(delayed, n_links=16) == 1000 * (19 + 32 + 5 * 16 + 50 * 16)


def test_n_agents_is_bounded_before_any_matrix_is_built():
    import fts_mj
    from fts_mj.errors import ScenarioError
    from fts_mj.scenario import MAX_AGENTS

    with pytest.raises(ScenarioError, match=f"network.n_agents' must be an integer from 1 to {MAX_AGENTS}.*got 1000000000"):
        fts_mj.load_scenario(None, {"network.n_agents": 10**9, "initial.x": "random", "initial.xd": "random"})


@pytest.mark.parametrize("argv, words", [
    (["run", "--dpi", "100000", "--no-video"], "expected an integer from 1 to 1200 dots per inch, got '100000'"),
    (["sweep", "--vary", "gains.k1=6,8", "--out", "OUT", "--dpi", "0"], "expected an integer from 1 to 1200"),
    (["dynamics", "--states", "100000000000", "--out", "OUT"], "--states must be from 1 to 1000000, got 100000000000"),
    (["video", "--out", "OUT.mp4", "--width", "100000", "--height", "100000"], "width and height are at most 8192"),
    (["snapshot", "--t", "0", "--out", "OUT.png", "--width", "8194"], "at most 8192 pixels"),
])
def test_sizes_that_scale_an_allocation_are_refused_in_one_line(tmp_path, capsys, argv, words):
    from fts_mj.cli import main

    argv = [a.replace("OUT", str(tmp_path / "o")) for a in argv]
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own refusal of an option's type
        rc = exc.code
    assert rc == 2
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if "usage:" not in ln and not ln.startswith(" ")]
    assert len(err) == 1 and words in err[0], err
    assert not (tmp_path / "o").exists()
