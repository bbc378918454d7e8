"""A fast first run: the fused loop compiles only the stages a run uses, keeps the compile out
of the loop's time (``compile_s``), and a second process loads everything from numba's cache.

The cold checks run in a subprocess with a fresh ``NUMBA_CACHE_DIR`` (numba then ignores the
``__pycache__`` folders), which records every function numba compiles."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fts_mj.fused import OPTIONAL, chunk_for, stages_of

ROOT = Path(__file__).resolve().parent.parent

# a short paper run in a fresh process: the functions numba compiled, the Run's timings
PROBE = r"""
import json, sys
from numba.core import event
rec = event.RecordingListener()
event.register("numba:compile", rec)
import fts_mj
from fts_mj.simulation import run, setup
over = json.loads(sys.argv[1])
sc = fts_mj.load_scenario().replace({"sim.t_final": 0.05, "schedule.clip_to_run": True, **over})
r = run(setup(sc))
every = [e.data["dispatcher"].py_func.__qualname__ for _, e in rec.buffer if e.is_start and "dispatcher" in e.data]
names = sorted(set(every))
print(json.dumps({"compiled": names, "times": {n: every.count(n) for n in names}, "compile_s": r.compile_s, "wall_time_s": r.wall_time_s, "loop": r.loop,
                  "stages": sorted(r.stages)}))
"""


def _probe(cache: Path, over: dict | None = None) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", PROBE, json.dumps(over or {})], env=env, capture_output=True,
                         text=True, timeout=1800, check=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_paper_run_compiles_only_its_stages_then_loads_from_cache(tmp_path):
    cold = _probe(tmp_path)
    assert cold["loop"] == "fused" and cold["stages"] == []
    compiled = " ".join(cold["compiled"])
    # the optional stages' functions are not compiled on the paper's path...
    for absent in ("solve", "_implicit_agent", "residual", "sense", "printed_gravity", "dynamics_terms", "ages"):
        assert absent not in cold["compiled"], f"{absent} compiled for the paper's run"
    assert not any(n.startswith("dynamics_") or n == "dynamics" for n in cold["compiled"])
    # ...nor numba's shape-mismatch message of an array-to-array assignment (string formatting)
    assert "raise_with_shape_context" not in compiled
    assert any(n.startswith("_chunk_") for n in cold["compiled"])
    # each of the chunk's own stages is compiled once, for one signature (a sum begun at the
    # literal 0 once had numba compile each physics half a second time, for Literal[int](0))
    # the law's kernel and stage are inlined into the chunk, not compiled as functions of their own
    assert not any(n.startswith(("tick", "law_tick")) for n in cold["compiled"]), cold["compiled"]
    own = {n: c for n, c in cold["times"].items() if n.endswith("_plain")}
    assert any(n.startswith("physics_first_") for n in own) and set(own.values()) == {1}, own
    # the compile is reported apart, and the loop's time does not hold it (0.05 s of physics)
    assert cold["compile_s"] > 1.0
    assert cold["wall_time_s"] < cold["compile_s"] / 4
    warm = _probe(tmp_path)  # a second process, the same cache: nothing is compiled
    assert warm["compiled"] == []
    assert warm["compile_s"] < cold["compile_s"] / 4
    # other values of the same stages (gains, log spacing, a torque limit, lossy links) are the
    # same types: loaded, not compiled again
    other = _probe(tmp_path, {"gains.k1": 10, "sim.log_every": 5, "actuator.torque_limit": 500.0,
                              "links.loss": "bernoulli", "links.loss_rate": 0.2, "network.n_agents": 6,
                              "network.topology": "ring", "initial.x": "random", "initial.xd": "random"})
    assert other["compiled"] == [] and other["stages"] == []


def test_an_optional_stage_compiles_with_its_run(tmp_path):
    r = _probe(tmp_path, {"controller.discretization": "implicit"})
    assert r["stages"] == ["implicit"]
    assert "_implicit_agent" in r["compiled"]  # the solver (its small functions are inlined into it)
    assert any(n.startswith("_chunk_") and n.endswith("_implicit") for n in r["compiled"])
    assert "sense" not in r["compiled"]


def test_stages_of_a_run():
    from fts_mj.fused import Steps

    cfg = Steps(10, 1, 10, 1, 1e-3, 1e6, False, True, False, False, False, False)
    assert stages_of(cfg, printed=False, implicit=False) == frozenset()
    sensed = cfg._replace(sensed=True, aged=True)
    assert stages_of(sensed, printed=True, implicit=True) == {"sense", "dynamics", "aged", "printed", "implicit"}
    assert stages_of(cfg._replace(nominal=True), printed=False, implicit=False) == {"dynamics", "nominal"}


def test_chunk_for_refuses_an_unknown_stage_and_keeps_one_dispatcher_per_set():
    with pytest.raises(ValueError, match="unknown stages.*'video'"):
        chunk_for(frozenset({"video"}))
    assert chunk_for(frozenset({"implicit"})) is chunk_for(frozenset({"implicit"}))
    assert chunk_for(frozenset()) is not chunk_for(frozenset({"implicit"}))
    assert set(OPTIONAL) == {"sense", "dynamics", "nominal", "printed", "aged", "implicit"}


def test_one_chunk_for_serial_threaded_and_plugin_chunks():
    """The paper's serial and threaded chunks and a plug-in law's come from the one builder, one
    dispatcher per (stages, law, threaded), each under a cache name of its own."""
    from fts_mj.control.plugin import log_extras

    serial, par = chunk_for(frozenset()), chunk_for(frozenset(), threaded=True)
    assert serial is not par and par is chunk_for(frozenset(), threaded=True)
    fake = (log_extras, "0123abcd")  # any compiled function stands for the stage: nothing is compiled here
    plug = chunk_for(frozenset({"aged"}), fake)
    assert plug is chunk_for(frozenset({"aged"}), fake) and plug is not chunk_for(frozenset({"aged"}))
    names = {c.py_func.__qualname__ for c in (serial, par, plug)}
    assert len(names) == 3 and all(n.startswith("_chunk_") for n in names)
    assert plug.py_func.__globals__["law_tick"] is log_extras
    assert "_threaded" in par.py_func.__qualname__ and "_law_0123abcd" in plug.py_func.__qualname__
    with pytest.raises(ValueError, match="plug-in law's chunk is serial"):
        chunk_for(frozenset(), fake, threaded=True)


def test_the_profile_and_the_bench_time_the_law_stage_the_chunk_inlines():
    """The serial chunk's law stage is fts_mj.fused.paper_stage's, with the implicit solver only
    in the implicit chunk, and the bench's law loop is built on that same stage: what they
    report is the code the run runs."""
    import inspect

    from fts_mj import fused
    from fts_mj.studies import bench

    for implicit in (False, True):
        chunk = chunk_for(frozenset({"implicit"}) if implicit else frozenset())
        stage = fused.paper_stage(implicit)
        assert chunk.py_func.__globals__["law_tick"] is stage
        assert inspect.getclosurevars(bench._ticks(implicit).py_func).nonlocals["stage"] is stage
    explicit = fused.paper_stage(False).py_func.__globals__["tick"].py_func.__globals__["_implicit_agent"]
    implicit = fused.paper_stage(True).py_func.__globals__["tick"].py_func.__globals__["_implicit_agent"]
    from fts_mj.control import compiled

    assert implicit is compiled._implicit_agent and explicit is not compiled._implicit_agent


def test_warmup_compiles_the_paper_path(capsys):
    from fts_mj.cli import main

    assert main(["warmup", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    (row,) = out["rows"]
    assert row["loop"] == "fused" and row["stages"] == [] and row["compile_s"] >= 0.0
    assert out["cache"]


def test_a_command_imports_its_own_module_only():
    code = ("import sys; from fts_mj.cli import main; main(['keys', '--section', 'gains']); "
            "print(sorted(m for m in sys.modules if m.startswith('fts_mj.cli.') or m in "
            "('fts_mj.studies.bench', 'matplotlib', 'dm_control')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}).stdout.strip().splitlines()[-1]
    assert out == "['fts_mj.cli.keys']"


def test_the_kernel_is_inlined_where_the_law_stage_lands_not_into_the_stage_first():
    """numba's inline cost model of the paper's kernel (fts_mj.fused._not_into): the kernel is
    not inlined into the law stage's own IR (the stage is inlined small, and the kernel once,
    into the chunk), and is inlined into any other caller."""
    from types import SimpleNamespace

    from fts_mj import fused

    for implicit, tag in ((False, "explicit"), (True, "implicit")):
        kernel = fused.paper_stage(implicit).py_func.__globals__["tick"]
        model = kernel.targetoptions["inline"]
        ir_of = lambda name: SimpleNamespace(func_id=SimpleNamespace(func_qualname=name))  # noqa: E731
        assert model(None, ir_of(f"law_tick_{tag}"), None) is False
        assert model(None, ir_of("_chunk_0123_plain"), None) is True
