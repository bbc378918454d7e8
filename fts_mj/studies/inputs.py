"""The files a run reads beyond the package itself, for keying sweep records on their content.

A sweep record is reused when its key matches (:func:`fts_mj.studies.sweep.scenario_key`).
The resolved scenario TOML and the package's own source and models (``code_fingerprint``)
are not all a run reads: an MJCF arm or scene outside the package's models/ folder, the
files that MJCF includes and the meshes, textures and height fields it loads, and a plug-in
law's source (``FILE.py:CLASS`` or ``MODULE:CLASS``) with the modules of the user's own code
it imports. :func:`external_inputs` names each of these with the SHA-256 of its bytes.

Not covered, and said so in every record (:data:`NOT_COVERED`): a law's imports that are
made inside functions by a computed name (``importlib.import_module(name)``), files a law
opens itself, and installed third-party packages (site-packages and the standard library:
their version, not their files, is what a user changes, and hashing them would cost more
than the run).
"""
from __future__ import annotations

import ast
import hashlib
import importlib.util
import sys
import sysconfig
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, Mapping

from fts_mj.model.mjcf_files import mjcf_files  # noqa: F401 (part of this module's interface)

NOT_COVERED = ("imports by computed name (importlib) and files a law opens itself; installed packages "
               "(site-packages, standard library) other than a MODULE:CLASS law's own module")

# (resolved path, mtime_ns, size) -> sha256: a file is read again only when it changed
_DIGESTS: dict[tuple[str, int, int], str] = {}


def file_digest(path: Path) -> str | None:
    """SHA-256 (hex) of the file's bytes; None when it cannot be read (the run says why)."""
    try:
        p = Path(path).resolve()
        st = p.stat()
        if not p.is_file():
            return None
        sig = (str(p), st.st_mtime_ns, st.st_size)
        if sig not in _DIGESTS:
            _DIGESTS[sig] = hashlib.sha256(p.read_bytes()).hexdigest()
        return _DIGESTS[sig]
    except OSError:
        return None


def _user_code(origin: str | None) -> bool:
    """A module file of the user's own (not the standard library, not an installed package,
    not fts_mj, whose source the code fingerprint already covers)."""
    if not origin or not origin.endswith(".py"):
        return False
    p = Path(origin).resolve()
    package = Path(__file__).resolve().parent.parent
    roots = {sysconfig.get_paths()[k] for k in ("stdlib", "platstdlib", "purelib", "platlib")}
    return not p.is_relative_to(package) and not any(p.is_relative_to(Path(r).resolve()) for r in roots)


def python_files(path: Path) -> list[Path]:
    """``path`` (a .py file) and the files of the user's own modules it imports at any depth,
    found by reading ``import`` statements (nothing is executed but the parents of a dotted
    name, which importlib imports to find it)."""
    out: list[Path] = []
    todo = [Path(path).resolve()]
    while todo:
        f = todo.pop()
        if f in out or not f.is_file():
            continue
        out.append(f)
        try:
            tree = ast.parse(f.read_bytes(), filename=str(f))
        except (SyntaxError, ValueError, OSError):
            continue
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level > 0:  # relative: beside f
                base = f.parent
                for _ in range(node.level - 1):
                    base = base.parent
                stem = (node.module or "").replace(".", "/")
                for cand in [base / f"{stem}.py", base / stem / "__init__.py",
                             *(base / stem / f"{a.name}.py" for a in node.names)]:
                    if cand.is_file():
                        todo.append(cand.resolve())
                continue
            for name in names:
                origin = _origin(name)
                if origin and _user_code(origin):
                    todo.append(Path(origin).resolve())
    return out


def _origin(name: str) -> str | None:
    if name.split(".")[0] in sys.builtin_module_names:
        return None
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError, AttributeError):
        return None  # a name of an attribute (from m import f), or not importable: nothing to hash
    return spec.origin if spec is not None else None


def external_inputs(data: Mapping[str, Any]) -> dict[str, str]:
    """{path: sha256} of every file the run of scenario ``data`` (a resolved scenario as a
    dict, sections of keys) reads outside the package: MJCF arms and scene with what they
    include and load, and a plug-in law's source with the user's modules it imports.
    Sorted by path; empty for the paper's scenario."""
    from fts_mj.model.scene import MODELS_DIR, model_path, resolve_arm

    model = data.get("model", {})
    arms = model.get("arm", [])
    files: list[Path] = []
    packaged = {p.resolve() for p in Path(MODELS_DIR).glob("*.xml")}  # in the code fingerprint
    for name in ([arms] if isinstance(arms, str) else list(arms)) + [model.get("scene", "scene.xml")]:
        try:
            top = resolve_arm(str(name)) if ":" in str(name) else model_path(str(name))
        except Exception:  # the run refuses the name itself, in one line
            continue
        files += [f for f in mjcf_files(top) if f.resolve() not in packaged]
    law = str(data.get("controller", {}).get("law", "paper"))
    source, sep, _ = law.rpartition(":")
    if sep and source:
        if source.endswith(".py") or "/" in source or "\\" in source:
            files += python_files(Path(source))
        elif not source.startswith("fts_mj."):
            origin = _origin(source)
            if origin:  # the law's own module, installed or not, and the user's modules it imports
                files += python_files(Path(origin))
    out = {}
    for f in files:
        d = file_digest(f)
        if d is not None:
            out[str(Path(f).resolve())] = d
    return dict(sorted(out.items()))
