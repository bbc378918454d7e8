"""Results as data: the JSON files a study writes, and the spans the documentation quotes from them.

A results file (``<study>.json``) holds one study's figures as *spans*: each span is a name,
the text the documentation prints (a phrase or a Markdown table), the tolerance kind the checker
compares it with (``exact``, ``timing``, ``size``; see :mod:`fts_mj.studies.numbers`) and the
study group that computes it. The file is stamped with what made it: the code's fingerprint
(a digest of the package's source and models, and the git revision when there is one) and the
versions of the libraries the numbers depend on. A file whose ``provenance`` is
``"transcribed"`` holds figures carried over from an earlier record without rerunning its study
(its ``code`` is null); rerunning the study replaces it.

The documentation renders every quoted number from these files (the ``{res}`` role and the
``{results-table}`` directive of ``docs/_ext/fts_docs.py``).
"""
from __future__ import annotations

import json
import platform
import subprocess
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

from fts_mj.errors import OutputError

FORMAT = 1
# the libraries whose versions can move a number (physics, the kernels, the oracle, the plots)
DEPENDENCIES = ("mujoco", "numpy", "numba", "pin", "matplotlib", "imageio-ffmpeg", "dm-control")


def repository_results() -> Path:
    """The repository's committed results folder (``results/`` beside ``fts_mj/``)."""
    return Path(__file__).resolve().parent.parent.parent / "results"


def _git_revision() -> str | None:
    """The repository's HEAD commit, with ``+dirty`` when tracked files differ; None outside git."""
    root = Path(__file__).resolve().parent.parent.parent
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return rev + ("+dirty" if dirty else "")


def stamp() -> dict[str, Any]:
    """What made a results file now: code fingerprint, git revision, Python and library versions."""
    from fts_mj.version import __version__
    from fts_mj.studies.sweep import code_fingerprint

    versions = {"python": platform.python_version(), "fts-mj": __version__}
    for dist in DEPENDENCIES:
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    return {"code": code_fingerprint(), "git": _git_revision(), "versions": versions,
            "machine": platform.machine(), "written": datetime.now(timezone.utc).isoformat(timespec="seconds")}


def write_results(folder: Path, study: str, spans: dict[str, dict[str, str]], *, data: dict | None = None,
                  provenance: str = "computed", note: str | None = None, made: dict | None = None) -> Path:
    """Write ``folder/<study>.json`` atomically and return its path.

    ``spans``: name -> {"text": str, "tol": "exact" | "timing" | "size"}; ``data``: raw figures
    the spans were made from (optional, any JSON); ``made``: the stamp (default: :func:`stamp` now).
    """
    from fts_mj.atomic import atomic_path

    bad = [n for n, s in spans.items() if not isinstance(s.get("text"), str) or s.get("tol") not in ("exact", "timing", "size")]
    if bad:
        raise OutputError(f"results {study!r}: spans {', '.join(bad)} need a text and a tol of exact, timing or size")
    record = {"format": FORMAT, "study": study, "provenance": provenance, "note": note,
              "made": stamp() if made is None else made, "spans": spans, "data": data or {}}
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{study}.json"
    with atomic_path(path) as tmp:
        Path(tmp).write_text(json.dumps(record, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    return path


def load_results(folder: Path) -> dict[str, dict[str, Any]]:
    """study -> record of every results file (``*.json`` holding ``spans``) in ``folder``. Other
    JSON files there (another tool's data, which a page may quote through a marked block, see
    :func:`fts_mj.studies.numbers.unmarked`) are left alone; a file that is not JSON, or a
    results file of another format, is an OutputError naming it."""
    out = {}
    for path in sorted(Path(folder).glob("*.json")):
        try:
            rec = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise OutputError(f"results file {str(path)!r} cannot be read: {exc}") from None
        if not isinstance(rec, dict) or "spans" not in rec:
            continue
        if rec.get("format") != FORMAT or not isinstance(rec.get("spans"), dict):
            raise OutputError(f"results file {str(path)!r} is not a results file of format {FORMAT}")
        out[rec["study"]] = {**rec, "file": str(path)}
    return out


def load_spans(folder: Path) -> dict[str, dict[str, Any]]:
    """span name -> {"text", "tol", "study", "file"} over every results file in ``folder``;
    a name defined by two files is an OutputError (one figure, one place)."""
    out: dict[str, dict[str, Any]] = {}
    for study, rec in load_results(folder).items():
        for name, span in rec["spans"].items():
            if name in out:
                raise OutputError(f"result span {name!r} is in both {out[name]['file']} and {rec['file']}")
            out[name] = {**span, "study": study, "file": rec["file"]}
    return out
