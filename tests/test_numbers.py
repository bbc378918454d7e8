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
from fts_mj.studies.results import load_results, load_spans, write_results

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
    """A computed results file holds exactly its group's spans; a transcribed one (an earlier
    record kept until its study is rerun) holds what it holds, but its group has code here."""
    records = load_results(RESULTS)
    assert set(N.GROUPS) <= set(records)  # every group has its results file
    assert not set(records) - set(N.GROUPS)  # and no results file lacks its code path
    for group, rec in records.items():
        code = {n for n, s in N.SPANS.items() if s.group == group}
        if rec["provenance"] == "computed":
            assert set(rec["spans"]) == code, group
        else:
            assert rec["provenance"] == "transcribed" and rec["note"], group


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


# -- the README's span blocks: its text is the stored span's, and --render rewrites it ---------------

def _repo_copy(tmp_path) -> tuple[Path, Path, Path]:
    results, docs = tmp_path / "results", tmp_path / "docs"
    shutil.copytree(RESULTS, results)
    shutil.copytree(DOCS, docs, ignore=shutil.ignore_patterns("_build", "*.png"))
    readme = tmp_path / "README.md"
    shutil.copyfile(README, readme)
    return results, docs, readme


def test_the_readme_carries_a_span_block_the_checker_reads():
    blocks = list(N.SPAN_BLOCK.finditer(README.read_text(encoding="utf-8")))
    assert [m.group(3) for m in blocks] == ["bench_features"]


def test_a_stale_readme_block_is_caught_and_rendered(tmp_path, capsys):
    results, docs, readme = _repo_copy(tmp_path)
    text = readme.read_text(encoding="utf-8")
    m = next(N.SPAN_BLOCK.finditer(text))
    stale = text.replace(m.group(0), m.group(1) + "| paper | fused | 1.00 |\n" + m.group(5))
    readme.write_text(stale, encoding="utf-8")
    problems = N.check_stored(results, docs, readme)
    assert len(problems) == 1 and "block of span 'bench_features' is not its stored text" in problems[0], problems
    assert N.main(["--render", "--results", str(results), "--readme", str(readme)]) == 0
    assert readme.read_text(encoding="utf-8") == text  # the stored text, and nothing else touched
    assert N.check_stored(results, docs, readme) == []
    readme.write_text(stale.replace("span=bench_features", "span=no_such_span"), encoding="utf-8")
    problems = N.check_stored(results, docs, readme)
    assert any("span 'no_such_span', which no results file" in p for p in problems), problems


# -- the benchmark tables show what the bench object has ---------------------------------------------

@pytest.fixture(scope="module")
def bench():
    return json.loads((RESULTS / "bench.json").read_text(encoding="utf-8"))["data"]["bench"]


def test_the_bench_table_leaves_out_missing_rows_and_lists_new_figures(bench):
    full = N.SPANS["bench_table"].make(N.Ctx(bench=bench))
    assert "Jaco: native / closed loop" in full and "`" + "render" not in full
    lacking = {k: v for k, v in bench.items() if k not in ("jaco", "peak_memory")}
    lacking["render"] = {"frames_per_s": {"hd": 12.34, "vga": 40.0}, "note": "text is not a figure"}
    lacking["envs_steps_per_s"] = 98765.0
    text = N.SPANS["bench_table"].make(N.Ctx(bench=lacking))
    assert "Jaco" not in text and "peak memory" not in text
    assert "| `render.frames_per_s.hd` | 12.3 |  |" in text and "| `envs_steps_per_s` | 9.88e4 |  |" in text
    assert "text is not a figure" not in text
    jaco_rows = sum("Jaco" in row for row in full.splitlines())
    assert jaco_rows >= 2
    assert len(text.splitlines()) == len(full.splitlines()) - jaco_rows - 1 + 3  # the Jaco rows and memory out, three figures in
    profile = N.SPANS["bench_profile"].make(N.Ctx(bench=lacking)).splitlines()
    assert len(profile) == 2 + 2 and not any("Jaco" in row for row in profile)  # the paper's scene and the ring


def test_the_feature_table_is_the_bench_objects(bench):
    rows = [{"run": "paper", "loop": "fused", "us_per_step": 5.0, "x_paper": 1.0, "note": None},
            {"run": "links.stale hold", "loop": "python", "us_per_step": 50.0, "x_paper": 10.04, "note": "why"}]
    text = N.SPANS["bench_features"].make(N.Ctx(bench={**bench, "features": rows}))
    assert text.splitlines()[2:] == ["| paper | fused | 1.00 |", "| links.stale hold | python | 10.04 |"]
    assert len(N.SPANS["bench_features"].make(N.Ctx(bench={k: v for k, v in bench.items() if k != "features"}))
               .splitlines()) == 2  # no feature table yet: the header alone


# -- the long studies: their stored spans are what the code renders from their stored data -----------

@pytest.mark.parametrize("group", list(N.STORED))
def test_a_long_studys_spans_are_rendered_from_its_stored_data(group, stored):
    rec = json.loads((RESULTS / f"{group}.json").read_text(encoding="utf-8"))
    if rec["provenance"] != "computed":
        pytest.skip(f"results/{group}.json is a transcribed record until its study is rerun")
    assert set(rec["data"]) == set(N.STORED[group])
    ctx = N.Ctx(stored=rec["data"])
    for name in N.selected([group]):
        assert N.SPANS[name].make(ctx) == stored[name]["text"], name


def test_from_data_rerenders_without_running(tmp_path):
    assert N.main(["--write", "--only", "robustness", "--from-data", str(RESULTS), "--out", str(tmp_path)]) == 0
    new = json.loads((tmp_path / "robustness.json").read_text(encoding="utf-8"))
    old = json.loads((RESULTS / "robustness.json").read_text(encoding="utf-8"))
    assert new["spans"] == old["spans"] and new["made"] == old["made"] and new["data"] == old["data"]


def test_from_data_refuses_a_folder_without_the_data(tmp_path, capsys):
    with pytest.raises(SystemExit):
        N.main(["--write", "--only", "links", "--from-data", str(tmp_path), "--out", str(tmp_path / "o")])
    assert "no results file there stores the data of links" in capsys.readouterr().err


# -- what a findings span says follows the runs -------------------------------------------------------

def _robust(outcomes):
    """A robustness data set for control.period only: value -> (settling, residual)."""
    rows = [[v, 0, {"settling": st, "residual": res, "saturated": None, "note": ""}] for v, (st, res) in outcomes.items()]
    return {"control.period": rows}


def test_a_factor_span_says_where_synchronization_is_lost():
    make = N.SPANS["robustness_control_period"].make
    c = N.Ctx(stored={"robustness": _robust({1e-3: (6.5, 2e-6), 2e-3: (6.6, 1.2e-5), 5e-3: (None, 1.1e-2),
                                             1e-2: (None, 0.46)})})
    assert make(c) == "kept up to 2 ms (residual 1.2e-5 rad); lost from 5 ms (residual 1.1e-2 rad; 0.46 rad at 10 ms)"
    c = N.Ctx(stored={"robustness": _robust({1e-3: (6.5, 2e-6), 2e-3: (6.6, 1.2e-5)})})
    assert make(c) == "never lost up to 2 ms (residual 1.2e-5 rad)"


def test_a_loss_break_follows_the_seeds():
    def rows(settle_at_07):
        out = []
        for x, st in ((0.0, 6.5), (0.6, 11.0), (0.7, settle_at_07), (0.8, None)):
            for seed in (0, 1, 2):
                settled = st if (seed or x != 0.7) else None  # seed 0 never settles at 0.7
                out.append({"study": "loss", "series": "Bernoulli", "x": x, "seed": seed,
                            "settling": settled, "residual": 0.03 if settled is None else 1e-3})
        return out
    c = N.Ctx(stored={"links": rows(None)})
    assert N.SPANS["links_break_bernoulli"].make(c) == "between 0.6 and 0.7"
    assert N.SPANS["links_break_bernoulli_detail"].make(c) == (
        "at 0.6 the seeds settle in 11.0 s; at 0.7 no seed settles and the residual is 0.03 rad")
    c = N.Ctx(stored={"links": rows(12.0)})  # two of three seeds settle at 0.7: it still breaks there
    assert N.SPANS["links_break_bernoulli_detail"].make(c).endswith("at 0.7 2 of 3 seeds settle and the residual is 0.03 rad")


def test_writing_the_results_folder_renders_the_readme(tmp_path):
    results, docs, readme = _repo_copy(tmp_path)
    text = readme.read_text(encoding="utf-8")
    m = next(N.SPAN_BLOCK.finditer(text))
    readme.write_text(text.replace(m.group(0), m.group(1) + m.group(5)), encoding="utf-8")  # an emptied block
    args = ["--only", "theory", "--results", str(results), "--readme", str(readme)]
    assert N.main(["--write", "--out", str(tmp_path / "elsewhere"), *args]) == 0
    assert readme.read_text(encoding="utf-8") != text  # another folder: the README is left alone
    assert N.main(["--write", "--out", str(results), *args]) == 0
    assert readme.read_text(encoding="utf-8") == text
