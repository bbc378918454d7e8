"""The compile profile's grouping of numba's passes (fts_mj/studies/compile_profile.py): the
probe's child is replaced by a recorded answer, so this checks the arithmetic, not a compile."""
import json
from types import SimpleNamespace

import pytest

from fts_mj.studies import compile_profile as cp


def test_the_passes_are_grouped_by_what_they_do_and_nothing_is_lost(monkeypatch):
    passes = {"0_translate_bytecode": 0.5, "10_inline_inlinables": 4.0, "17_nopython_type_inference": 3.0,
              "24_native_lowering": 8.0, "14_reconstruct_ssa": 0.25}
    answer = {"compile_s": 16.0, "llvm_s": 7.0, "nested_s": 2.0, "nested": 8, "passes": passes}
    seen = []

    def fake_run(cmd, env, **kw):
        seen.append(env.get("NUMBA_OPT"))
        assert env["NUMBA_CACHE_DIR"]  # an empty cache of its own
        return SimpleNamespace(returncode=0, stdout="noise\n" + json.dumps(answer) + "\n", stderr="")

    monkeypatch.setattr(cp.subprocess, "run", fake_run)
    monkeypatch.setenv("NUMBA_OPT", "2")  # the caller's own level does not leak into the default probe
    got = cp.compile_profile()
    assert seen == [None, "0"]
    d = got["default"]
    assert d["phases"] == {"inline": 4.0, "typing": 3.0, "lowering": 8.0, "other": pytest.approx(0.75)}
    assert d["chunk_s"] == pytest.approx(sum(passes.values()))
    assert sum(d["phases"].values()) == pytest.approx(d["chunk_s"], rel=1e-12)
    assert d["compile_s"] == 16.0 and d["llvm_s"] == 7.0 and d["nested"] == 8


def test_a_failed_probe_says_so(monkeypatch):
    monkeypatch.setattr(cp.subprocess, "run",
                        lambda *a, **k: SimpleNamespace(returncode=1, stdout="", stderr="Traceback\nAttributeError: x"))
    with pytest.raises(RuntimeError, match="compile probe failed .NUMBA_OPT=None.*AttributeError: x"):
        cp.compile_profile()
