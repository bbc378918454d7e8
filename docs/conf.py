"""Sphinx configuration of the fts-mj documentation site.

    python -m sphinx -W --keep-going -b html docs docs/_build/html   (then open docs/_build/html/index.html)

Offline: no intersphinx, no remote images. Measured numbers come from ../results/*.json through
the `{res}` role and the `{results-table}` directive of _ext/fts_docs.py.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))  # the fts_mj of this checkout, not another installed copy
sys.path.insert(0, str(HERE / "_ext"))
os.environ.setdefault("MUJOCO_GL", "egl")

from fts_mj import __version__  # noqa: E402

project = "fts-mj"
author = "the fts-mj authors"
copyright = "the fts-mj authors, MIT License"
release = version = __version__

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.viewcode", "fts_docs"]
source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
html_theme = "furo"
html_title = f"fts-mj {release}"
myst_enable_extensions = ["dollarmath", "deflist", "colon_fence"]
myst_heading_anchors = 3  # [text](page.md#a-heading) links resolve, and are checked
suppress_warnings = ["myst.header"]  # the ported pages start at level-2 headings in places

fts_results_dir = str(ROOT / "results")

autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "show-inheritance": False}
autodoc_typehints = "description"
# -n checks every cross-reference; types from numpy, mujoco and the standard library are not
# documented here (no intersphinx: the build is offline), so their names are not links
nitpick_ignore_regex = [
    ("py:class", r"(np|numpy|mujoco|mjcf|numba|pd|pandas|dask|distributed|argparse|pathlib|os|typing|collections|"
                 r"concurrent|dataclasses|enum|io|types|matplotlib|Path|abc)\b.*"),
    ("py:class", r"(optional|array|ndarray|callable|sequence|mapping|iterable|array-like|shape.*|.*\(.*\).*)"),
    ("py:class", r"(int|float|str|bool|dict|list|tuple|set|bytes|None|Any|Callable|Sequence|Mapping|Iterable|"
                 r"Iterator|Literal|TypeVar|Self|object|type|complex|frozenset)\b.*"),
]
