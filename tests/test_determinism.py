"""Same scenario and seed give bit-identical trajectories: in-process, in a process pool, on Dask."""
import hashlib
import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

import fts_mj

OVERRIDES = {"sim.t_final": 1.0, "schedule.rest_intervals": [[0.2, 0.5]], "network.n_agents": 6,
             "network.topology": "random", "initial.x": "random", "initial.xd": "random", "sim.seed": 11}


def trajectory_digest(overrides: dict) -> str:
    """SHA-256 over every logged array: equal digests mean bit-identical trajectories."""
    traj = fts_mj.simulate(fts_mj.load_scenario(overrides=overrides)).trajectory
    h = hashlib.sha256()
    for name, arr in sorted(traj.arrays().items()):
        h.update(name.encode())
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def local_digest():
    return trajectory_digest(OVERRIDES)


def test_repeat_in_process(local_digest):
    assert trajectory_digest(OVERRIDES) == local_digest
    assert trajectory_digest({**OVERRIDES, "sim.seed": 12}) != local_digest  # the seed matters


def test_process_pool_gives_the_same_bits(local_digest):
    with ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn")) as pool:
        assert pool.submit(trajectory_digest, OVERRIDES).result(timeout=300) == local_digest


def test_dask_gives_the_same_bits(local_digest):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cluster, distributed.Client(cluster) as client:
        assert client.submit(trajectory_digest, OVERRIDES, pure=False).result(timeout=300) == local_digest
