"""``video --from`` films only a trajectory of the folder's own scenario, and one that can be
drawn (issue 20 items 19, 21): another scenario's trajectory, NaN or 1e300 angles, or times
that do not increase are refused in one line before anything is rendered."""
import shutil

import numpy as np
import pytest

from fts_mj.cli import main


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("from")
    for name, extra in (("a", []), ("three", ["--set", "network.n_agents=3", "--set", "initial.x=\"random\"", "--set", "initial.xd=\"random\""]),
                        ("fast", ["--set", "leader.velocity=[0.4,0.3]"])):
        assert main(["run", "--set", "sim.t_final=0.05", "--no-video", "--no-figures",
                     "--out", str(root / name), *extra]) == 0
    return root


def _tampered(runs, tmp_path, change=None, npz_from=None):
    d = tmp_path / "run"
    shutil.copytree(runs / "a", d)
    if npz_from is not None:
        shutil.copy(runs / npz_from / "trajectory.npz", d / "trajectory.npz")
    if change is not None:
        with np.load(d / "trajectory.npz") as z:
            arrays = {k: z[k].copy() for k in z.files}
        change(arrays)
        np.savez_compressed(d / "trajectory.npz", **arrays)
    return d


def _set(name, index, value):
    def change(a):
        a[name][index] = value
    return change


@pytest.mark.parametrize("case, words", [
    (dict(npz_from="three"), "holds 3 arms but its scenario.toml has network.n_agents = 4"),
    (dict(npz_from="fast"), "trajectory.npz's leader is not its scenario's"),
    (dict(change=_set("x", (10, 1, 0), np.nan)), "trajectory.npz's x holds nan rad at t = 0.01 s"),
    (dict(change=_set("x", (10, 1, 0), 1e300)), "trajectory.npz's x holds 1e+300 rad at t = 0.01 s"),
    (dict(change=lambda a: a.update(t=a["t"][::-1].copy())), "time t is not finite and increasing"),
], ids=["other-n", "other-leader", "nan", "1e300", "decreasing-t"])
def test_video_from_refuses_what_is_not_this_runs_trajectory(runs, tmp_path, capsys, case, words):
    d = _tampered(runs, tmp_path, **case)
    capsys.readouterr()
    rc = main(["video", "--from", str(d), "--out", str(tmp_path / "v.mp4")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and words in err, err
    assert "film a folder that 'fts-mj run' wrote" in err
    assert not (tmp_path / "v.mp4").exists()
