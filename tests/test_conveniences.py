"""Issue 10, rule 8: what a newcomer looks for (--version, keys, --csv, figure formats,
colours and legends, sweep labels, Result's repr, returned Figures, help texts)."""
import csv
import json
import math
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest

import fts_mj
from fts_mj.cli import COMMANDS, main
from fts_mj.errors import OutputError, ScenarioError
from fts_mj.scenario import SECTIONS, all_keys, load_scenario, schema

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--set", "sim.t_final=0.2", "--set", "schedule.clip_to_run=true"]


@pytest.fixture(scope="module")
def short_run():
    sc = load_scenario(overrides={"sim.t_final": 0.05, "schedule.clip_to_run": True})
    return fts_mj.simulate(sc)


# -- --version ------------------------------------------------------------------------------------

def test_version_is_single_sourced(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"fts-mj {fts_mj.__version__}"
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "fts_mj.version.__version__"}
    from importlib.metadata import version

    assert version("fts-mj") == fts_mj.__version__  # the installed metadata agrees


# -- keys -------------------------------------------------------------------------------------------

def test_keys_lists_every_key_of_a_resolved_scenario_toml(capsys, tmp_path):
    assert main(["keys", "--json"]) == 0
    listed = [row["key"] for row in json.loads(capsys.readouterr().out)]
    assert len(listed) == len(set(listed)) == len(all_keys())
    for sc in (load_scenario(), load_scenario(overrides={"schedule.rest_ratio": 0.4, "schedule.mu": 1.5,
                                                          "network.estimator_pins": [2]})):
        resolved = tomllib.loads(sc.to_toml())
        in_toml = {f"{s}.{k}" for s, table in resolved.items() for k in table}
        assert in_toml == set(listed)
        # the words that stand for None read back to the same scenario
        path = tmp_path / "resolved.toml"
        path.write_text(sc.to_toml())
        assert load_scenario(path) == sc
    assert main(["keys"]) == 0
    table = capsys.readouterr().out
    for key in listed:
        assert f"\n{key} " in table
    for words in ("rest ratio", "rule: <= sim.t_final", "> 0, finite", "rad/s"):
        assert words in table


def test_every_optional_key_has_a_toml_word_for_none():
    import typing
    from dataclasses import fields

    for section, cls in SECTIONS.items():
        hints = typing.get_type_hints(cls)
        for f in fields(cls):
            if type(None) in typing.get_args(hints[f.name]):
                assert f.metadata["none"], f"{section}.{f.name}"
    assert load_scenario(overrides={"schedule.rest_ratio": "off"}).schedule.rest_ratio is None
    with pytest.raises(ScenarioError, match=r"'schedule.rest_ratio' must be a number or \"off\""):
        load_scenario(overrides={"schedule.rest_ratio": "of"})


def _bad(range_text: str) -> float:
    """A number outside each range of the schema."""
    return {"> 0, finite": -1.0, "(0, 1)": 1.0, "[0, 1]": 1.5, "finite": math.nan, "integer >= 1": 0,
            "integer >= 0": -1, ">= 0, finite (0 = exact sig)": -0.1, ">= 0, finite": -0.5,
            "[0, 1)": 1.0, ">= 1, finite": 0.5, "integer in 1..4096": 4097}[range_text]


def _with_first_number(row, bad):
    default = row["default"]
    if isinstance(default, str) and row["type"].startswith(("number", "integer")):  # an optional number, now "off"/"auto"
        return bad
    if isinstance(default, str):  # "random" / "zeros": a list of one pair per agent
        return [[bad, 0.0]] + [[0.0, 0.0]] * 3
    if isinstance(default, list) and default and isinstance(default[0], list):
        return [[bad, *default[0][1:]]] + default[1:]
    if isinstance(default, list):
        return [bad, *default[1:]]
    return bad


@pytest.mark.parametrize("row", [r for r in schema() if r["range"]], ids=lambda r: r["key"])
def test_the_range_keys_lists_is_the_range_validation_enforces(row):
    from dataclasses import fields

    section, _, name = row["key"].partition(".")
    rng = {f.name: f for f in fields(SECTIONS[section])}[name].metadata["range"]
    assert rng.text == row["range"]
    with pytest.raises(ScenarioError) as exc:
        load_scenario(overrides={row["key"]: _with_first_number(row, _bad(row["range"]))})
    assert f"scenario key '{row['key']}' {rng.message}, got" in str(exc.value)


# -- trajectory.csv ---------------------------------------------------------------------------------

def test_trajectory_csv_has_one_row_per_logged_step(short_run, tmp_path):
    traj = short_run.trajectory
    traj.save(tmp_path / "t.csv")
    with open(tmp_path / "t.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(traj) == 50
    assert {"t", "communicating", "x0[1]", "x[2][1]", "x[4][2]", "tau[1][2]", "s[3][1]"} <= set(rows[0])
    assert "x[0][1]" not in rows[0] and "x[5][1]" not in rows[0]  # agents 1..N, joints 1..2
    np.testing.assert_array_equal([float(r["x[2][1]"]) for r in rows], traj.x[:, 1, 0])  # exact (repr)
    np.testing.assert_array_equal([float(r["t"]) for r in rows], traj.t)
    assert [r["communicating"] == "1" for r in rows] == list(traj.communicating)


def test_trajectory_save_picks_the_format_by_suffix(short_run, tmp_path):
    short_run.trajectory.save(tmp_path / "t.npz")
    back = fts_mj.Trajectory.load(tmp_path / "t.npz")
    np.testing.assert_array_equal(back.x, short_run.trajectory.x)
    for name in ("t.txt", "t", "t.npy"):
        with pytest.raises(OutputError, match="the suffix picks the format, .npz or .csv"):
            short_run.trajectory.save(tmp_path / name)
        assert not (tmp_path / name).exists()


def test_run_csv_and_figure_formats(tmp_path):
    import matplotlib.image

    out = tmp_path / "r"
    assert main(["run", *SHORT, "--out", str(out), "--csv", "--no-video", "--figure-format", "png,svg",
                 "--dpi", "50"]) == 0
    assert (out / "trajectory.csv").exists()
    for stem in ("fig3_estimator", "fig4_position", "fig5_velocity"):
        assert (out / f"{stem}.svg").read_text().lstrip().startswith("<?xml")
        assert not (out / f"{stem}.pdf").exists()
    h, w = matplotlib.image.imread(out / "fig4_position.png").shape[:2]
    assert h == 6 * 50  # figure height 6 in at --dpi 50


def test_bad_figure_format_is_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", "--figure-format", "png,gif"])
    assert exc.value.code == 2
    assert "comma-separated list of png, pdf, svg" in capsys.readouterr().err


# -- colours and legends ------------------------------------------------------------------------------

def _lab(rgb):
    """sRGB (0..1) -> CIE L*a*b* (D65)."""
    c = np.asarray(rgb, float)
    c = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    xyz = c @ np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]]).T
    xyz = xyz / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])], -1)


def test_twenty_arm_colours_are_distinct_and_not_grey():
    from fts_mj.media.render import EDGE_OFF, GHOST_RGBA
    from fts_mj.model.scene import arm_color

    lab = _lab([arm_color(i) for i in range(20)])
    d = np.linalg.norm(lab[:, None] - lab[None], axis=-1) + np.eye(20) * 1e9
    assert d.min() >= 18.0  # CIE76 Delta E: clearly different colours side by side
    assert np.hypot(lab[:, 1], lab[:, 2]).min() >= 30.0  # chroma: every grey has 0
    for grey in (GHOST_RGBA[:3], EDGE_OFF[:3], (0.85, 0.85, 0.85)):  # ghost, resting link, rest shading
        assert np.linalg.norm(lab - _lab(grey), axis=-1).min() >= 30.0


@pytest.mark.parametrize("n", [4, 20])
def test_legends_cover_no_data(n):
    from fts_mj.analysis.plots import position_figure
    from conftest import blank_trajectory

    traj = blank_trajectory(100, n)
    traj.t[:] = np.linspace(0, 1, 100)
    traj.x[:] = np.random.default_rng(0).uniform(0, 2, (100, n, 2))
    fig = position_figure(traj, [(0.2, 0.4)])
    fig.draw_without_rendering()
    legend = next(a.get_legend() for a in fig.axes if a.get_legend())
    box = legend.get_window_extent()
    assert len(legend.get_texts()) == n + 2  # every arm, the leader, the rest shading
    for ax in fig.axes:
        assert not box.overlaps(ax.get_window_extent())
    assert box.x1 <= fig.bbox.x1 + 1 and box.y0 >= -1  # and it lies inside the figure


# -- sweep figures ----------------------------------------------------------------------------------

def test_sweep_figures_use_words_units_and_the_seeds_of_the_records(tmp_path):
    from fts_mj.studies.sweep import Vary, sweep_figures

    rows = []
    for eps in (0.2, 0.4):
        for seed in (3, 4, 5):
            rows.append({"schedule.rest_ratio": eps, "seed": seed, "t_final": 15.0, "complete": True,
                         "settling_time_position": 5.0 + eps, "settling_time_velocity": 6.0 + eps,
                         "bound_T": 40.0, "bound_T_best": 30.0, "rest_ratio_max": eps, "epsilon_tolerable": 0.5676,
                         "epsilon_max_feasible": 0.6, "tail_velocity_error": 1e-3 * (1 + seed)})
    figs = sweep_figures(rows, [Vary("schedule.rest_ratio", (0.2, 0.4))], tmp_path, tail=2.5, paths=False)
    settling, residual = (f.axes[0] for f in figs)
    for ax in (settling, residual):
        assert ax.get_xlabel() == "rest ratio ε"
        assert "3 seeds: 3-5" in ax.get_title()
    assert "tail: the last 2.5 s of each run" in residual.get_title()
    written = sweep_figures(rows, [Vary("schedule.rest_ratio", (0.2, 0.4))], tmp_path, formats=("pdf",))
    assert [p.name for p in written] == ["settling_time.pdf", "residual.pdf"]
    from fts_mj.scenario import axis_label

    assert axis_label("sim.dt") == "time step dt [s]" and axis_label("P [s]") == "P [s]"


# -- Result, figures for notebooks --------------------------------------------------------------------

def test_result_repr_is_a_few_lines(short_run):
    text = repr(short_run)
    lines = text.splitlines()
    assert 2 <= len(lines) <= 6 and all(len(line) <= 130 for line in lines)
    assert "4 arms" in lines[0] and "50 logged steps" in lines[0] and "settling" in text


def test_plotting_functions_return_figures_and_save_when_given_a_path(short_run, tmp_path):
    from matplotlib.figure import Figure

    from fts_mj.analysis.plots import estimator_figure, position_figure, velocity_figure

    rest = short_run.metrics["rest_intervals"]
    for make in (estimator_figure, position_figure, velocity_figure):
        assert isinstance(make(short_run.trajectory, rest), Figure)
    fig = position_figure(short_run.trajectory, rest, tmp_path / "p.png", formats=("png", "pdf"))
    assert isinstance(fig, Figure)
    assert (tmp_path / "p.png").stat().st_size > 1000 and (tmp_path / "p.pdf").read_bytes()[:4] == b"%PDF"


# -- help -------------------------------------------------------------------------------------------

@pytest.fixture
def no_work(monkeypatch):
    """Any simulation or report raises: --help must return before reaching them."""
    import fts_mj.api
    import fts_mj.simulation
    import fts_mj.studies.dynamics
    import fts_mj.studies.sweep

    def refuse(*a, **k):
        raise AssertionError("--help ran the work")

    # the package's lazy fts_mj.simulate before fts_mj.api's: read after it, it would resolve to
    # (and be restored as) the refusing stand-in, for every later test in this process
    for mod, name in ((fts_mj.simulation, "run"), (fts_mj, "simulate"), (fts_mj.api, "simulate"), (fts_mj.studies.sweep, "run_sweep"),
                      (fts_mj.studies.dynamics, "compute_report")):
        monkeypatch.setattr(mod, name, refuse)


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_command_help_ends_with_an_example_and_runs_nothing(command, capsys, no_work):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    tail = text.rstrip().splitlines()
    assert tail[-2] == "example:" and tail[-1].strip().startswith("fts-mj ")


@pytest.mark.parametrize("script", ["make_paper_media.py", "periodic_rest_ratio.py", "bench_video.py"])
def test_script_options_have_help_and_help_runs_nothing(script, monkeypatch, capsys, no_work):
    import argparse

    seen = []
    real = argparse.ArgumentParser.parse_args

    def check(self, args=None, namespace=None):
        seen.extend(a for a in self._actions if not a.help)
        return real(self, ["--help"], namespace)

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", check)
    monkeypatch.setattr(sys, "argv", [script, "--help"])
    with pytest.raises(SystemExit) as exc:
        runpy.run_path(str(ROOT / "scripts" / script), run_name="__main__")
    assert exc.value.code == 0
    assert not seen, [a.option_strings for a in seen]
    assert "example:" in capsys.readouterr().out


def test_dynamics_figures_take_the_formats_and_keep_the_png_report_md_embeds(tmp_path):
    from fts_mj.studies.dynamics import plot_trajectory_difference

    t = np.linspace(0, 2, 50)
    cmp = {"t": t, "dx": 1e-9 * np.exp(5 * t), "dv": 1e-8 * np.exp(5 * t), "summary": {"separation_time_s": 1.5}}
    path = plot_trajectory_difference(cmp, [(0.5, 1.0)], tmp_path / "d.png", formats=("svg",), dpi=40)
    assert path == tmp_path / "d.png" and path.exists() and (tmp_path / "d.svg").exists()
    assert not (tmp_path / "d.pdf").exists()


@pytest.mark.parametrize("args, names", [(["--period", "0"], "--period"), (["--period", "two"], "--period"),
                                         (["--eps", "foo"], "--eps"), (["--eps", "0:0.9:5"], "--eps"),
                                         (["--set", "gain.k1=1"], "'gains'")])
def test_periodic_script_refuses_bad_options_in_one_line(args, names, monkeypatch, capsys, no_work):
    # --period 0 used to loop forever building an endless interval list; the others were tracebacks
    monkeypatch.setattr(sys, "argv", ["periodic_rest_ratio.py", "--out", "unused", *args])
    with pytest.raises(SystemExit) as exc:
        runpy.run_path(str(ROOT / "scripts" / "periodic_rest_ratio.py"), run_name="__main__")
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("periodic_rest_ratio: error:") and names in err[0], err


def test_scripts_print_warnings_as_one_line(monkeypatch, capsys):
    import warnings

    from fts_mj.cli import one_line_warnings

    monkeypatch.setattr(warnings, "showwarning", warnings.showwarning)  # restored after the test
    one_line_warnings("make_paper_media")
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        for _ in range(2):
            warnings.warn("rest ratio too large", fts_mj.TheoryWarning)
    assert capsys.readouterr().err.splitlines() == ["make_paper_media: warning: rest ratio too large"]
    for script in ("make_paper_media.py", "periodic_rest_ratio.py", "bench_video.py"):
        assert 'one_line_warnings("' in (ROOT / "scripts" / script).read_text(), script
