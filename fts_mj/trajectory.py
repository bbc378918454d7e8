"""The logged run: arrays with one row per logged step."""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .atomic import atomic_path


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
    communicating: np.ndarray  # (steps,) bool: the gate was open at t

    @classmethod
    def allocate(cls, rows: int, n: int) -> "Trajectory":
        per_agent = lambda: np.zeros((rows, n, 2))  # noqa: E731
        return cls(t=np.zeros(rows), x=per_agent(), xd=per_agent(), x0=np.zeros((rows, 2)),
                   xd0=np.zeros((rows, 2)), vhat=per_agent(), tau=per_agent(), phi=per_agent(),
                   psi=per_agent(), s=per_agent(), communicating=np.zeros(rows, dtype=bool))

    def truncated(self, rows: int) -> "Trajectory":
        return Trajectory(**{f.name: getattr(self, f.name)[:rows] for f in fields(self)})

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
        """Read a file written by :meth:`save`; a corrupt, truncated or incomplete one raises
        :class:`fts_mj.errors.TrajectoryError` naming the file and what is wrong."""
        import zipfile

        from .errors import TrajectoryError

        where = f"trajectory file {str(path)!r}"
        try:
            with np.load(path, allow_pickle=False) as data:
                if not hasattr(data, "files"):
                    raise TrajectoryError(f"{where} is a single array, not an .npz archive written by fts-mj")
                missing = [f.name for f in fields(cls) if f.name not in data.files]
                if missing:
                    raise TrajectoryError(f"{where} is incomplete: it lacks {', '.join(missing)}")
                traj = cls(**{f.name: data[f.name] for f in fields(cls)})
        except FileNotFoundError:
            raise TrajectoryError(f"{where} does not exist") from None
        except (zipfile.BadZipFile, EOFError, ValueError, OSError, KeyError) as exc:
            raise TrajectoryError(f"{where} is corrupt or truncated ({type(exc).__name__}: {exc})".replace("\n", " ")) from None
        traj._check_shapes(where)
        return traj

    def _check_shapes(self, where: str) -> None:
        from .errors import TrajectoryError

        rows = self.t.shape[0] if self.t.ndim == 1 else -1
        n = self.x.shape[1] if self.x.ndim == 3 else -1
        want = {"t": (rows,), "communicating": (rows,), "x0": (rows, 2), "xd0": (rows, 2)}
        bad = []
        for f in fields(self):
            arr = getattr(self, f.name)
            shape = want.get(f.name, (rows, n, 2))
            if rows < 0 or n < 0 or arr.shape != shape:
                bad.append(f"{f.name} {arr.shape}")
        if bad:
            raise TrajectoryError(f"{where} has inconsistent arrays: {', '.join(bad)} (expected "
                                  f"t (rows,), x0 / xd0 (rows, 2), the others (rows, n_agents, 2))")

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
