"""The paper's figures are placed by grid_layout, without a layout engine, where matplotlib's
constrained layout puts them: the same pixels as the figures constrained layout draws (what
main drew before), for the paper's two joints, for a 7-DoF arm (a 4 x 2 grid with one cell
hidden and a suptitle) and for a team whose legend takes two columns; and paper_figures,
which draws the three on one canvas, writes each as drawn on its own; and the mathtext the
figure worker parses ahead is all the figures parse."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import blank_trajectory


def _trajectory(n: int, dof: int, steps: int = 3001):
    """A run of ``n`` arms with ``dof`` joints: decaying swings and a decaying estimator error,
    each arm and joint its own amplitude (so the tick labels differ between panels)."""
    import dataclasses

    traj = blank_trajectory(steps, n)
    t = np.linspace(0.0, 15.0, steps)
    rng = np.random.default_rng(dof * 100 + n)
    amp = rng.uniform(0.3, 3.0, (1, n, dof))
    tt = t[:, None, None]
    x = amp * np.sin(1.5 * tt + rng.uniform(0, 6, (1, n, dof))) * np.exp(-tt / 4)
    fields = {k: np.zeros((steps, n, dof)) for k in ("tau", "phi", "psi", "s")}
    return dataclasses.replace(
        traj, t=t, x=x, xd=np.gradient(x, t, axis=0), x0=0.5 * np.sin(0.5 * t)[:, None] * np.ones(dof),
        xd0=0.25 * np.cos(0.5 * t)[:, None] * np.ones(dof), vhat=amp * np.exp(-1.3 * tt) * (1.1 + np.sin(9 * tt)), **fields)


def _pixels(fig, dpi: int) -> np.ndarray:
    import io

    import PIL.Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return np.asarray(PIL.Image.open(buf)).astype(int)


def _constrained(stem, traj, rest, dpi, monkeypatch):
    """The figure as constrained layout places it: the same content, no grid_layout, the engine on."""
    from fts_mj.analysis import plots

    with monkeypatch.context() as m:
        m.setattr(plots, "grid_layout", lambda *a, **k: None)
        fig = plots._paper(stem, traj, rest, dpi=dpi)
    fig.set_layout_engine("constrained")
    return fig


@pytest.mark.parametrize("n, dof", [(4, 2), (3, 7), (14, 2)])
@pytest.mark.parametrize("stem", ["fig3_estimator", "fig4_position"])
def test_grid_layout_draws_what_constrained_layout_draws(stem, n, dof, monkeypatch):
    """Placed by grid_layout and by constrained layout: every axes within 0.01 px of the other's
    place, and the PNG pixels (at the run's 120 dpi) the same on all but 0.01 % of the image, by
    at most 8 of 255 levels on any (on these cases: none differ)."""
    from fts_mj.analysis import plots

    traj, rest, dpi = _trajectory(n, dof), [(2.0, 3.5), (8.0, 8.6)], 120
    ours = plots._paper(stem, traj, rest, dpi=dpi)
    assert ours.get_layout_engine() is None  # drawn once: no layout engine to run at draw time
    ref = _constrained(stem, traj, rest, dpi, monkeypatch)
    a, b = _pixels(ours, dpi), _pixels(ref, dpi)  # the reference is laid out while it is written
    size = np.tile(ours.bbox.size, 2)
    for ax_ours, ax_ref in zip(ours.axes, ref.axes):
        np.testing.assert_allclose(np.array(ax_ours.get_position().extents) * size,
                                   np.array(ax_ref.get_position().extents) * size, atol=0.01)
    assert a.shape == b.shape
    diff = np.abs(a - b).max(axis=2)
    assert (diff > 0).mean() < 1e-4 and diff.max() <= 8, f"{(diff > 0).mean():.2%} of the pixels differ, by up to {diff.max()}"


def test_paper_figures_on_one_canvas_are_each_as_drawn_alone(tmp_path):
    """The three figures drawn one after the other on one canvas (paper_figures) are byte for byte
    the files of each drawn alone (only=...), so nothing of one figure is left in the next."""
    from fts_mj.analysis.plots import paper_figures
    from fts_mj.runfolder import FIGURES

    traj, rest = _trajectory(4, 2), [(2.0, 3.5)]
    together = paper_figures(traj, rest, tmp_path / "together")
    for path, stem in zip(together, FIGURES):
        (alone,) = paper_figures(traj, rest, tmp_path / stem, only=(stem,))
        assert path.read_bytes() == alone.read_bytes(), f"{stem} differs"


def test_a_public_figure_keeps_matplotlibs_default_dpi():
    """position_figure's Figure, placed for the dpi it is written at, is shown at matplotlib's
    default dpi (a notebook displays it as before) and carries no layout engine."""
    import matplotlib

    from fts_mj.analysis.plots import position_figure

    fig = position_figure(_trajectory(2, 2), [(1.0, 2.0)])
    assert fig.dpi == matplotlib.rcParams["figure.dpi"] and fig.get_layout_engine() is None


def test_text_parsed_ahead_leaves_the_figures_nothing_to_parse():
    """After prepare_text (what the figure worker does while it waits), drawing the paper's
    three figures of a run, a log axis over six decades included, parses no mathtext string:
    every one was parsed ahead, for the font and dpi it is drawn at. The pixels are those of
    figures drawn without it."""
    from matplotlib.mathtext import MathTextParser

    from fts_mj.analysis import plots

    traj, rest = _trajectory(4, 2), [(2.0, 3.5)]
    plain = [_pixels(plots._paper(stem, traj, rest, dpi=120), 120) for stem in plots.PAPER_TEXT]
    MathTextParser._parse_cached.cache_clear()  # what drawing them parsed is forgotten
    assert plots.prepare_text(120) > 30
    before = MathTextParser._parse_cached.cache_info()
    figs = [plots._paper(stem, traj, rest, dpi=120) for stem in plots.PAPER_TEXT]
    drawn = [_pixels(f, 120) for f in figs]
    after = MathTextParser._parse_cached.cache_info()
    assert after.misses == before.misses and after.hits > before.hits
    for a, b in zip(plain, drawn):
        np.testing.assert_array_equal(a, b)
