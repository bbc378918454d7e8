"""Fill numba's cache before the first real run: `fts-mj warmup` (a Docker image's build step, a
cluster worker's start-up, a CI job's first command).

numba compiles the fused loop the first time a run needs it and keeps the machine code in its
cache (``NUMBA_CACHE_DIR`` when set, else the ``__pycache__`` folders beside the package's
files). :func:`warmup` runs each scenario for a few steps, which compiles (or loads) the chunk
of exactly the optional stages that scenario uses (:func:`fts_mj.fused.chunk_for`); a later run
of any scenario with the same stages loads it in a fraction of a second.
"""
from __future__ import annotations

# one scenario per optional stage of the compiled step (fts_mj.fused.OPTIONAL), and a compiled
# plug-in law's chunk: what `--all` compiles besides the paper's run
VARIANTS: tuple[tuple[str, dict], ...] = (
    ("paper's run", {}),
    ("implicit law", {"controller.discretization": "implicit"}),
    ("sensors", {"sensor.position_noise": 1e-4}),
    ("nominal model", {"controller.model": "nominal", "plant.payload": 0.5}),
    ("delay or held data", {"links.delay": "constant", "links.delay_min": 0.001}),
    ("printed gravity", {"plant.gravity": "paper"}),
    ("plug-in law", {"controller.law": "mei_ren_ma"}),  # a compiled array-form law's own chunk
)


def cache_dir() -> str:
    """Where numba keeps the compiled code: ``NUMBA_CACHE_DIR``, or the package's ``__pycache__``."""
    from numba.core import config

    return config.CACHE_DIR or "the __pycache__ folders beside fts_mj's files"


def warmup(scenarios) -> list[dict]:
    """Run each ``(name, Scenario)`` of ``scenarios`` for 10 steps: one row per scenario with
    ``name``, the ``loop`` it took, the optional ``stages`` its chunk has (a list; none is the
    paper's path), ``compile_s`` [s] (numba's compile, or its load from the cache when it was
    warm already) and ``total_s`` [s] (setup included)."""
    import time
    import warnings

    from fts_mj.simulation import run, setup

    rows = []
    for name, scenario in scenarios:
        short = scenario.replace({"sim.t_final": 10 * scenario.sim.dt, "schedule.clip_to_run": True})
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a short run is outside the theory; not news here
            st = setup(short)
            r = run(st)
        stages = sorted(r.stages) if r.stages is not None else None
        rows.append({"name": name, "loop": r.loop, "stages": stages, "compile_s": r.compile_s,
                     "total_s": time.perf_counter() - t0})
    return rows
