"""The environments' default reward, compiled: called from Python (a custom reward's callers,
the Python stages) and from the compiled step (:mod:`fts_mj.envs.advance`) alike."""
from __future__ import annotations

import numpy as np

from fts_mj.jitcache import njit  # numba's njit, its cache stamped with the package's source


@njit(cache=True)
def tracking_reward(x, xd, x0, xd0, tau):
    """The default reward (N,): minus each follower's tracking error ‖x_i − x0‖₂ [rad] at the
    tick the step ends on (true states ``x`` (N, dof), leader ``x0`` (dof,); ``xd``, ``xd0``
    [rad/s] and the applied torque ``tau`` (N, dof) [N m] are unused)."""
    n, dof = x.shape[0], x.shape[1]
    r = np.empty(n)
    for i in range(n):
        s = 0.0
        for c in range(dof):
            e = x[i, c] - x0[c]
            s += e * e
        r[i] = -np.sqrt(s)
    return r
