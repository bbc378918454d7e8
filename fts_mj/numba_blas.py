"""numba's check for BLAS without the import of all of scipy.linalg: 0.3 s of CPU saved in every
process that calls a compiled function.

The first time numba types or loads a compiled function in a process it imports
``numba.np.arraymath``, which checks that BLAS is there by importing
``scipy.linalg.cython_blas``. Imported the ordinary way, that extension module first runs
``scipy.linalg/__init__``: all of scipy.linalg, with numpy.testing, numpy.f2py and more, about
0.3 s of CPU, a tenth of a warm ``fts-mj run``, though numba needs no more than the extension
module itself (its function pointers, for the BLAS calls it compiles).

:func:`install` (called by ``fts_mj/__init__.py``) puts a finder first on ``sys.meta_path``
that acts on two imports and finds no module itself:

* just before ``numba.np.arraymath`` is imported, it loads ``scipy.linalg.cython_blas`` alone,
  from scipy's folder, under its own name; numba's check, and any BLAS call numba compiles,
  find it in ``sys.modules``;
* just before ``scipy.linalg`` itself is imported (by anyone, later), it takes that module out
  of ``sys.modules`` again, so that the package imports it as its own submodule, binding it
  as its attribute (Python hands back the same module object: an extension module is loaded
  once per process).

Anything unexpected (no scipy, another layout, a load that fails) leaves numba's ordinary
import to happen. ``tests/test_warm_run.py`` checks both imports in a fresh process.
"""
from __future__ import annotations

import sys

BLAS = "scipy.linalg.cython_blas"


def _extension_path() -> str | None:
    """The file of scipy's ``linalg/cython_blas`` extension module, found without importing
    scipy.linalg; None where there is none."""
    import importlib.machinery
    import importlib.util
    import os

    try:
        spec = importlib.util.find_spec("scipy")
    except (ImportError, ValueError):
        return None
    for folder in (spec.submodule_search_locations or []) if spec is not None else []:
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = os.path.join(folder, "linalg", "cython_blas" + suffix)
            if os.path.isfile(path):
                return path
    return None


def _preload() -> bool:
    """Load ``scipy.linalg.cython_blas`` alone into ``sys.modules``; False (and nothing left
    behind) where that does not work."""
    import importlib.machinery
    import importlib.util

    path = _extension_path()
    if path is None:
        return False
    loader = importlib.machinery.ExtensionFileLoader(BLAS, path)
    try:
        module = importlib.util.module_from_spec(importlib.util.spec_from_file_location(BLAS, path, loader=loader))
        sys.modules[BLAS] = module
        loader.exec_module(module)
    except Exception:  # noqa: BLE001 - numba's own import then happens as it would have
        sys.modules.pop(BLAS, None)
        return False
    return True


class _Finder:
    """The meta-path finder of the module docstring: it never finds a module, it only acts."""

    preloaded = False

    @classmethod
    def find_spec(cls, name, path=None, target=None):
        """Before ``numba.np.arraymath``: load the BLAS module alone; before ``scipy.linalg``:
        hand that module back to its package. Returns None: the other finders find both."""
        if name == "numba.np.arraymath":
            if "scipy.linalg" not in sys.modules and BLAS not in sys.modules:
                cls.preloaded = _preload()
        elif name == "scipy.linalg" and cls.preloaded:
            cls.preloaded = False
            sys.modules.pop(BLAS, None)
        return None

    @classmethod
    def invalidate_caches(cls) -> None:
        """Nothing cached (importlib.invalidate_caches calls every finder's)."""


def install() -> None:
    """Put the finder first on ``sys.meta_path`` (once); a no-op once numba is loaded."""
    if "numba.np.arraymath" in sys.modules or _Finder in sys.meta_path:
        return
    sys.meta_path.insert(0, _Finder)
