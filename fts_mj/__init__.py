"""fts-mj: a MuJoCo testbed for finite-time synchronization of multi-manipulator systems
under aperiodically intermittent communication.

The public API (``dir(fts_mj)`` lists it):

- ``load_scenario(path=None, overrides=None)``: a :class:`Scenario` (the paper's by default);
  ``scenario.replace({...})`` a changed copy; ``parse_override("k=v")``.
- ``simulate(scenario)``: one run, a :class:`Result` (``.trajectory``, a :class:`Trajectory`;
  ``.metrics``, a dict).
- ``sweep(vary, ...)``, ``compare(laws, vary, ...)``, ``study(path, ...)``: many runs, planned,
  run on a pool and resumed from ``out``, as the CLI's ``sweep``, ``compare`` and ``study``;
  each returns ``(table, records)``: a pandas DataFrame (the CSV's rows) and the record files.
- errors: :class:`FtsMjError` and its kinds; warnings: :class:`TheoryWarning`,
  :class:`ReferencePathWarning`.
"""

import sys as _sys

# In the `fts-mj` process (the console script, or python -m fts_mj), Ctrl-C and SIGTERM are
# held back from the first line on, through the imports of the start-up (fts_mj.interrupts:
# one landing inside an extension's initialisation is not a KeyboardInterrupt any more);
# fts_mj.cli.main ends the hold once it is ready to report "interrupted". A library import
# is left alone.
# a spawned pool worker is given its parent's argv and imports the parent's script before it
# knows its parent (multiprocessing.parent_process() is still None then): its spawn_main
# module is the sign it is not the CLI
if _sys.argv[:1] and (_sys.argv[0].rsplit("/", 1)[-1] == "fts-mj"
                      or _sys.argv[0] == "-m" and "fts_mj" in getattr(_sys, "orig_argv", ())) \
        and "multiprocessing.spawn" not in _sys.modules and "__mp_main__" not in _sys.modules:
    from fts_mj import interrupts as _interrupts

    _interrupts.hold()
    from fts_mj.runfolder import handle_sigterm as _handle_sigterm

    _handle_sigterm()  # SIGTERM ends the command like Ctrl-C (its cleanup runs) ...
    _interrupts.hold()  # ... and is held back too

# Off-screen rendering must be chosen before mujoco or dm_control is imported; EGL works on
# CPU-only machines through Mesa, OSMesa where libEGL is missing (see media/glbackend.py).
from fts_mj.media import glbackend as _glbackend  # noqa: E402

_glbackend.choose()

from fts_mj.errors import DivergenceError, FtsMjError, GraphError, ModelError, OutputError, ScenarioError, ScheduleError, TheoryWarning, ReferencePathWarning  # noqa: E402
from fts_mj.version import __version__  # noqa: E402

# the simulation stack (mujoco, numba: about a second to import) is loaded on first use, so
# that `fts-mj --version`, `--help` and `keys` answer at once; the scenario schema too
# (numpy, half a second on a loaded machine), so that the CLI's entry point holds Ctrl-C
# back (fts_mj.interrupts) before anything heavy is imported
_LAZY = {"simulate": "fts_mj.api", "Result": "fts_mj.api", "Trajectory": "fts_mj.trajectory",
         "Scenario": "fts_mj.scenario", "load_scenario": "fts_mj.scenario", "parse_override": "fts_mj.scenario",
         "sweep": "fts_mj.studies.study", "compare": "fts_mj.studies.study", "study": "fts_mj.studies.study"}


def __dir__() -> list[str]:
    """The module's names with the lazy ones, so that ``dir(fts_mj)`` and ``help(fts_mj)`` list them."""
    return sorted({*globals(), *_LAZY})


def __getattr__(name: str):
    """``fts_mj.simulate``, ``Result``, ``Trajectory``, ``sweep``, ``compare``, ``study``: imported when first asked for."""
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'fts_mj' has no attribute {name!r}")


__all__ = ["Scenario", "load_scenario", "parse_override", "simulate", "Result", "Trajectory", "sweep", "compare", "study",
           "FtsMjError", "ScenarioError", "GraphError", "ScheduleError", "ModelError", "OutputError",
           "DivergenceError", "TheoryWarning", "ReferencePathWarning", "__version__"]
