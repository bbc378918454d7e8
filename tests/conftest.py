import os
import signal

os.environ.setdefault("MUJOCO_GL", "egl")
# A suite started in the background of a script (`pytest &`, nohup) inherits SIGINT ignored, and
# so would every process the tests start: the Ctrl-C tests would see no Ctrl-C. Python's own
# handler here; a child gets the default disposition back at exec.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import fts_mj  # noqa: E402
from fts_mj.trajectory import Trajectory  # noqa: E402


@pytest.fixture(scope="session")
def paper():
    return fts_mj.load_scenario()


@pytest.fixture(scope="session")
def paper_run(paper):
    """The paper's full 15 s scenario, simulated once for the whole session."""
    return fts_mj.simulate(paper)


def blank_trajectory(rows: int, n: int) -> Trajectory:
    """A well-formed trajectory of zeros: rows logged steps, n agents on a ring pinned at 1."""
    links = np.array([[0, 1]] + [[j, i] for i in range(1, n + 1) for j in (i % n + 1, (i - 2) % n + 1)])
    per_agent = lambda: np.zeros((rows, n, 2))  # noqa: E731
    return Trajectory(t=np.zeros(rows), x=per_agent(), xd=per_agent(), x0=np.zeros((rows, 2)), xd0=np.zeros((rows, 2)),
                      vhat=per_agent(), tau=per_agent(), phi=per_agent(), psi=per_agent(), s=per_agent(),
                      communicating=np.zeros(rows, dtype=bool), links=links, link_weights=np.ones(len(links)),
                      delivered=np.zeros((rows, len(links)), dtype=bool), estimator_links=links,
                      estimator_link_weights=np.ones(len(links)),
                      estimator_delivered=np.zeros((rows, len(links)), dtype=bool))
