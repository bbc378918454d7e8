"""Where a cold first run's compile goes: numba's passes over the paper's fused chunk, and the
part of the whole compile spent in LLVM's own (C++) code.

:func:`compile_profile` compiles the paper's chunk in a fresh process with an empty
``NUMBA_CACHE_DIR`` (as on a fresh install), once at numba's default optimization level and
once at ``NUMBA_OPT=0``, and reports, for each, numba's pipeline times of the chunk grouped by
what they do, the compiles nested in them (the stages the chunk calls, compiled while it is
typed) and the seconds spent inside llvmlite's calls into LLVM (its optimization passes and
its machine code generation, for every function compiled). A chunk compiled at
``NUMBA_OPT=0`` cannot be cached (numba warns; it holds dynamic globals there), which does not
matter to a measurement made once. ``fts-mj bench --profile`` does not include it; the results
group ``profile`` does (``python -m fts_mj.studies.numbers --write --only profile``).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

# numba's nopython pipeline passes of a function, by what they do (a pass not named here is
# counted in "other"): name fragments of numba's pass names ("10_inline_inlinables", ...)
PHASES = (("inline", ("inline_inlinables",)),
          ("typing", ("nopython_type_inference",)),
          ("lowering", ("native_lowering",)))

# the child: a paper run of ten steps (as fts-mj warmup runs it) on the empty cache it is given,
# with llvmlite's calls into LLVM timed and numba's compile events recorded
_PROBE = r"""
import json, sys, time, warnings
from llvmlite.binding import ffi
spent = [0.0]
call = ffi._lib_fn_wrapper.__call__
def timed(self, *a, **k):
    t = time.perf_counter()
    try:
        return call(self, *a, **k)
    finally:
        spent[0] += time.perf_counter() - t
ffi._lib_fn_wrapper.__call__ = timed
from numba.core import event

class Chunk(event.Listener):
    # the chunk's compile (its events enclose those of what it compiles), the compiles that are
    # its direct children (a callee is compiled as its call is typed), and LLVM's seconds inside
    def __init__(self):
        self.open, self.dispatcher, self.nested, self.count, self.llvm = [], None, 0.0, 0, 0.0
    def on_start(self, e):
        self.open.append((e.data["dispatcher"], time.perf_counter(), spent[0]))
    def on_end(self, e):
        d, began, llvm = self.open.pop()
        if d.py_func.__qualname__.startswith("_chunk_"):
            self.dispatcher, self.llvm = d, spent[0] - llvm
        elif self.open and self.open[-1][0].py_func.__qualname__.startswith("_chunk_"):
            self.nested += time.perf_counter() - began
            self.count += 1

rec = Chunk()
event.register("numba:compile", rec)
import fts_mj
from fts_mj.simulation import run, setup
warnings.simplefilter("ignore")
base = fts_mj.load_scenario()
st = setup(base.replace({"sim.t_final": 10 * base.sim.dt, "schedule.clip_to_run": True}))
r = run(st)
assert r.loop == "fused", r.loop_note
# the compiled loop afterwards: 1 s of the paper's run, the chunk compiled already
sec = run(setup(base.replace({"sim.t_final": 1.0, "schedule.clip_to_run": True})))
chunk = rec.dispatcher
times = chunk.get_metadata(chunk.signatures[0])["pipeline_times"]["nopython"]
print(json.dumps({"compile_s": r.compile_s, "llvm_s": rec.llvm, "nested_s": rec.nested, "nested": rec.count,
                  "step_us": sec.wall_time_s / sec.steps_done * 1e6,
                  "passes": {k: v.init + v.run + v.finalize for k, v in times.items()}}))
"""


def _probe(opt: int | None) -> dict:
    """One cold compile of the paper's chunk in a child process (``opt``: NUMBA_OPT, None =
    numba's default): the child's figures, the chunk's passes grouped by :data:`PHASES`."""
    with tempfile.TemporaryDirectory(prefix="fts_mj_compile.") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        env.pop("NUMBA_OPT", None)
        if opt is not None:
            env["NUMBA_OPT"] = str(opt)
        out = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=1800)
    if out.returncode != 0:
        raise RuntimeError(f"the compile probe failed (NUMBA_OPT={opt}): {out.stderr.strip().splitlines()[-1:]}")
    got = json.loads(out.stdout.strip().splitlines()[-1])
    passes = got.pop("passes")
    phases = {name: sum(v for k, v in passes.items() if any(f in k for f in frags)) for name, frags in PHASES}
    phases["other"] = sum(passes.values()) - sum(phases.values())
    return {**got, "chunk_s": sum(passes.values()), "phases": phases}


def compile_profile() -> dict:
    """The cold compile of the paper's fused chunk, in seconds of wall time on this machine:
    ``default`` and ``opt0`` (``NUMBA_OPT=0``), each with ``compile_s`` (the run's own),
    ``chunk_s`` (numba's passes over the chunk, the compiles nested in them included),
    ``phases`` (``inline``: numba's inlining of the ``inline=`` callees, the law's kernel, which
    runs numba's untyped pipeline on each callee and copies its IR; ``typing``: type inference,
    which compiles the stages the chunk calls; ``lowering``: numba's lowering to LLVM IR with
    LLVM's optimization and machine code; ``other``), ``nested_s`` and ``nested`` (the seconds
    and number of the functions compiled as the chunk's direct callees: its stages),
    ``llvm_s`` (the seconds inside LLVM's own code while the chunk compiles, its stages' too)
    and ``step_us`` (the paper's closed-loop step afterwards [us], from 1 s of its run); with
    the load average before the probes, the cores and numba's version."""
    import numba

    load = os.getloadavg()[0]  # before the probes, which load the machine themselves
    out = {"default": _probe(None), "opt0": _probe(0)}
    out.update(load_average=load, cpus=os.cpu_count(), numba=numba.__version__)
    return out


if __name__ == "__main__":
    print(json.dumps(compile_profile(), indent=2))
