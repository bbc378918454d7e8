import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

import fts_mj  # noqa: E402


@pytest.fixture(scope="session")
def paper():
    return fts_mj.load_scenario()


@pytest.fixture(scope="session")
def paper_run(paper):
    """The paper's full 15 s scenario, simulated once for the whole session."""
    return fts_mj.simulate(paper)
