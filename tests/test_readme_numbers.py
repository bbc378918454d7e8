"""scripts/readme_numbers.py: the README's numbers of the paper's run and its theory are what the
code computes now (deterministic spans, exact tolerance), and a drifted number is caught."""
from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
GROUPS = ("run", "theory")  # deterministic and fast: one paper run, four phi-dot runs, the theory


@pytest.fixture(scope="module")
def rn():
    spec = importlib.util.spec_from_file_location("readme_numbers", ROOT / "scripts" / "readme_numbers.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def ctx(rn):
    import warnings

    import fts_mj

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fts_mj.TheoryWarning)
        c = rn.Ctx()
        for name in rn.selected(GROUPS, timing=False):  # compute every span once, warnings silenced
            rn.SPANS[name].make(c)
    return c


@pytest.fixture(scope="module")
def readme() -> str:
    return (ROOT / "README.md").read_text(encoding="utf-8")


def test_readme_run_and_theory_numbers_are_current(rn, ctx, readme):
    problems = rn.check(readme, ctx, GROUPS, timing=False)
    assert problems == [], "\n".join(map(str, problems))


def test_every_span_of_the_readme_is_known_and_every_known_span_is_marked(rn, readme):
    names = [n for n, _, _ in rn.markers(readme)]
    assert sorted(set(names)) == sorted(rn.SPANS)
    assert len(names) == len(set(names))


@pytest.mark.parametrize("old, new, span", [
    ("from 6.50 s; final 2.5e-6 rad", "from 6.60 s; final 2.5e-6 rad", "res_position"),  # a settling time
    ("from 6.50 s; final 2.5e-6 rad", "from 6.50 s; final 2.7e-6 rad", "res_position"),  # a final error
    ("| V0(0), c1, T1 | 0.11411", "| V0(0), c1, T1 | 0.11511", "theory_table"),  # a value in a table
    ("from 6.50 s; final", "from never; final", "res_position"),  # words instead of a number
])
def test_a_drifted_number_is_reported(rn, ctx, readme, old, new, span):
    assert readme.count(old) == 1
    problems = rn.check(readme.replace(old, new), ctx, GROUPS, timing=False)
    assert len(problems) == 1 and problems[0].name == span, problems


def test_the_script_exits_1_naming_the_drift(rn, ctx, readme, tmp_path, monkeypatch, capsys):
    bad = tmp_path / "README.md"
    bad.write_text(readme.replace("from 10.39 s (bound T1", "from 10.49 s (bound T1"), encoding="utf-8")
    monkeypatch.setattr(rn, "Ctx", lambda **kw: ctx)  # reuse the computed runs
    assert rn.main(["--check", "--only", ",".join(GROUPS), "--no-timing", "--readme", str(bad)]) == 1
    out = capsys.readouterr().out
    # the tolerance is labelled as such: "(within a factor 2)" alone read as if the drift were allowed
    assert "res_estimator: README says '10.49', now '10.39' (allowed: relative" in out


def test_tolerances(rn):
    exact, timing, size = rn.EXACT, rn.TIMING, rn.SIZE
    assert exact.ok("6.50", "6.51") and not exact.ok("6.50", "6.52")  # one unit in the last digit
    assert exact.ok("665", "665.4") and not exact.ok("665", "667")
    assert not exact.ok("2.5e-6", "2.7e-6") and exact.ok("2.5e-6", "2.6e-6")
    assert rn.Tol("exact", abs_floor=1e-13).ok("1.3e-15", "1.8e-15")
    assert not exact.ok("1.3e-15", "1.8e-15")
    assert timing.ok("0.16", "0.3") and not timing.ok("0.16", "0.33")
    assert size.ok("0.38", "0.5") and not size.ok("0.38", "0.8")
    assert [m for m in rn.NUM.findall("x0 at 93 000 steps/s, −0.170, 2.5e-6, C1–C5")] == ["93 000", "−0.170", "2.5e-6"]


def test_write_restores_a_drifted_readme(rn, ctx, readme):
    drifted = readme.replace("from 6.50 s; final 2.5e-6 rad", "from 6.60 s; final 9.9e-6 rad")
    fixed = rn.rewrite(drifted, ctx, GROUPS, timing=False)
    assert rn.check(fixed, ctx, GROUPS, timing=False) == []
    assert re.search(r"<!-- num:res_position -->from 6\.50 s; final 2\.5e-6 rad<!-- /num -->", fixed)
