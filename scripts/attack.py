"""The attack harness: rerun the hostile and careless inputs of the reliability rounds.

Each case lives in a TOML file under ``scripts/attacks/`` (one file per class of failure)
and is run in a fresh temporary folder, as a user would type it, with the project's
``fts-mj`` on ``PATH`` and ``$REPO`` naming the repository root. A case says what it sets up,
what it runs, and what must hold afterwards; the harness gives it one verdict:

=========  ==================================================================================
OK         everything the case asks held
HANG       the command ran past the case's ``timeout`` [s]
TRACEBACK  a Python traceback or a fatal error reached the user
LOSS       a file the case keeps (``keep``) changed or vanished, or a ``loss_check`` failed
SILENT     exit 0 where a failure was due, or a ``check`` failed (a wrong answer, no word)
UNCLEAR    the command failed, but its last line does not say what ``message`` expects,
           the exit status is not one of ``rc``, or the message runs over one line
=========  ==================================================================================

Keys of a case (``[[case]]``)::

    name     = "short name"           # unique
    item     = 1                      # the issue item it reproduces
    setup    = ["shell", ...]         # run first, each must exit 0 (else verdict SETUP)
    run      = "shell command"        # the attack
    rc       = [2]                    # allowed exit statuses (default [0])
    message  = "regex"                # searched in the last line of stderr (failures only)
    keep     = ["glob", ...]          # files whose bytes must not change (LOSS)
    check    = ["shell", ...]         # must exit 0 after the run (SILENT)
    loss_check = ["shell", ...]       # must exit 0 after the run (LOSS)
    timeout  = 120                    # [s]

Usage: ``python scripts/attack.py [--class NAME] [-k TEXT] [--jobs N] [--json FILE]``. It
prints a line per case and the counts per verdict; it exits 1 when any case is not OK.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

REPO = Path(__file__).resolve().parent.parent
CASES_DIR = Path(__file__).resolve().parent / "attacks"
VERDICTS = ("OK", "HANG", "TRACEBACK", "LOSS", "SILENT", "UNCLEAR", "SETUP")
KEYS = {"name", "item", "setup", "run", "rc", "message", "keep", "check", "loss_check", "timeout"}
FATAL = re.compile(r"Traceback \(most recent call last\)|Fatal Python error|Segmentation fault")


def load_cases(folder: Path = CASES_DIR) -> list[dict]:
    """Every case of every ``*.toml`` in ``folder``, each with its ``class`` (the file's stem)."""
    cases, names = [], set()
    for f in sorted(folder.glob("*.toml")):
        for i, case in enumerate(tomllib.loads(f.read_text()).get("case", [])):
            unknown = set(case) - KEYS
            if unknown or "name" not in case or "run" not in case:
                raise SystemExit(f"attack: {f.name} case {i}: needs name and run; unknown keys "
                                 f"{sorted(unknown)} (allowed: {sorted(KEYS)})")
            if case["name"] in names:
                raise SystemExit(f"attack: {f.name}: case name {case['name']!r} is used twice")
            names.add(case["name"])
            cases.append({**case, "class": f.stem})
    return cases


def _digest(folder: Path, patterns: list[str]) -> dict[str, str | None]:
    out = {}
    for pattern in patterns:
        matches = sorted(folder.glob(pattern)) or [folder / pattern]
        for p in matches:
            key = str(p.relative_to(folder))
            out[key] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None
    return out


def _sh(cmd: str, cwd: Path, env: dict, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "-c", cmd], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout, errors="replace")


def run_case(case: dict) -> dict:
    """Run one case in a fresh folder; return it with ``verdict``, ``why`` and ``seconds``."""
    env = {**os.environ, "REPO": str(REPO), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
           "PYTHONWARNINGS": "default"}
    timeout = float(case.get("timeout", 120))
    work = Path(tempfile.mkdtemp(prefix="fts-attack-"))
    t0 = time.perf_counter()

    def verdict(v: str, why: str = "") -> dict:
        shutil.rmtree(work, ignore_errors=True)
        return {"name": case["name"], "class": case["class"], "item": case.get("item"),
                "verdict": v, "why": why, "seconds": round(time.perf_counter() - t0, 2)}

    try:
        for cmd in case.get("setup", []):
            p = _sh(cmd, work, env, timeout)
            if p.returncode != 0:
                return verdict("SETUP", f"{cmd!r} exited {p.returncode}: {p.stderr.strip()[-300:]}")
        before = _digest(work, case.get("keep", []))
        try:
            p = _sh(case["run"], work, env, timeout)
        except subprocess.TimeoutExpired:
            return verdict("HANG", f"ran past {timeout:g} s")
        out = p.stdout + p.stderr
        if FATAL.search(out):
            line = next((ln for ln in out.splitlines() if FATAL.search(ln)), "")
            last = [ln for ln in out.strip().splitlines()][-1:] or [""]
            return verdict("TRACEBACK", f"{line.strip()} ... {last[0][:200]}")
        after = _digest(work, case.get("keep", []))
        changed = [k for k in before if after.get(k) != before[k]]
        if changed:
            return verdict("LOSS", f"changed or removed: {changed}")
        for cmd in case.get("loss_check", []):
            q = _sh(cmd, work, env, timeout)
            if q.returncode != 0:
                return verdict("LOSS", f"{cmd!r} failed: {(q.stdout + q.stderr).strip()[-300:]}")
        rcs = case.get("rc", [0])
        if p.returncode not in rcs:
            if p.returncode == 0:
                return verdict("SILENT", f"exit 0 where {rcs} was due")
            return verdict("UNCLEAR", f"exit {p.returncode} (allowed {rcs}): {p.stderr.strip()[-300:]}")
        if p.returncode != 0:
            lines = [ln for ln in p.stderr.strip().splitlines()  # warnings (Python's, the CLI's one-liners) aside
                     if ln.strip() and "Warning" not in ln and ": warning: " not in ln and not ln.startswith("  ")]
            last = lines[-1] if lines else ""
            if "message" in case and not re.search(case["message"], last):
                return verdict("UNCLEAR", f"last line {last!r} does not match {case['message']!r}")
            # a warning the CLI printed on its own line ("fts-mj run: warning: ...") is not a
            # second error message; more than one error line is
            errors = [ln for ln in lines if (ln.startswith("fts-mj") or "error" in ln.lower())
                      and not re.match(r"fts-mj [\w-]+: warning: ", ln)]
            if len(errors) > 1:
                return verdict("UNCLEAR", f"{len(errors)} error lines: {errors[:3]}")
        for cmd in case.get("check", []):
            q = _sh(cmd, work, env, timeout)
            if q.returncode != 0:
                return verdict("SILENT", f"{cmd!r} failed: {(q.stdout + q.stderr).strip()[-300:]}")
        return verdict("OK")
    except subprocess.TimeoutExpired:
        return verdict("HANG", f"a setup or check ran past {timeout:g} s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="Case files: scripts/attacks/*.toml (see this file's docstring).")
    ap.add_argument("--class", dest="klass", action="append", help="only this class (a case file's stem); repeatable")
    ap.add_argument("-k", dest="text", help="only cases whose name contains TEXT")
    ap.add_argument("--jobs", type=int, default=1, help="cases run at once (default 1)")
    ap.add_argument("--json", type=Path, help="write every verdict to this JSON file")
    args = ap.parse_args(argv)
    if args.jobs < 1:
        ap.error(f"--jobs {args.jobs}: must be >= 1")
    cases = [c for c in load_cases()
             if (not args.klass or c["class"] in args.klass) and (not args.text or args.text in c["name"])]
    if not cases:
        ap.error("no case matches")
    results = []
    with cf.ThreadPoolExecutor(args.jobs) as pool:
        for r in pool.map(run_case, cases):
            results.append(r)
            print(f"{r['verdict']:9s} {r['class']:>10s} #{r['item'] or '-':<3} {r['name']}"
                  + (f"  -- {r['why']}" if r["why"] else ""), flush=True)
    counts = {v: sum(r["verdict"] == v for r in results) for v in VERDICTS}
    print("\n" + ", ".join(f"{n} {v}" for v, n in counts.items()) + f"  ({len(results)} cases)")
    for klass in sorted({r["class"] for r in results}):
        rs = [r for r in results if r["class"] == klass]
        bad = {v: n for v in VERDICTS if v != "OK" and (n := sum(r["verdict"] == v for r in rs))}
        print(f"  {klass}: {sum(r['verdict'] == 'OK' for r in rs)}/{len(rs)} OK" + (f", {bad}" if bad else ""))
    if args.json:
        args.json.write_text(json.dumps({"counts": counts, "results": results}, indent=2) + "\n")
    return 0 if counts["OK"] == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
