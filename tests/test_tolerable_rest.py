"""The tolerable-rest study's pieces: periodic schedules of the class, the bisection's logic,
the Markdown table from a results file."""
from __future__ import annotations

import pytest

from fts_mj.network.schedule import schedule_from_intervals
from fts_mj.studies import tolerable_rest as tr


def test_periodic_schedule_has_every_cycle_at_the_ratio():
    iv = tr.periodic(0.8, 1.0, 1e-3, 20.0, 0.2, 2.0)
    assert iv[:2] == [[0.2, 1.0], [1.2, 2.0]] and len(iv) == 20
    s = schedule_from_intervals(iv, 20.0, clip=False, dt=1e-3)
    assert max(s.rest_ratios) == pytest.approx(0.8, abs=1e-12) and min(s.rest_ratios) == pytest.approx(0.8, abs=1e-12)
    assert tr.periodic(0.8, 0.5, 1e-3, 20.0, 0.2, 2.0) is None  # communication 0.1 s < rho
    assert tr.periodic(0.8, 2.5, 1e-3, 20.0, 0.2, 2.0) is None  # a cycle longer than mu


def test_bisection_brackets_the_smallest_violating_eps(monkeypatch, tmp_path):
    threshold = 0.71  # a fake method that violates exactly from here on

    def fake(method, law, eps, cfg, out, backend):
        return eps >= threshold, threshold - eps, 1, 0.0, f"eps = {eps}", 1

    monkeypatch.setattr(tr, "_check", fake)
    cfg = {"lo": 0.3, "hi": 0.95, "steps": 5}
    r = tr.bisect("random", "paper", cfg, tmp_path, None, lambda m: None)
    lo, hi = r["bracket"]
    assert lo < threshold <= hi and hi - lo == pytest.approx(0.65 / 2 ** 5, rel=1e-4)
    assert r["eps_violating"] == hi and r["worst"] == (hi, f"eps = {hi}")
    assert [c["eps"] for c in r["checks"]][:2] == [0.95, 0.625]
    threshold = 0.99  # never violated up to hi: one check, no answer
    r = tr.bisect("random", "paper", cfg, tmp_path, None, lambda m: None)
    assert r["eps_violating"] is None and len(r["checks"]) == 1


def test_table_renders_each_law_from_the_results():
    results = {"requirement": tr.requirement(),
               "config": {**tr.FULL, "periods": [1.0], "t_final": 20.0, "seed": 0, "cycles": 2},
               "provenance": {"git_revision": "abcdef1234567"},
               "laws": {"paper": {"bounds": {"theorem2": 0.5676, "feasibility": 0.8362},
                                  "config": {"budget": 16, "seeds": 6, "steps": 3},
                                  "methods": {"periodic": {"eps_violating": 0.7875, "bracket": [0.7063, 0.7875],
                                                           "checks": [{"eps": 0.7875, "runs": 4, "wall_s": 10.0},
                                                                      {"eps": 0.7063, "runs": 3, "wall_s": 5.5}]},
                                              "cma": {"eps_violating": 0.3812, "bracket": [0.3, 0.3812],
                                                      "checks": [{"eps": 0.3812, "runs": 2, "wall_s": 1.0}]},
                                              "random": {"eps_violating": None, "bracket": [0.95, None],
                                                         "checks": [{"eps": 0.95, "runs": 16, "wall_s": 30.0}]}}}}}
    text = tr.table(results)
    assert "| periodic schedules (worst P) | 0.7875 | (0.7063, 0.7875] | 7 | 16 |" in text
    assert "| random search | none up to 0.95 | > 0.9500 | 16 | 30 |" in text
    assert "| CMA-ES | 0.3812 | <= 0.3812 (0.3 not run) | 2 | 1 |" in text  # the lower end was never run
    assert "| Theorem 2's bound l1/(l1+l2) | 0.5676 |" in text and "abcdef1234" in text


def test_a_run_for_some_laws_keeps_the_others_with_their_own_revision(tmp_path):
    import json

    cfg = {**tr.FULL, "periods": list(tr.FULL["periods"]), "quick": False, "t_final": 20.0, "seed": 0, "cycles": 2}
    entry = {"bounds": {}, "methods": {"random": {"checks": [{"eps": 0.95, "runs": 1, "wall_s": 2.0}]}}}
    old = {"config": {**cfg, "slow_laws": {}}, "provenance": {"git_revision": "old1234567"},
           "laws": {"paper": dict(entry), "mei_ren_ma": dict(entry)}}
    (tmp_path / "falsify.json").write_text(json.dumps(old))
    said = []
    results = {"config": dict(cfg), "provenance": {"git_revision": "new7654321"}, "laws": {}}
    tr._keep_other_laws(results, tmp_path / "falsify.json", ["mei_ren_ma"], said.append)
    assert list(results["laws"]) == ["paper"] and not said  # the law rerun is not kept from the old file
    assert results["laws"]["paper"]["provenance"]["git_revision"] == "old1234567"
    results = {"config": {**cfg, "t_final": 30.0}, "provenance": {}, "laws": {}}
    tr._keep_other_laws(results, tmp_path / "falsify.json", ["mei_ren_ma"], said.append)
    assert results["laws"] == {} and "another configuration" in said[0]  # another study: nothing kept


def test_the_docs_table_is_the_one_the_results_file_prints():
    """docs/falsification.md quotes the study's tables as a generated block: it must be exactly
    what ``--table results/falsify.json`` prints (a recomputed study that is not rendered fails)."""
    import json
    import re
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    page = (repo / "docs" / "falsification.md").read_text(encoding="utf-8")
    block = re.search(r"<!-- numbers: results/falsify\.json [^>]*-->(.*?)<!-- /numbers -->", page, re.S)
    assert block, "docs/falsification.md has no results/falsify.json block"
    results = json.loads((repo / "results" / "falsify.json").read_text())
    assert block.group(1).strip() == tr.table(results).strip()
    assert set(results["laws"]) == set(tr.LAWS)  # every law of the study has its row
