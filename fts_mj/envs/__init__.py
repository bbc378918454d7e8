"""Reinforcement-learning interfaces on fts-mj's runs (the ``envs`` extra: PettingZoo, Gymnasium).

- :class:`SyncParallelEnv`: a PettingZoo ParallelEnv, one agent per follower;
- :class:`SingleArmEnv`: a Gymnasium Env, one learning arm among followers running a law,
  registered as ``fts_mj/SingleArm-v0`` when this package is imported;
- :class:`~fts_mj.envs.policies.LawPolicy`: a law of fts-mj as a policy of either.

Both step the run built by :func:`fts_mj.simulation.setup` through the same stages as
:func:`fts_mj.simulation.run` (:mod:`fts_mj.envs.core`).
"""
from __future__ import annotations

try:
    import gymnasium

    from fts_mj.envs.parallel import SyncParallelEnv  # PettingZoo's ParallelEnv
except ImportError as exc:  # pragma: no cover - the extra is in the test extra
    from fts_mj.errors import FtsMjError

    raise FtsMjError(f"fts_mj.envs needs the 'envs' extra ({exc.name} is not installed): "
                     "pip install 'fts-mj[envs]'") from None

from fts_mj.envs.core import SyncCore, tracking_reward
from fts_mj.envs.policies import LawPolicy
from fts_mj.envs.single import SingleArmEnv

ENV_ID = "fts_mj/SingleArm-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="fts_mj.envs.single:SingleArmEnv")

__all__ = ["ENV_ID", "LawPolicy", "SingleArmEnv", "SyncCore", "SyncParallelEnv", "tracking_reward"]
