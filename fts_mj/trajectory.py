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
        """Write the trajectory; the suffix picks the format: ``.npz`` (every array, exact,
        what :meth:`load` reads) or ``.csv`` (see :meth:`csv_columns`). Any other suffix is
        refused before anything is written."""
        from pathlib import Path

        from .errors import OutputError

        suffix = Path(path).suffix.lower()
        if suffix not in (".npz", ".csv"):
            raise OutputError(f"trajectory file {str(path)!r}: the suffix picks the format, .npz or .csv; "
                              f"got {suffix or 'no suffix'!r}")
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                if suffix == ".npz":
                    np.savez_compressed(fh, **self.arrays())
                else:
                    fh.write(self.to_csv().encode())

    def csv_columns(self) -> list[str]:
        """Column names of :meth:`to_csv`: ``t``, ``communicating``, ``x0[j]``, ``xd0[j]``, then
        per-agent arrays as ``x[i][j]`` (agent i = 1..N, joint j = 1..2, both 1-based)."""
        cols = ["t", "communicating"] + [f"{name}[{j}]" for name in ("x0", "xd0") for j in (1, 2)]
        for f in fields(self):
            if getattr(self, f.name).ndim == 3:
                cols += [f"{f.name}[{i}][{j}]" for i in range(1, self.n_agents + 1) for j in (1, 2)]
        return cols

    def to_csv(self) -> str:
        """One row per logged step, a header of :meth:`csv_columns`; floats as repr (exact),
        ``communicating`` as 0/1."""
        import io

        blocks = [self.t[:, None], self.communicating[:, None].astype(float), self.x0, self.xd0]
        blocks += [getattr(self, f.name).reshape(len(self), -1) for f in fields(self) if getattr(self, f.name).ndim == 3]
        table = np.hstack(blocks) if len(self) else np.zeros((0, len(self.csv_columns())))
        buf = io.StringIO()
        buf.write(",".join(self.csv_columns()) + "\n")
        for row in table:
            cells = [repr(float(v)) for v in row]
            cells[1] = "1" if row[1] else "0"
            buf.write(",".join(cells) + "\n")
        return buf.getvalue()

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
