"""fts_mj.studies.numbers: the documentation's numbers are the stored results, the stored
results of the paper's run and its theory are what the code computes now, and a drifted or
unrendered number is caught."""
from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import pytest

from fts_mj.studies import numbers as N
from fts_mj.studies.results import load_spans, write_results

ROOT = Path(__file__).resolve().parent.parent
RESULTS, DOCS, README = ROOT / "results", ROOT / "docs", ROOT / "README.md"
GROUPS = ("run", "theory")  # deterministic and fast: the paper's run, five variants, the theory


@pytest.fixture(scope="module")
def ctx():
    import fts_mj

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fts_mj.TheoryWarning)
        c = N.Ctx()
        for name in N.selected(GROUPS, timing=False):  # compute every span once, warnings silenced
            N.SPANS[name].make(c)
    return c


@pytest.fixture(scope="module")
def stored():
    return load_spans(RESULTS)


def test_every_quoted_number_is_rendered_from_a_results_file():
    problems = N.check_stored(RESULTS, DOCS, README)
    assert problems == [], "\n".join(problems)


def test_every_span_of_the_code_is_stored_once(stored):
    assert sorted(n for n in N.SPANS) == sorted(n for n in stored if n in N.SPANS)
    transcribed = {n for n, s in stored.items() if s["study"] in N.TRANSCRIBED}
    assert set(stored) == set(N.SPANS) | transcribed  # nothing stored that no code or record explains


def test_the_run_and_theory_results_are_what_the_code_computes(ctx, stored):
    problems = N.rerun_drifts(ctx, GROUPS, stored, timing=False)
    assert problems == [], "\n".join(map(str, problems))


@pytest.mark.parametrize("name, old, new", [
    ("res_position", "from 6.50 s", "from 6.60 s"),  # a settling time
    ("res_position", "final 2.5e-6 rad", "final 2.7e-6 rad"),  # a final error
    ("theory_table", "| V0(0), c1, T1 | 0.11411", "| V0(0), c1, T1 | 0.11511"),  # a value in a table
    ("res_position", "from 6.50 s", "from never"),  # words instead of a number
    ("res_torque_peak", "joint 1", "joint 2"),  # where the peak is
])
def test_a_drifted_stored_number_is_reported(ctx, stored, name, old, new):
    assert stored[name]["text"].count(old) == 1
    drifted = {**stored, name: {**stored[name], "text": stored[name]["text"].replace(old, new)}}
    problems = N.rerun_drifts(ctx, GROUPS, drifted, timing=False)
    assert len(problems) == 1 and problems[0].name == name, problems


def test_a_number_typed_into_a_page_is_caught(tmp_path):
    docs = tmp_path / "docs"
    shutil.copytree(DOCS, docs, ignore=shutil.ignore_patterns("_build", "*.png"))
    page = docs / "results" / "paper-run.md"
    text = page.read_text(encoding="utf-8")
    page.write_text(text + "\nThe positions settle at 6.504 s and the peak is 665 N·m.\n", encoding="utf-8")
    problems = N.check_stored(RESULTS, docs)
    assert [p.split(": number ")[1].split(" ")[0] for p in problems] == ["'6.504'", "'665", ], problems
    page.write_text(text + "\nThe same, quoted: {res}`res_position` and {res}`no_such_span`.\n", encoding="utf-8")
    problems = N.check_stored(RESULTS, docs)
    assert len(problems) == 1 and "quotes span 'no_such_span'" in problems[0], problems


def test_a_block_generated_from_another_results_file_is_checked_for_its_file(tmp_path):
    docs = tmp_path / "docs"
    shutil.copytree(DOCS, docs, ignore=shutil.ignore_patterns("_build", "*.png"))
    page = docs / "results" / "paper-run.md"
    block = "<!-- numbers: results/{} (python -m some.tool) -->\n| law | 6.504 s |\n<!-- /numbers -->\n"
    page.write_text(page.read_text(encoding="utf-8") + block.format("run.json"), encoding="utf-8")
    assert N.check_stored(RESULTS, docs) == []
    page.write_text(page.read_text(encoding="utf-8") + block.format("no_such.json"), encoding="utf-8")
    problems = N.check_stored(RESULTS, docs)
    assert len(problems) == 1 and "results/no_such.json, which does not exist" in problems[0], problems


def test_other_json_in_the_results_folder_is_left_alone(tmp_path):
    results = tmp_path / "results"
    shutil.copytree(RESULTS, results)
    (results / "another_tool.json").write_text('{"budget": 12, "rows": [1.234]}', encoding="utf-8")
    texts = lambda spans: {n: s["text"] for n, s in spans.items()}  # noqa: E731
    assert texts(load_spans(results)) == texts(load_spans(RESULTS))
    (results / "broken.json").write_text("{", encoding="utf-8")
    with pytest.raises(Exception, match="broken.json"):
        load_spans(results)


def test_what_reads_as_measured():
    found = [n for _, n, _ in N.unmarked(
        "settles at 6.50 s, error 2.5e-6 rad, 37% lost, 665 N·m, 621× faster, λ = 0.186\n"
        "inputs: dt = 1 ms, k1 = 8, tolerance 1e-2 rad, y1 = 1.2, 2×2 blocks, Section 4, (16)-(19)\n"
        "`6.50 in code`, {res}`res_position`, $x = 0.123$, [a link](x.md#1.234)\n"
        "```sh\nfts-mj run --set gains.k1=10.5\n```\n")]
    assert found == ["6.50", "2.5e-6", "37%", "665 N·m", "621×", "0.186"]


def test_the_checker_exits_1_naming_the_problem(tmp_path, capsys):
    results = tmp_path / "results"
    shutil.copytree(RESULTS, results)
    rec = json.loads((results / "run.json").read_text(encoding="utf-8"))
    del rec["spans"]["res_position"]
    write_results(results, "run", rec["spans"], data=rec["data"], made=rec["made"])
    assert N.main(["--check", "--results", str(results)]) == 1
    assert "quotes span 'res_position', which no results file" in capsys.readouterr().out


def test_write_needs_its_own_out(capsys):
    with pytest.raises(SystemExit):
        N.main(["--write", "--only", "theory"])
    assert "--write needs --out DIR" in capsys.readouterr().err


def test_write_writes_a_stamped_results_file(tmp_path):
    assert N.main(["--write", "--only", "theory", "--out", str(tmp_path)]) == 0
    rec = json.loads((tmp_path / "theory.json").read_text(encoding="utf-8"))
    assert rec["provenance"] == "computed" and len(rec["made"]["code"]) == 16
    assert rec["made"]["versions"]["mujoco"] and rec["made"]["versions"]["numpy"]
    assert set(rec["spans"]) == {n for n, s in N.SPANS.items() if s.group == "theory"}


def test_tolerances():
    exact, timing, size = N.EXACT, N.TIMING, N.SIZE
    assert exact.ok("6.50", "6.51") and not exact.ok("6.50", "6.52")  # one unit in the last digit
    assert exact.ok("665", "665.4") and not exact.ok("665", "667")
    assert not exact.ok("2.5e-6", "2.7e-6") and exact.ok("2.5e-6", "2.6e-6")
    assert N.Tol("exact", abs_floor=1e-13).ok("1.3e-15", "1.8e-15")
    assert not exact.ok("1.3e-15", "1.8e-15")
    assert timing.ok("0.16", "0.3") and not timing.ok("0.16", "0.33")
    assert size.ok("0.38", "0.5") and not size.ok("0.38", "0.8")
    assert not exact.ok("1", "2") and not exact.ok("0.8", "0.9")  # an index, a coarse value: not rounding
    assert [m for m in N.NUM.findall("x0 at 93 000 steps/s, −0.170, 2.5e-6, C1–C5")] == ["93 000", "−0.170", "2.5e-6"]
    # the trajectories' separation is rounding-amplified: a bound, not its digits
    sep = N.SPANS["trajectories_separation"].tol
    assert sep.ok("1.6e-3", "6.3e-4") and not sep.ok("1.6e-3", "8.0e-3")
