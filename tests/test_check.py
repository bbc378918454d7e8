"""fts-mj check: exit 0 when every requirement holds, 1 when one fails, 2 on a bad formula;
on a fresh run and on a finished run's folder."""
from __future__ import annotations

import json

import pytest

from fts_mj.cli import main

SHORT = ["--set", "sim.t_final=2", "--set", "schedule.clip_to_run=true"]
# the paper's run starts 2.5 rad off (agent 2's first joint) and closes in within 2 s
HOLDS = "start: always[0, 0.05] (e_x >= 2)"
FAILS = "late: always[1.5, end] (e_x <= 0.01)"


def test_check_exits_0_when_all_hold_and_1_when_one_fails(tmp_path, capsys):
    assert main(["check", *SHORT, "--require", HOLDS]) == 0
    out = capsys.readouterr().out
    assert "PASS  start" in out and "1 hold, 0 fail" in out
    assert main(["check", *SHORT, "--require", HOLDS, "--require", FAILS]) == 1
    out = capsys.readouterr().out
    assert "PASS  start" in out and "FAIL  late" in out and "1 hold, 1 fail" in out


def test_check_reads_a_scenario_file_and_a_run_folder(tmp_path, capsys):
    f = tmp_path / "req.toml"
    f.write_text(f'[sim]\nt_final = 2.0\n[schedule]\nclip_to_run = true\n[[requirements]]\nname = "late"\n'
                 f'formula = "{FAILS.split(": ", 1)[1]}"\n')
    assert main(["check", "--config", str(f), "--json"]) == 1
    rob = json.loads(capsys.readouterr().out)["late"]
    assert rob < 0
    run = tmp_path / "run"
    assert main(["run", "--config", str(f), "--out", str(run), "--no-video", "--no-figures"]) == 0
    capsys.readouterr()
    assert main(["check", "--from", str(run), "--json"]) == 1  # the folder's own requirement
    assert json.loads(capsys.readouterr().out)["late"] == rob  # the same run, the same robustness
    assert main(["check", "--from", str(run), "--require", HOLDS.replace("start", "late")]) == 0  # replaced


@pytest.mark.parametrize("require, words", [
    ("late: always[1.5, end] (e_q <= 0.01)", "requirement 'late' uses the unknown signal 'e_q'"),
    ("no formula here", "--require expects 'NAME: FORMULA'"),
])
def test_check_bad_requirement_is_exit_2_one_line(capsys, require, words):
    assert main(["check", *SHORT, "--require", require]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("fts-mj check: error: ") and words in err[-1]


def test_check_without_requirements_is_refused(capsys):
    assert main(["check", *SHORT]) == 2
    assert "no requirements to check" in capsys.readouterr().err


def test_check_help_shows_how_to_check_a_scenario_file(capsys):
    with pytest.raises(SystemExit):
        main(["check", "--help"])
    out = capsys.readouterr().out
    assert "fts-mj check --config examples/requirements.toml" in out.strip().splitlines()[-1]
