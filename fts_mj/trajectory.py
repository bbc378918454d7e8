"""The logged run: arrays with one row per logged step, and the network it ran on.

Media and analysis read what happened from here (states, torques, which link delivered at
each logged step, the links and their weights) and never rebuild a graph or a gate."""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from fts_mj.atomic import atomic_path

# zlib's level 1: the paper's run's arrays (7.6 MB) in 0.26 s of CPU instead of level 6's
# 0.48 s (numpy's savez_compressed), for a file 2 % larger (3.83 MB against 3.76 MB)
NPZ_LEVEL = 1


def write_npz(fh, arrays: dict[str, np.ndarray], *, level: int = NPZ_LEVEL) -> None:
    """Write ``arrays`` (name -> array) into the open binary file ``fh`` as an ``.npz``
    archive, each one ``NAME.npy`` deflated at zlib ``level``: what ``np.savez_compressed``
    writes (``np.load`` reads either), at a level of our choosing."""
    import zipfile

    with zipfile.ZipFile(fh, mode="w", compression=zipfile.ZIP_DEFLATED, compresslevel=level) as zf:
        for name, value in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)


@dataclass
class Trajectory:
    """A run's logged steps: t, states, leader, estimates, torques, φ, ψ, s, and which links delivered."""

    t: np.ndarray  # (steps,) [s]
    x: np.ndarray  # (steps, N, dof) joint angles [rad]
    xd: np.ndarray  # (steps, N, dof) joint velocities [rad/s]
    x0: np.ndarray  # (steps, dof) leader position [rad]
    xd0: np.ndarray  # (steps, dof) leader velocity [rad/s]
    vhat: np.ndarray  # (steps, N, dof) velocity estimates (19) [rad/s]; NaN: the law has no estimate
    tau: np.ndarray  # (steps, N, dof) applied torques [N m]
    # the paper's law's own log; None (and not saved) for a plug-in law that has no such quantity
    phi: np.ndarray | None  # (steps, N, dof) auxiliary variable (16) [rad/s]
    psi: np.ndarray | None  # (steps, N, dof) auxiliary variable (17) [rad/s^2]
    s: np.ndarray | None  # (steps, N, dof) virtual error (18) [rad/s]
    # (steps,) bool: some link of G delivered exchange 1 (the state) at t, i.e. delivered.any(1).
    # NOT the schedule: under loss it is false on rows where exchange 2 got through, and with
    # per-link schedules links rest on their own. Rests are ``schedule_up``; kept for old runs.
    communicating: np.ndarray
    links: np.ndarray  # (E, 2) int: (sender, receiver) of each link of G; 0 is the leader
    link_weights: np.ndarray  # (E,) a_ij of each link of G
    # (steps, E) bool: link e of G delivered exchange 1 (the sender's state message) at the row's
    # control tick (the last tick with a control period); with a delay or held data: a fresh
    # message arrived and was used
    delivered: np.ndarray
    estimator_links: np.ndarray  # (E_B, 2) int: links of G_B (19), as ``links``
    estimator_link_weights: np.ndarray  # (E_B,) b_ij
    estimator_delivered: np.ndarray  # (steps, E_B) bool: link e of G_B delivered exchange 1, as ``delivered``
    # (steps,) bool: the run's global schedule communicates at t (false inside its rest
    # intervals, metrics.json's rest_intervals); a function of time, tabulated from the schedule.
    # Every run writes it; None only for a run saved before it existed.
    schedule_up: np.ndarray | None = None
    # present only when the feature is on (None otherwise, and not saved):
    tau_command: np.ndarray | None = None  # (steps, N, dof) torque the law asked for [N m] (actuator.torque_limit)
    x_measured: np.ndarray | None = None  # (steps, N, dof) angles the controller measured [rad] ([sensor])
    xd_measured: np.ndarray | None = None  # (steps, N, dof) velocities the controller measured [rad/s]
    # (steps, E) bool: link e of G delivered exchange 2 (the sender's s) at the row's tick; absent
    # when exchange 2 always goes as exchange 1 (then it is ``delivered``): saved with [links] loss
    # or a uniform delay
    delivered_s: np.ndarray | None = None
    # (steps, E, 2) [s]: age t - t_send of the data link e of G has in use, per exchange (state, s);
    # NaN when none is in use (links.delay or links.stale = "hold")
    age: np.ndarray | None = None
    # a plug-in law's named quantities (controller.law, Law.log): "law_<name>" -> (steps, N, dof)
    law: dict[str, np.ndarray] | None = None

    @property
    def n_agents(self) -> int:
        """Number of follower arms N."""
        return self.x.shape[1]

    @property
    def dof(self) -> int:
        """Joints per arm."""
        return self.x.shape[2]

    def __len__(self) -> int:
        return len(self.t)

    def __repr__(self) -> str:
        """A summary (size, time span, final errors, the arrays' names), not the arrays."""
        if not len(self):
            return f"Trajectory(empty: {self.n_agents} arms, {self.dof} joints)"
        names = ", ".join(self.arrays())
        return "\n".join([
            f"Trajectory({self.n_agents} arms x {self.dof} joints, {len(self)} logged steps, "
            f"t = {self.t[0]:g}..{self.t[-1]:g} s, {len(self.links)} links of G)",
            f"  final errors: position {self.position_error[-1]:.3e} rad, velocity {self.velocity_error[-1]:.3e} rad/s; "
            f"largest |tau| {float(np.abs(self.tau).max()):.1f} N m",
            f"  arrays (rows, N, dof) unless noted: {names}",
        ])

    def arrays(self) -> dict[str, np.ndarray]:
        """Every array by name, as saved (the optional ones only when present)."""
        out = {f.name: getattr(self, f.name) for f in self._array_fields() if getattr(self, f.name) is not None}
        return {**out, **(self.law or {})}

    def delivered_in(self, exchange: int) -> np.ndarray:
        """(rows, E) bool: what each link of G delivered in ``exchange`` 1 (the sender's state
        x, ẋ, v̂) or 2 (its s) at each logged step. Exchange 2 is ``delivered_s`` when the run
        logged it, else it went exactly as exchange 1 (``delivered``)."""
        if exchange not in (1, 2):
            from fts_mj.errors import TrajectoryError

            raise TrajectoryError(f"delivered_in({exchange!r}): a tick has exchanges 1 (the state) and 2 (s)")
        return self.delivered if exchange == 1 or self.delivered_s is None else self.delivered_s

    @classmethod
    def _array_fields(cls):
        """The dataclass fields that are arrays (all but ``law``, a dict of them)."""
        return [f for f in fields(cls) if f.name != "law"]

    def save(self, path) -> None:
        """Write the trajectory; the suffix picks the format: ``.npz`` (every array, exact,
        what :meth:`load` reads) or ``.csv`` (see :meth:`csv_columns`). Any other suffix is
        refused before anything is written."""
        from pathlib import Path

        from fts_mj.errors import OutputError

        suffix = Path(path).suffix.lower()
        if suffix not in (".npz", ".csv"):
            raise OutputError(f"trajectory file {str(path)!r}: the suffix picks the format, .npz or .csv; "
                              f"got {suffix or 'no suffix'!r}")
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                if suffix == ".npz":
                    write_npz(fh, self.arrays())
                else:
                    fh.write(self.to_csv().encode())

    def csv_columns(self) -> list[str]:
        """Column names of :meth:`to_csv`: ``t``, ``communicating``, ``schedule_up`` (when logged),
        ``x0[j]``, ``xd0[j]``, then
        per-agent arrays as ``x[i][j]`` (agent i = 1..N, joint j = 1..dof, both 1-based), then,
        when logged, the data's ages as ``age[s-r][x]`` (link s -> r of G, exchange x = 1, 2) [s]."""
        joints = range(1, self.dof + 1)
        cols = ["t", *self._flags()] + [f"{name}[{j}]" for name in ("x0", "xd0") for j in joints]
        for f in self._per_agent():
            cols += [f"{f.name}[{i}][{j}]" for i in range(1, self.n_agents + 1) for j in joints]
        if self.age is not None:
            cols += [f"age[{s}-{r}][{x}]" for s, r in self.links for x in (1, 2)]
        for name in self.law or {}:
            cols += [f"{name}[{i}][{j}]" for i in range(1, self.n_agents + 1) for j in joints]
        return cols

    def _flags(self) -> list[str]:
        """The (rows,) bool columns of the CSV, written 0/1."""
        return ["communicating"] + (["schedule_up"] if self.schedule_up is not None else [])

    def _per_agent(self) -> list:
        """The fields of shape (rows, N, dof) that are present."""
        return [f for f in self._array_fields() if getattr(self, f.name) is not None and f.name not in self.SHAPES
                and getattr(self, f.name).ndim == 3]

    def to_csv(self) -> str:
        """One row per logged step, a header of :meth:`csv_columns`; floats as repr (exact),
        ``communicating`` and ``schedule_up`` as 0/1."""
        import io

        flags = self._flags()
        blocks = [self.t[:, None], *(getattr(self, f)[:, None].astype(float) for f in flags), self.x0, self.xd0]
        blocks += [getattr(self, f.name).reshape(len(self), -1) for f in self._per_agent()]
        if self.age is not None:
            blocks.append(self.age.reshape(len(self), -1))
        blocks += [arr.reshape(len(self), -1) for arr in (self.law or {}).values()]
        table = np.hstack(blocks) if len(self) else np.zeros((0, len(self.csv_columns())))
        buf = io.StringIO()
        buf.write(",".join(self.csv_columns()) + "\n")
        for row in table:
            cells = [repr(float(v)) for v in row]
            for c in range(1, 1 + len(flags)):
                cells[c] = "1" if row[c] else "0"
            buf.write(",".join(cells) + "\n")
        return buf.getvalue()

    @classmethod
    def load(cls, path) -> "Trajectory":
        """Read a file written by :meth:`save`; a corrupt, truncated or incomplete one raises
        :class:`fts_mj.errors.TrajectoryError` naming the file and what is wrong."""
        import zipfile

        from fts_mj.errors import TrajectoryError

        where = f"trajectory file {str(path)!r}"
        try:
            with np.load(path, allow_pickle=False) as data:
                if not hasattr(data, "files"):
                    raise TrajectoryError(f"{where} is a single array, not an .npz archive written by fts-mj")
                missing = [f.name for f in cls._array_fields() if f.name not in data.files
                           and f.name not in cls.OPTIONAL + cls.LAW_OWN]
                if missing:
                    raise TrajectoryError(f"{where} is incomplete: it lacks {', '.join(missing)}")
                traj = cls(**{f.name: data[f.name] if f.name in data.files else None for f in cls._array_fields()})
                law = {k: data[k] for k in data.files if k.startswith("law_")}
                traj.law = law or None
        except FileNotFoundError:
            raise TrajectoryError(f"{where} does not exist") from None
        except (zipfile.BadZipFile, EOFError, ValueError, OSError, KeyError) as exc:
            raise TrajectoryError(f"{where} is corrupt or truncated ({type(exc).__name__}: {exc})".replace("\n", " ")) from None
        traj._check_shapes(where)
        return traj

    LAW_OWN = ("phi", "psi", "s")  # the paper's law's log: absent for a plug-in law without them
    # saved only when the run has them (schedule_up: every run since it was added; older files lack it)
    OPTIONAL = ("schedule_up", "tau_command", "x_measured", "xd_measured", "delivered_s", "age")

    # each array's shape in symbols: rows (logged steps), n (agents), E and E_B (links of G, G_B)
    SHAPES = {"t": ("rows",), "communicating": ("rows",), "schedule_up": ("rows",), "x0": ("rows", "dof"), "xd0": ("rows", "dof"),
              "links": ("E", 2), "link_weights": ("E",), "delivered": ("rows", "E"),
              "estimator_links": ("E_B", 2), "estimator_link_weights": ("E_B",),
              "estimator_delivered": ("rows", "E_B"), "delivered_s": ("rows", "E"),
              "age": ("rows", "E", 2)}  # the others: (rows, n, dof)

    def _check_shapes(self, where: str) -> None:
        from fts_mj.errors import TrajectoryError

        sizes = {"rows": self.t.shape[0] if self.t.ndim == 1 else -1,
                 "n": self.x.shape[1] if self.x.ndim == 3 else -1,
                 "dof": self.x.shape[2] if self.x.ndim == 3 else -1,
                 "E": self.links.shape[0] if self.links.ndim == 2 else -1,
                 "E_B": self.estimator_links.shape[0] if self.estimator_links.ndim == 2 else -1}
        bad = []
        named = [(f.name, getattr(self, f.name)) for f in self._array_fields()] + list((self.law or {}).items())
        for name, arr in named:
            if arr is None:
                continue
            shape = tuple(sizes.get(d, d) for d in self.SHAPES.get(name, ("rows", "n", "dof")))
            if min(sizes.values()) < 0 or arr.shape != shape:
                bad.append(f"{name} {arr.shape}")
        if bad:
            expected = ", ".join(f"{k} ({', '.join(map(str, v))})" for k, v in self.SHAPES.items())
            raise TrajectoryError(f"{where} has inconsistent arrays: {', '.join(bad)} (expected {expected}, "
                                  "the others (rows, n, dof))")

    @property
    def position_error(self) -> np.ndarray:
        """(steps,) max over agents and joints of |x_i - x0| [rad]."""
        return self.position_error_from(0)

    @property
    def velocity_error(self) -> np.ndarray:
        """(steps,) max over agents and joints of |ẋ_i - ẋ0| [rad/s]."""
        return self.velocity_error_from(0)

    @property
    def estimator_error(self) -> np.ndarray:
        """(steps,) max over agents and joints of |v̂_i - ẋ0| [rad/s]."""
        return _largest_gap(self.vhat, self.xd0)

    def position_error_from(self, row: int) -> np.ndarray:
        """(steps - row,) :attr:`position_error` of the rows from ``row`` on (a run's tail
        without the whole run's)."""
        return _largest_gap(self.x[row:], self.x0[row:])

    def velocity_error_from(self, row: int) -> np.ndarray:
        """(steps - row,) :attr:`velocity_error` of the rows from ``row`` on."""
        return _largest_gap(self.xd[row:], self.xd0[row:])


def _largest_gap(a: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """(steps,) max over agents and joints of |a - ref| for a (steps, N, dof), ref (steps, dof).
    One reduction over each row's N x dof values: numpy reduces two axes at once slower."""
    return np.abs(a - ref[:, None, :]).reshape(len(a), a.shape[1] * a.shape[2]).max(axis=1)
