"""Every public module, class, function and method of fts_mj has a docstring.

Public: a name not starting with ``_`` (``__init__`` and other dunders are exempt). Classes
are searched for methods and nested classes; functions nested in functions are not public.
Read from the source with ast, so nothing is imported.
"""
from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "fts_mj"


def _undocumented(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    rel = path.relative_to(PACKAGE.parent).as_posix()
    missing = [] if ast.get_docstring(tree) else [f"{rel}: module"]

    def walk(body, prefix: str) -> None:
        for node in body:
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                continue
            if node.name.startswith("_"):  # private, or a dunder such as __init__
                continue
            if not ast.get_docstring(node):
                missing.append(f"{rel}:{node.lineno}: {prefix}{node.name}")
            if isinstance(node, ast.ClassDef):
                walk(node.body, f"{prefix}{node.name}.")

    walk(tree.body, "")
    return missing


def test_package_found():
    files = list(PACKAGE.rglob("*.py"))
    assert (PACKAGE / "__init__.py") in files and len(files) > 10


def test_every_public_name_has_a_docstring():
    missing = [m for f in sorted(PACKAGE.rglob("*.py")) for m in _undocumented(f)]
    assert not missing, f"{len(missing)} public names without a docstring:\n" + "\n".join(missing)
