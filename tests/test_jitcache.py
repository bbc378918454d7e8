"""numba's disk cache of the package's compiled functions is stamped with the package's whole
source (fts_mj.jitcache): an edit of a callee's file makes its callers' cache entries stale,
which numba's own stamp (the caller's file) does not."""
import subprocess
import sys
import textwrap

import pytest

import fts_mj  # noqa: F401 (installs the locator)
from fts_mj import jitcache


def test_every_cached_function_of_the_package_is_stamped_with_its_source():
    """The kernel that inlines the implicit solver, the fused chunk's stages, the native calls:
    their cache stamp is the package's digest, not their own file's."""
    from fts_mj.control import compiled, plugin, sig
    from fts_mj.model import native
    from fts_mj.network import delivery

    for d in (compiled.tick, compiled.tick_parallel, sig.sig1,
              native.dynamics_terms, delivery.deliver, plugin.log_extras):
        loc = jitcache.locator_of(d)
        assert type(loc).__name__ == "PackageLocator", d
        assert loc.get_source_stamp() == ("fts_mj", jitcache.source_digest())


def test_the_digest_follows_contents_not_times(tmp_path):
    """A byte changed in any file changes the digest; the same bytes written again (a new
    modification time) do not; a new file does."""
    root = tmp_path / "pkg"
    (root / "sub").mkdir(parents=True)
    (root / "a.py").write_text("x = 1\n")
    (root / "sub" / "b.py").write_text("y = 2\n")
    d0 = jitcache.source_digest.__wrapped__(root)
    (root / "sub" / "b.py").write_text("y = 2\n")
    assert jitcache.source_digest.__wrapped__(root) == d0
    (root / "sub" / "b.py").write_text("y = 3\n")
    d1 = jitcache.source_digest.__wrapped__(root)
    assert d1 != d0
    (root / "c.py").write_text("")
    assert jitcache.source_digest.__wrapped__(root) not in (d0, d1)


def test_a_users_own_cached_function_is_cached_as_numba_does(tmp_path):
    """A cached function defined outside the package keeps numba's own locator and stamp."""
    mod = tmp_path / "users_mod.py"
    mod.write_text(textwrap.dedent("""
        from numba import njit

        @njit(cache=True)
        def f(x):
            return x + 1
    """))
    code = ("import fts_mj, users_mod; from fts_mj import jitcache; "
            "loc = jitcache.locator_of(users_mod.f); print(type(loc).__name__, loc.get_source_stamp()[0] == 'fts_mj')")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True,
                         env={**__import__("os").environ, "PYTHONPATH": f"{tmp_path}:{jitcache.PACKAGE.parent}"})
    name, ours = out.stdout.split()
    assert name != "PackageLocator" and ours == "False", out.stdout


def test_an_edit_of_a_callee_file_recompiles_its_caller(tmp_path):
    """End to end, in fresh processes, on a package laid out like this one (its own copy of
    fts_mj/jitcache.py): a cached caller in a.py inlines a callee of b.py; after b.py alone
    changes, the caller returns the new value. Without the locator (numba's own stamp: a.py's)
    the stale machine code is loaded and returns the old one."""
    pkg = tmp_path / "pkgx"
    pkg.mkdir()
    (pkg / "jitcache.py").write_text(jitcache.PACKAGE.joinpath("jitcache.py").read_text())
    (pkg / "b.py").write_text("from numba import njit\n\n@njit(inline='always')\ndef g():\n    return 1\n")
    (pkg / "a.py").write_text("from numba import njit\nfrom pkgx.b import g\n\n@njit(cache=True)\n"
                              "def f():\n    return g()\n")
    env = {**__import__("os").environ, "PYTHONPATH": str(tmp_path), "NUMBA_CACHE_DIR": str(tmp_path / "cache")}

    def value(install: bool) -> str:
        (pkg / "__init__.py").write_text("from pkgx import jitcache\njitcache.install()\n" if install else "")
        code = "import pkgx.a; print(pkgx.a.f())"
        return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                              env=env, cwd=tmp_path).stdout.strip()

    for install in (False, True):
        (pkg / "b.py").write_text((pkg / "b.py").read_text().replace("return 2", "return 1"))
        assert value(install) == "1"
        assert value(install) == "1"  # from the cache
        (pkg / "b.py").write_text((pkg / "b.py").read_text().replace("return 1", "return 2"))
        assert value(install) == ("2" if install else "1"), install  # numba alone: stale


def test_every_module_decorates_with_the_packages_njit():
    """No module of the package takes numba's njit (or jit) itself: it would decorate before
    the locator is installed if it were the first to import numba. ``import fts_mj`` alone
    imports no numba (the locator is installed by the first module that needs it)."""
    import re

    bad = []
    for path in sorted(jitcache.PACKAGE.rglob("*.py")):
        if path.name == "jitcache.py":
            continue
        text = path.read_text()
        if re.search(r"^\s*from numba import [^\n]*\b(njit|jit)\b", text, re.M) or re.search(r"@numba\.n?jit\b|\bnumba\.n?jit\(", text):
            bad.append(str(path.relative_to(jitcache.PACKAGE)))
    assert bad == [], bad
    out = subprocess.run([sys.executable, "-c", "import sys, fts_mj; print('numba' in sys.modules)"],
                         capture_output=True, text=True, check=True, cwd=jitcache.PACKAGE.parent).stdout.strip()
    assert out == "False"


def test_a_function_numba_cannot_cache_is_warned_about_not_crashed():
    """Where numba finds a compiled function it cannot cache (one holding dynamic globals, as
    a build at NUMBA_OPT=0 does), it warns at the function's file and line, which it reads from
    the locator. The package's locator answers for its inner one: the run goes on uncached,
    with numba's warning, and does not end in an AttributeError (as it did)."""
    from types import SimpleNamespace

    from numba.core.errors import NumbaWarning

    from fts_mj.control import sig

    impl = sig._sig_flat._cache._impl
    assert type(impl._locator).__name__ == "PackageLocator"
    cres = SimpleNamespace(lifted=(), library=SimpleNamespace(has_dynamic_globals=True),
                           fndesc=SimpleNamespace(qualname="fts_mj.control.sig._sig_flat"))
    with pytest.warns(NumbaWarning, match="Cannot cache compiled function \"_sig_flat\""):
        assert impl.check_cachable(cres) is False
    assert impl._locator._py_file == sig.__file__
