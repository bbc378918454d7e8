"""numba's disk cache for the package's compiled functions, kept fresh by the package's source.

numba checks a cached function against its own file only. But a compiled function holds the
machine code of every compiled function it calls, inlined or linked, from other files too:
after an edit of ``fts_mj/control/implicit.py`` alone, the cached ``tick`` of
``fts_mj/control/compiled.py`` (which inlines the implicit solver) would still be loaded, and
run the old solver: a silent wrong answer after a ``git pull`` into an editable install, or
for a developer. So for every function defined in this package, :class:`PackageLocator`
stamps the cache with a digest of the contents of all of the package's ``.py`` files: any edit
anywhere recompiles every function at its next call; a checkout that changes no byte keeps the
cache. Functions defined outside the package (a user's own numba code) are cached as numba
does. Every module of the package takes ``njit`` from here (``from fts_mj.jitcache import
njit``): importing this module installs the locator, so it is in place before the module's
first decorator, and ``import fts_mj`` alone imports no numba (``fts-mj --help`` stays quick;
tests/test_jitcache.py checks that no module decorates with numba's own ``njit``). A
``NUMBA_CACHE_LOCATOR_CLASSES`` of the user's own replaces numba's list, this locator included.
"""
from __future__ import annotations

import functools
import hashlib
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


@functools.lru_cache(maxsize=None)
def source_digest(root: Path = PACKAGE) -> str:
    """The sha256 (hex) of every ``.py`` file under ``root`` (the package by default): their
    paths relative to it and their contents, in sorted order; file times play no part."""
    h = hashlib.sha256()
    for path in sorted(Path(root).rglob("*.py")):
        h.update(str(path.relative_to(root)).encode() + b"\0")
        h.update(path.read_bytes() + b"\0")
    return h.hexdigest()


def _inside(py_file: str) -> bool:
    try:
        Path(py_file).resolve().relative_to(PACKAGE)
    except (ValueError, OSError):
        return False
    return True


def _locator_class():
    from numba.core import caching

    class PackageLocator(caching._CacheLocator):
        """numba's own locator of the function (in-tree ``__pycache__``, the user-wide cache,
        ``NUMBA_CACHE_DIR``...), with the package's :func:`source_digest` as its source stamp."""

        def __init__(self, inner):
            self._inner = inner

        def __getattr__(self, name):
            # what numba reads of a locator beyond its methods (the function's ``_py_file``
            # and ``_lineno``, for the warning that a function cannot be cached) is the inner
            # locator's: without this, that warning was an AttributeError ending the run
            if name == "_inner":  # not set yet (a copy being built): no recursion
                raise AttributeError(name)
            return getattr(self._inner, name)

        def ensure_cache_path(self):
            self._inner.ensure_cache_path()

        def get_cache_path(self):
            return self._inner.get_cache_path()

        def get_source_stamp(self):
            return ("fts_mj", source_digest())

        def get_disambiguator(self):
            return self._inner.get_disambiguator()

        @classmethod
        def from_function(cls, py_func, py_file):
            if not _inside(py_file):
                return None  # not the package's: the next locator in numba's list takes it
            for other in caching.CacheImpl._locator_classes:
                if other is not cls:
                    inner = other.from_function(py_func, py_file)
                    if inner is not None:
                        return cls(inner)
            return None

    return PackageLocator


_installed: list = []


def install() -> None:
    """Put :class:`PackageLocator` first in numba's list of cache locators (once per process)."""
    if _installed:
        return
    from numba.core import caching

    cls = _locator_class()
    caching.CacheImpl._locator_classes = [cls, *caching.CacheImpl._locator_classes]
    _installed.append(cls)


def locator_of(dispatcher):
    """The cache locator numba chose for a cached ``dispatcher`` (for tests and checks)."""
    return dispatcher._cache._impl._locator


install()
from numba import njit  # noqa: E402 (after the locator, for the package's modules to decorate with)
