"""fts-mj export rerun: a finished run as a Rerun recording, read back with Rerun's own reader."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("rerun")

import pyarrow as pa  # noqa: E402  (rerun-sdk's dependency)
import pyarrow.compute as pc  # noqa: E402
from rerun.chunk import RrdReader  # noqa: E402

import fts_mj  # noqa: E402
from fts_mj.media.recording import STATES, link_states, write_recording  # noqa: E402


def read(path):
    """(entity paths, the distinct times [s] on the timeline t, {entity: its temporal chunks' batches})."""
    store = RrdReader(path).store()
    entities = set(store.schema().entity_paths())
    times, batches = [], {}
    for chunk in store.stream().to_chunks():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        times.append(pc.unique(batch.column("t")))
        batches.setdefault(chunk.entity_path, []).append(batch)
    t = pc.unique(pa.concat_arrays(times)).cast(pa.int64()).to_numpy() * 1e-9
    return entities, np.sort(t), batches


def column(batches, name):
    """One component column of an entity's chunks, in time order: (rows, values per row) array."""
    times, values = [], []
    for b in batches:
        arr = b.column(next(c for c in b.schema.names if c.endswith(name)))
        rows = len(arr)
        while pa.types.is_list(arr.type) or pa.types.is_fixed_size_list(arr.type) or pa.types.is_large_list(arr.type):
            arr = arr.flatten()
        times.append(b.column("t").cast(pa.int64()).to_numpy())
        values.append(arr.to_numpy(zero_copy_only=False).astype(float).reshape(rows, -1))
    order = np.argsort(np.concatenate(times), kind="stable")
    return np.concatenate(values)[order]


def test_the_papers_recording_opens_with_reruns_reader(paper, paper_run, tmp_path):
    traj = paper_run.trajectory
    out = write_recording(paper, traj, tmp_path / "paper.rrd")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paper.rrd"]  # nothing half-written beside it
    entities, t, batches = read(out)
    assert len(t) == len(traj) == 15000
    np.testing.assert_allclose(t, traj.t, rtol=0, atol=1e-9)
    n, dof, links = 4, 2, len(traj.links)
    groups = {g: sorted(e for e in entities if e.startswith(g)) for g in
              ("/torque/", "/errors/", "/network/", "/world/arm_", "/world/ghost_")}
    assert len(groups["/torque/"]) == n * dof and len(groups["/errors/"]) == 2 * n
    assert len(groups["/network/"]) == 3 * links  # line, state, events (no ages: the paper's links hold nothing)
    bodies = [e for e in groups["/world/arm_"] if "/geom_" not in e]
    ghosts = [e for e in groups["/world/ghost_"] if "/geom_" not in e]
    assert len(bodies) == len(ghosts) and len(bodies) % n == 0 and len(bodies) >= 3 * n
    assert any("/geom_" in e for e in groups["/world/arm_"])
    assert len(entities) == sum(map(len, groups.values())) + 2  # + world, world/leader
    # bodies carry world poses: none sits under another entity with a transform (Rerun would compose them)
    for body in bodies + ghosts:
        assert body.count("/") == 3 and body.rsplit("/", 1)[0] not in entities
    # every body of every arm is on the leader's ghost once synchronized (final error 2.5e-6 rad), not at t = 0
    first, last = [], []
    for body in bodies:
        arm = column(batches[body], "translation").reshape(len(t), 3)
        ghost = column(batches[body.replace("/arm_", "/ghost_")], "translation").reshape(len(t), 3)
        gap = np.linalg.norm(arm - ghost, axis=1)
        first.append(gap[0])
        last.append(gap[-1])
    assert max(last) < 1e-5 and max(first) > 0.5
    # link states: the rest [0.5, 2.0] s is "resting" on every link, t = 0 "delivering"
    state = column(batches["/network/link_1-2/state"], "scalars")
    assert state[0] == STATES.index("delivering")
    rest = (traj.t > 0.5 + 1e-9) & (traj.t < 2.0 - 1e-9)
    assert (state[rest] == STATES.index("resting")).all() and (state[traj.t > 7] == STATES.index("delivering")).all()


def test_link_states_holding_lost_resting():
    lossy = fts_mj.load_scenario().replace({"sim.t_final": 0.6, "links.loss": "bernoulli", "links.loss_rate": 0.5})
    for stale in ("hold", "drop"):
        traj = fts_mj.simulate(lossy.replace({"links.stale": stale})).trajectory
        s, up = link_states(traj), np.repeat(traj.schedule_up[:, None], len(traj.links), axis=1)
        held = ~traj.delivered & (np.isfinite(traj.age[:, :, 0]) if traj.age is not None else False)
        assert (s[traj.delivered] == 3).all() and (s[held] == 2).all()
        none = ~traj.delivered & ~held
        assert (s[none & up] == 0).all() and (s[none & ~up] == 1).all()
        if stale == "hold":  # a lost message with older data in use: holding, also while the schedule is up
            assert (held & up).any()
        else:  # nothing held: lost while up, resting in the rest from 0.5 s
            assert (none & up).any() and (none & ~up).any()


def test_cli_export_rerun(tmp_path):
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "fts_mj"]
    subprocess.run([*cmd, "run", "--set", "sim.t_final=0.2", "--no-video", "--no-figures", "--out", str(run)],
                   check=True, capture_output=True)
    done = subprocess.run([*cmd, "export", "rerun", str(run), "--out", str(tmp_path / "run.rrd")],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "200 time points, 4 arms, 9 links" in done.stdout
    _, t, _ = read(tmp_path / "run.rrd")
    assert len(t) == 200
    bad = subprocess.run([*cmd, "export", "rerun", str(run), "--out", str(tmp_path / "run.mp4")],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "a .rrd file" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    missing = subprocess.run([*cmd, "export", "rerun", str(tmp_path), "--out", str(tmp_path / "x.rrd")],
                             capture_output=True, text=True)
    assert missing.returncode == 2 and "lacks scenario.toml" in missing.stderr
