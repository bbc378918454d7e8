"""The paper's figures draw each line as its envelope per pixel column: fewer points, the same
picture."""
from __future__ import annotations

import numpy as np
import pytest

from fts_mj.analysis.plots import envelope


def test_envelope_keeps_each_columns_extremes_in_time_order():
    rng = np.random.default_rng(3)
    n, columns = 15001, 700
    t = np.linspace(0.0, 15.0, n)
    y = np.cumsum(rng.normal(size=n)) + 5 * np.sin(40 * t)
    te, ye = envelope(t, y, columns)
    assert len(te) <= 2 * columns + 2 and len(te) < n / 10
    assert np.all(np.diff(te) > 0) and te[0] == t[0] and te[-1] == t[-1]
    idx = np.searchsorted(t, te)
    np.testing.assert_array_equal(y[idx], ye)  # samples of the line, not new points
    b = -(-n // columns)
    for k in range(0, n // b):  # every run of b samples: its min and its max are kept
        run = slice(k * b, (k + 1) * b)
        assert y[run].min() in ye[(te >= t[run][0]) & (te <= t[run][-1])]
        assert y[run].max() in ye[(te >= t[run][0]) & (te <= t[run][-1])]
    ts, ys = t[:50], y[:50]
    assert envelope(ts, ys, columns)[0] is ts  # short: the line itself
    assert envelope(t, y, None)[1] is y


def _pixels(fig, dpi: int) -> np.ndarray:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig.set_dpi(dpi)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].astype(int)


@pytest.mark.parametrize("which", ["position", "estimator"])
def test_a_figure_looks_the_same_drawn_from_its_envelope(which):
    """Fig. 4 (linear) and Fig. 3 (log) of a 15 000-sample run, a decaying swing (Fig. 3: a decaying
    error) with a 50 Hz chatter (more cycles than pixel columns), at the dpi they are written at (120): from the
    envelope and from every sample, the pixels differ by more than 1/4 of the range on under
    0.01 % of the image and on average by under 0.2 of 255 levels. (The paper's run differs
    less: on at most 0.005 % of the pixels, 0.07 levels on average.)"""
    from conftest import blank_trajectory

    from fts_mj.analysis import plots

    n = 15001
    traj = blank_trajectory(n, 4)
    traj.t[:] = np.linspace(0, 15, n)
    rng = np.random.default_rng(0)
    t = traj.t[:, None, None]
    traj.x[:] = (np.sin(2 * t) * np.exp(-t / 3) * rng.uniform(0.5, 2, (1, 4, 2))
                 + 0.01 * np.sin(2 * np.pi * 50 * t + rng.uniform(0, 6, (1, 4, 2))))
    traj.vhat[:] = np.exp(-2 * t) * (1.2 + np.sin(2 * np.pi * 50 * t + rng.uniform(0, 6, (1, 4, 2))))
    traj.xd0[:] = 0.0
    make = plots.position_figure if which == "position" else plots.estimator_figure
    dpi = 120  # fts-mj run's
    fig = make(traj, [(2.0, 3.0)], dpi=dpi)
    cut = _pixels(fig, dpi)
    full = _pixels(make(traj, [(2.0, 3.0)], dpi=None), dpi)
    assert full.shape == cut.shape
    diff = np.abs(full - cut).max(axis=2)
    assert (diff > 64).mean() < 1e-4
    assert diff.mean() < 0.2
    lines = [ln for ax in fig.axes for ln in ax.get_lines()]
    assert max(len(ln.get_xdata()) for ln in lines) <= 2 * int(fig.get_figwidth() * dpi) + 2
