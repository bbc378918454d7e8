"""The logged run: arrays with one row per logged step, and the network it ran on.

Media and analysis read what happened from here (states, torques, which link delivered at
each logged step, the links and their weights) and never rebuild a graph or a gate."""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from fts_mj.atomic import atomic_path


@dataclass
class Trajectory:
    t: np.ndarray  # (steps,) [s]
    x: np.ndarray  # (steps, N, 2) joint angles [rad]
    xd: np.ndarray  # (steps, N, 2) joint velocities [rad/s]
    x0: np.ndarray  # (steps, 2) leader position [rad]
    xd0: np.ndarray  # (steps, 2) leader velocity [rad/s]
    vhat: np.ndarray  # (steps, N, 2) velocity estimates [rad/s]
    tau: np.ndarray  # (steps, N, 2) applied torques [N m]
    phi: np.ndarray  # (steps, N, 2) auxiliary variable (16)
    psi: np.ndarray  # (steps, N, 2) auxiliary variable (17)
    s: np.ndarray  # (steps, N, 2) virtual error (18)
    communicating: np.ndarray  # (steps,) bool: some link of G delivered at t
    links: np.ndarray  # (E, 2) int: (sender, receiver) of each link of G; 0 is the leader
    link_weights: np.ndarray  # (E,) a_ij of each link of G
    delivered: np.ndarray  # (steps, E) bool: link e of G delivered the tick's messages
    estimator_links: np.ndarray  # (E_B, 2) int: links of G_B (19), as ``links``
    estimator_link_weights: np.ndarray  # (E_B,) b_ij
    estimator_delivered: np.ndarray  # (steps, E_B) bool

    @property
    def n_agents(self) -> int:
        return self.x.shape[1]

    def __len__(self) -> int:
        return len(self.t)

    def arrays(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def save(self, path) -> None:
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **self.arrays())

    @classmethod
    def load(cls, path) -> "Trajectory":
        with np.load(path) as data:
            return cls(**{f.name: data[f.name] for f in fields(cls)})

    @property
    def position_error(self) -> np.ndarray:
        """(steps,) max over agents and joints of |x_i - x0| [rad]."""
        return np.abs(self.x - self.x0[:, None, :]).max(axis=(1, 2))

    @property
    def velocity_error(self) -> np.ndarray:
        return np.abs(self.xd - self.xd0[:, None, :]).max(axis=(1, 2))

    @property
    def estimator_error(self) -> np.ndarray:
        return np.abs(self.vhat - self.xd0[:, None, :]).max(axis=(1, 2))
