"""Studies: named laws and cases, study files, kept trajectories, the Python API, warnings once."""
import json
import warnings

import pytest

from fts_mj.cli import main
from fts_mj.errors import LawError, ScenarioError
from fts_mj.scenario import tomllib
from fts_mj.studies.study import load_study, make_study, parse_case, plan_study
from fts_mj.studies.sweep import parse_vary

# half-second runs: a generated schedule of cycles of at most 0.4 s fits
SHORT = {"sim.t_final": 0.5, "schedule.clip_to_run": True, "schedule.mu": 0.4}
SHORT_SET = [a for k, v in SHORT.items() for a in ("--set", f"{k}={str(v).lower()}")]
IMPAIRED = "impaired: links.loss=bernoulli links.loss_rate=0.2 links.delay=constant links.delay_min=0.002"
# a law of the user's: the linear baseline under a name of its own (its class attribute)
MINE = "from fts_mj.control.baselines import LinearLaw\n\n\nclass Mine(LinearLaw):\n    name = \"my law\"\n"


def _links(spec):
    links = tomllib.loads(spec.toml)["links"]
    return links["loss"], links["loss_rate"], links["delay"], links["delay_min"]


def test_a_case_is_not_multiplied_into_vary():
    """2 laws x 2 cases x 3 values = 12 runs: each case takes every varied value, and the impaired
    case's loss and delay come together, never the loss alone or the delay alone."""
    st = make_study(varies=[parse_vary("schedule.rest_ratio=0.2,0.5,0.8")], laws=(("paper", "paper"), ("lin", "linear")),
                    cases=[parse_case("ideal:"), parse_case(IMPAIRED)], overrides={**SHORT, "sim.t_final": 1.0})
    _axes, specs = plan_study(st)
    assert len(specs) == 12
    assert [(s.values[0], s.case, s.values[1]) for s in specs[:6]] == [
        ("paper", "ideal", 0.2), ("paper", "ideal", 0.5), ("paper", "ideal", 0.8),
        ("paper", "impaired", 0.2), ("paper", "impaired", 0.5), ("paper", "impaired", 0.8)]
    links = {s.case: set() for s in specs}
    for s in specs:
        links[s.case].add(_links(s))
    assert links == {"ideal": {("none", 0.0, "none", 0.0)}, "impaired": {("bernoulli", 0.2, "constant", 0.002)}}
    with pytest.raises(ScenarioError, match="sets schedule.rest_ratio, which the study varies"):
        make_study(varies=[parse_vary("schedule.rest_ratio=0.2,0.5")], cases=[parse_case("x: schedule.rest_ratio=0.3")])
    with pytest.raises(ScenarioError, match="--case expects NAME: KEY=VALUE"):
        parse_case("links.loss=bernoulli")


def test_a_study_file_reads_laws_cases_vary_and_paths_beside_it(tmp_path):
    (tmp_path / "mine.py").write_text(MINE)
    (tmp_path / "s.toml").write_text(
        'laws = ["paper", "mine.py:Mine"]\nseeds = 2\ntail = 0.2\nkeep = ["law=my law,seed=1"]\n'
        '[set]\n"sim.t_final" = 0.5\nschedule.mu = 0.4\n[vary]\n"schedule.rest_ratio" = "0.2:0.6:3"\n'
        '[cases.ideal]\n[cases.jaco]\nconfig = "jaco"\nlinks.loss = "bernoulli"\nlinks.loss_rate = 0.1\n')
    st = load_study(tmp_path / "s.toml")
    assert st.laws == (("paper", "paper"), ("my law", f"{tmp_path / 'mine.py'}:Mine"))
    assert [c.name for c in st.cases] == ["ideal", "jaco"] and st.cases[1].config == "jaco"
    assert st.cases[1].overrides == {"links.loss": "bernoulli", "links.loss_rate": 0.1}
    assert st.varies[0].values == (0.2, 0.4, 0.6) and st.seeds == 2 and st.overrides["schedule.mu"] == 0.4
    (tmp_path / "bad.toml").write_text('laws = ["paper"]\nvaary = {}\n')
    with pytest.raises(ScenarioError, match="unknown entry 'vaary'"):
        load_study(tmp_path / "bad.toml")


@pytest.fixture(scope="module")
def cli_compare(tmp_path_factory):
    """`fts-mj compare` of the paper's law (labelled PAPER) and a user's law named by its class,
    under an ideal and an impaired case, one varied value, keeping the paper's ideal run."""
    tmp = tmp_path_factory.mktemp("cmp")
    (tmp / "mine.py").write_text(MINE)
    out = tmp / "cli"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = main(["compare", "--laws", f"paper,{tmp / 'mine.py'}:Mine", "--label", "PAPER=paper",
                   "--vary", "schedule.rest_ratio=0.3", "--case", "ideal:", "--case", IMPAIRED, *SHORT_SET,
                   "--keep", "law=PAPER,case=ideal", "--tail", "0.2", "--workers", "1", "--out", str(out)])
    assert rc == 0
    return tmp, out


def test_labels_reach_the_csv_and_the_legends(cli_compare):
    import pandas as pd

    from fts_mj.analysis.plots import study_figure

    _tmp, out = cli_compare
    table = pd.read_csv(out / "compare.csv")
    assert list(table["law"]) == ["PAPER", "PAPER", "my law", "my law"]
    assert list(table["case"]) == ["ideal", "impaired"] * 2
    fig = study_figure(table, "schedule.rest_ratio", metrics=("settling_time_position", "rms_torque"))
    legend = [t.get_text() for lg in fig.legends for t in lg.get_texts()]
    assert legend == ["PAPER, ideal", "PAPER, impaired", "my law, ideal", "my law, impaired"]
    assert "| my law | impaired |" in (out / "compare.md").read_text()


def test_keep_saves_the_chosen_trajectories_beside_the_records(cli_compare):
    import pandas as pd

    from fts_mj.trajectory import Trajectory

    _tmp, out = cli_compare
    table = pd.read_csv(out / "compare.csv")
    kept = table["trajectory"].notna()
    assert list(kept) == [True, False, False, False]  # law=PAPER, case=ideal only
    traj = Trajectory.load(out / table["trajectory"][0])
    assert abs(traj.t[-1] - 0.5) < 2e-3 and traj.n_agents == 4  # logged to the last step before t_final
    # the same run as the table's row: its final error is the row's, to the last digit
    assert traj.position_error[-1] == pytest.approx(table["final_position_error"][0], rel=1e-12)
    assert sorted(p.suffix for p in (out / "runs").iterdir()).count(".npz") == 1


def test_python_compare_returns_the_same_table_as_the_cli(cli_compare):
    import pandas as pd

    import fts_mj

    tmp, out = cli_compare
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        table, records = fts_mj.compare(laws={"PAPER": "paper", "my law": f"{tmp / 'mine.py'}:Mine"},
                                        vary={"schedule.rest_ratio": [0.3]}, overrides=SHORT, tail=0.2,
                                        cases={"ideal": {}, "impaired": {"links.loss": "bernoulli",
                                                                         "links.loss_rate": 0.2, "links.delay": "constant",
                                                                         "links.delay_min": 0.002}},
                                        keep="law=PAPER,case=ideal", workers=1, progress=False, plots=False,
                                        out=tmp / "api")
    pd.testing.assert_frame_equal(table, pd.read_csv(out / "compare.csv"))
    assert [json.loads(p.read_text())["values"][0] for p in records] == ["paper", "paper"] + [f"{tmp / 'mine.py'}:Mine"] * 2


def test_each_warning_is_printed_once_with_a_count_and_only_for_the_paper_law(tmp_path, capsys):
    """Two laws, a loss case over two values: the loss warning of Theorem 2 is one line, counted
    over the runs of the paper's law only (2 of 4: the theorem says nothing about the linear law);
    --quiet prints none."""
    args = ["--vary", "schedule.rest_ratio=0.2,0.3", "--case", "lossy: links.loss=bernoulli links.loss_rate=0.2",
            *SHORT_SET, "--tail", "0.2", "--workers", "1", "--out", str(tmp_path / "w")]
    with warnings.catch_warnings():
        warnings.simplefilter("always")  # not the test suite's filter: what a user's shell shows
        rc = main(["compare", "--laws", "paper,linear", *args])
    assert rc == 0
    err = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    loss = [line for line in err if "links.loss = 'bernoulli'" in line]
    assert len(loss) == 1 and loss[0].endswith("(in 2 of 4 runs)"), err
    assert len(err) == len(set(err)) and not any(".py:" in line for line in err), err
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        rc = main(["compare", "-q", "--laws", "paper,linear", *args])
    captured = capsys.readouterr()
    assert rc == 0 and captured.err == "" and "4 found" in captured.out  # --quiet: no warnings; resumed


def test_label_errors_are_one_line(tmp_path):
    from fts_mj.studies.compare import law_labels

    with pytest.raises(LawError, match="two laws are labelled 'x'"):
        law_labels(["paper", "linear"], {"paper": "x", "linear": "x"})


def test_plot_draws_series_study_and_torque_figures_in_the_paper_style(cli_compare, tmp_path, capsys):
    import numpy as np
    import pandas as pd

    from fts_mj.analysis.plots import series_figure, study_figure
    from fts_mj.trajectory import Trajectory

    _tmp, out = cli_compare
    npz = out / pd.read_csv(out / "compare.csv")["trajectory"][0]
    assert main(["plot", "series", str(npz), "--array", "x", "--agents", "1,2", "--joints", "1",
                 "--out", str(tmp_path / "s.pdf")]) == 0
    assert main(["plot", "study", str(out), "--width", "double", "--out", str(tmp_path / "t.pdf")]) == 0
    assert main(["plot", "torque", str(npz), "--out", str(tmp_path / "q.svg")]) == 0
    assert all((tmp_path / f).read_bytes().startswith(m) for f, m in (("s.pdf", b"%PDF"), ("t.pdf", b"%PDF"),
                                                                       ("q.svg", b"<?xml")))
    capsys.readouterr()
    assert main(["plot", "series", str(npz), "--array", "nope", "--out", str(tmp_path / "x.pdf")]) == 2
    err = capsys.readouterr().err.strip()
    assert "--array 'nope' is not a logged array" in err and len(err.splitlines()) == 1
    fig = series_figure(Trajectory.load(npz), "x", [(0.1, 0.2)], agents=[1, 2], joints=[1])
    ax = fig.axes[0]
    assert tuple(fig.get_size_inches())[0] == 3.5 and ax.yaxis.label.get_fontfamily()[0] == "serif"
    assert "[rad]" in ax.get_ylabel() and "[s]" in ax.get_xlabel() and ax.get_title() == ""
    assert [t.get_text() for lg in fig.legends for t in lg.get_texts()] == ["rest (no communication)", "arm 1",
                                                                            "arm 2", "leader"]
    # two laws that never settle at the same rest ratios: their marks in the "never" row lie apart
    rows = [{"law": law, "schedule.rest_ratio": x, "seed": 0, "t_final": 1.0, "settling_time_position": None,
             "tail_velocity_error": 0.1} for law in ("a", "b") for x in (0.2, 0.4)]
    marks = [np.asarray(line.get_xdata()) for line in study_figure(rows, "schedule.rest_ratio").axes[0].lines
             if line.get_linestyle() == "None"]
    assert len(marks) == 2 and (np.abs(marks[0] - marks[1]) > 0.005).all()


def test_a_study_file_of_a_sweep_with_cases_runs_and_a_rerun_computes_nothing(tmp_path, capsys):
    """No laws: a sweep of the scenario's own law, two cases x two values = 4 rows with a case
    column; the study file is copied beside its table; the rerun resumes every run."""
    study = tmp_path / "s.toml"
    study.write_text('tail = 0.2\n[set]\n"sim.t_final" = 0.5\n"schedule.clip_to_run" = true\n"schedule.mu" = 0.4\n'
                     '[vary]\n"schedule.rest_ratio" = [0.2, 0.3]\n[cases.ideal]\n[cases.lossy]\n'
                     'links.loss = "bernoulli"\nlinks.loss_rate = 0.2\n')
    out = tmp_path / "out"
    assert main(["study", str(study), "--out", str(out), "--workers", "1", "--no-plots"]) == 0
    assert "4 runs" in capsys.readouterr().out
    lines = (out / "results.csv").read_text().splitlines()
    assert lines[0].startswith("case,schedule.rest_ratio,seed,") and len(lines) == 5
    assert [line.split(",")[:2] for line in lines[1:]] == [["ideal", "0.2"], ["ideal", "0.3"], ["lossy", "0.2"],
                                                           ["lossy", "0.3"]]
    assert (out / "study.toml").read_text() == study.read_text()
    assert main(["study", str(study), "--out", str(out), "--workers", "1", "--no-plots"]) == 0
    assert "4 found in" in (again := capsys.readouterr().out) and "0 computed" in again


def test_the_public_api_is_listed_and_printed_briefly(paper):
    import pydoc

    import fts_mj
    from conftest import blank_trajectory

    assert {"simulate", "Result", "Trajectory", "sweep", "compare", "study"} <= set(dir(fts_mj))
    text = pydoc.render_doc(fts_mj, renderer=pydoc.plaintext)
    assert all(f"{name}(" in text for name in ("simulate", "sweep", "compare", "study"))
    shown = repr(blank_trajectory(5, 4))
    assert len(shown.splitlines()) <= 4 and "array(" not in shown and "4 arms x 2 joints, 5 logged steps" in shown
    assert paper.replace({"sim.t_final": 2.0}).source.endswith("paper.toml with sim.t_final replaced")
    assert paper.replace().source == paper.source
