"""Run folders that are safe: one writer at a time, outputs published as one set, never lost.

A folder written by ``fts-mj run`` (or ``video``, ``sweep``) holds:

- ``.fts-mj.lock``: an advisory lock (``fcntl.flock``) taken by every writer for as long as it
  writes; a second writer is refused at once with the folder and the holder's pid. The kernel
  drops the lock when its holder exits, crashes or is killed, so a lock is never stale.
- the run's outputs, built in a hidden staging folder ``.staging-<pid>/`` inside the folder and
  moved in only once every file is there (the old run's files go aside to ``.old-<pid>/`` and
  are deleted after). ``manifest.json`` (the files, their sizes and SHA-256) is moved in last:
  a folder with outputs and no manifest holds an *incomplete* set (a writer of an older
  version killed part-way), which a rerun of the same scenario simply replaces.

The moves of a publish take milliseconds, with SIGINT and SIGTERM held back; a SIGKILL in
between is repaired by the next writer (the staged set is complete, so it is moved in).
Whatever a killed writer left (staging folders, ``.part`` files) is removed by the next one.

Only the set's own files are ever replaced: run-file names with neither a manifest nor a
scenario.toml (a user's own files), a file a complete run's manifest does not list, and links,
FIFOs or devices of a run file's name are refused in one line (:class:`RunFolder`). Every file
moves in through the one writer, :mod:`fts_mj.atomic`.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import signal
import threading
from pathlib import Path

from fts_mj.errors import OutputError

LOCK = ".fts-mj.lock"
MANIFEST = "manifest.json"
STAGING = ".staging-"
OLD = ".old-"
# files of a run set (also those of older versions, written without a manifest)
FIGURES = ("fig3_estimator", "fig4_position", "fig5_velocity")
# every file a run may write (figures in any of the formats --figure-format allows)
RUN_FILES = ("metrics.json", "trajectory.npz", "trajectory.csv", "scenario.toml",
             *(f"{f}.{fmt}" for f in FIGURES for fmt in ("png", "pdf", "svg")), "sync.mp4")


# -- signals ----------------------------------------------------------------------------------------

class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that every cleanup path runs; the CLI exits with 143."""

    exit_status = 128 + signal.SIGTERM


def _raise_terminated(signum, frame):
    raise Terminated()


def handle_sigterm() -> None:
    """Make SIGTERM (kill, a CI timeout) behave as SIGINT: cleanup runs, no ``.part`` is left.
    (Python's default SIGTERM ends the process with no cleanup.) Main thread only."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise_terminated)


@contextlib.contextmanager
def _signals_held():
    """Hold SIGINT and SIGTERM back for a few renames; delivered when the block ends."""
    sigs = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


# -- the lock ---------------------------------------------------------------------------------------

class FolderLock:
    """The one-writer lock of ``folder`` (created if missing), as a context manager.

    Raises OutputError naming the folder and the holder's pid when another process holds it."""

    def __init__(self, folder, *, option: str = "--out"):
        self.folder = Path(folder)
        self.option = option
        self.fd: int | None = None

    def acquire(self) -> "FolderLock":
        """Take the lock without waiting (OutputError when another process holds it); writes our pid into it."""
        import fcntl

        folder = self.folder
        if folder.exists() and not folder.is_dir():
            raise OutputError(f"{self.option} {str(folder)!r} exists and is not a folder")
        if folder.is_symlink() and not folder.exists():  # mkdir would say "File exists"
            raise OutputError(f"{self.option} {str(folder)!r} is a symbolic link to nothing, or a loop of links: "
                              "remove it, or choose another folder")
        from fts_mj.atomic import open_lock

        self.made = not folder.exists()  # made here: removed again if nothing was put in it
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd = open_lock(folder / LOCK)  # never through a link: it would truncate the file linked to
        except OSError as exc:
            raise OutputError(f"{self.option} {str(folder)!r} cannot be used: {exc.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip()
            os.close(fd)
            if not holder:  # the writer released and emptied it, but a child it forked still holds the lock
                raise OutputError(f"{self.option} {str(folder)!r} is locked by a process that left no pid: a child "
                                  f"that a finished fts-mj process forked (a plug-in law's, say) still holds "
                                  f"{str(folder / LOCK)!r}; end it (fuser -k {str(folder / LOCK)!r}) or choose "
                                  "another folder") from None
            raise OutputError(f"{self.option} {str(folder)!r} is being written by another fts-mj process "
                              f"(pid {holder}); wait for it to finish or choose another folder") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self.fd = fd
        return self

    def release(self) -> None:
        """Release the lock (emptying the pid in it); does nothing when not held."""
        if self.fd is not None:
            with contextlib.suppress(OSError):
                os.ftruncate(self.fd, 0)  # no pid of a finished writer left behind
            if getattr(self, "made", False) and [p.name for p in self.folder.iterdir()] == [LOCK]:
                # a writer interrupted or refused before it wrote anything leaves no folder it made
                with contextlib.suppress(OSError):
                    (self.folder / LOCK).unlink()
                    self.folder.rmdir()
            os.close(self.fd)  # the kernel releases the flock
            self.fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def is_run_folder(folder) -> bool:
    """Whether ``folder`` holds (or is becoming) a run folder: its lock, a manifest or run files."""
    folder = Path(folder)
    return folder.is_dir() and any((folder / f).exists() for f in (LOCK, MANIFEST, *RUN_FILES))


# -- manifest and state ----------------------------------------------------------------------------

def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _entry(path: Path) -> dict:
    """A manifest's line for the file ``path``: its bytes and SHA-256."""
    return {"bytes": path.stat().st_size, "sha256": _sha256(path)}


def write_manifest(folder, names, *, kept_in=None, kept=()) -> Path:
    """``folder/manifest.json`` listing ``names`` (files in ``folder``) and ``kept`` (files in
    the folder ``kept_in``, staying where they are) with bytes and SHA-256."""
    from fts_mj.version import __version__
    from fts_mj.atomic import write_json

    folder = Path(folder)
    files = {n: _entry(folder / n) for n in names}
    files.update({n: _entry(Path(kept_in) / n) for n in kept})
    write_json(folder / MANIFEST, {"fts_mj": __version__, "files": dict(sorted(files.items()))})
    return folder / MANIFEST


def read_manifest(folder) -> dict | None:
    """The manifest of ``folder`` if it is whole and every file it lists is there at its size, else None."""
    folder = Path(folder)
    try:
        m = json.loads((folder / MANIFEST).read_text())
        files = m["files"]
        ok = all((folder / n).stat().st_size == f["bytes"] for n, f in files.items())
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    return m if ok else None


def folder_state(folder) -> tuple[str, list[str]]:
    """("empty" | "complete" | "incomplete", the run files present).

    complete: a manifest whose files are all there (the files it lists); incomplete: run files
    without one (a link of a run file's name counts as present, whatever it points to)."""
    folder = Path(folder)
    m = read_manifest(folder)
    if m is not None:
        return "complete", sorted(m["files"])
    present = [f for f in RUN_FILES if os.path.lexists(folder / f)]
    return ("incomplete" if present else "empty"), present


def recover(folder) -> None:
    """Repair what a killed writer left in ``folder`` (call with the lock held).

    A publish cut by SIGKILL (``.old-<pid>`` exists) is finished from its staged set, which was
    complete; every other staging folder, old set and ``.part`` file is deleted."""
    from fts_mj.atomic import remove_stale_parts

    folder = Path(folder)
    for old in folder.glob(OLD + "*"):
        staged = folder / (STAGING + old.name[len(OLD):])
        if staged.is_dir() and (staged / MANIFEST).exists():
            _move_in(staged, folder)
    for stale in [*folder.glob(OLD + "*"), *folder.glob(STAGING + "*")]:
        shutil.rmtree(stale, ignore_errors=True)
    remove_stale_parts(folder)


def _move_in(staging: Path, folder: Path) -> None:
    """Move the staged files into ``folder`` through the writer, the manifest last."""
    from fts_mj.atomic import move_in

    names = sorted(p.name for p in staging.iterdir() if p.name != MANIFEST)
    for n in names:
        move_in(staging / n, folder / n)
    if (staging / MANIFEST).exists():
        move_in(staging / MANIFEST, folder / MANIFEST)


# -- a run folder ----------------------------------------------------------------------------------

class RunFolder:
    """The folder of one ``fts-mj run``: locked, checked, staged, then published as one set.

    ``with RunFolder(out, toml, force=...) as f:`` locks ``out``, repairs a killed writer's
    leftovers and refuses (OutputError) a folder holding a run of another scenario unless
    ``force``; the outputs go to ``f.staging``; ``f.publish()`` moves them in. Leaving the block
    without ``publish()`` (an error, Ctrl-C, SIGTERM) deletes the staging folder: the folder keeps
    what it held.

    Refused whatever ``force`` says, since they are not fts-mj's to replace: run-file names that
    are links, FIFOs or devices; run files with neither a manifest nor a scenario.toml (a user's
    own ``sync.mp4`` in ``--out .``); beside a complete run, a file its manifest does not list
    of a name the new set writes.

    ``adding=True`` (a video added to its run): when the folder holds a complete run of the same
    scenario, the staged files join that run's set, whose other files stay; otherwise (an empty
    folder, or ``force`` over another run) the set is the staged files and the scenario.toml."""

    def __init__(self, out, scenario_toml: str, *, force: bool = False, adding: bool = False):
        self.out = Path(out)
        self.toml = scenario_toml
        self.force = force
        self.adding = adding
        self.lock = FolderLock(self.out)
        self.staging = self.out / f"{STAGING}{os.getpid()}"
        self.state = "empty"
        self.same = False  # the folder holds a run of this scenario
        self.published = False

    def __enter__(self) -> "RunFolder":
        self.lock.acquire()
        try:
            recover(self.out)
            self.state, present = folder_state(self.out)
            self._check(present)
            self.staging.mkdir()
        except BaseException:
            self.lock.release()
            raise
        return self

    def _check(self, present: list[str]) -> None:
        from fts_mj.atomic import check_replaceable

        for n in (MANIFEST, *present):  # a link or a FIFO of a run file's name is not ours to replace
            check_replaceable(self.out / n)
        old = self.out / "scenario.toml"
        self.same = old.is_file() and old.read_text() == self.toml
        if self.state == "incomplete" and not old.is_file():
            raise OutputError(f"--out {str(self.out)!r} holds {', '.join(present)}, which fts-mj did not write as a "
                              "run (no manifest.json, no scenario.toml); move them away or choose another folder")
        if self.state == "complete":
            self._refuse_strangers(["trajectory.npz", "metrics.json", "scenario.toml"], present)
        if self.state == "empty" or self.force or self.same:
            return
        if not present:  # a manifest that lists nothing: "holds a different run ()"
            raise OutputError(f"--out {str(self.out)!r} holds a {MANIFEST} that lists no files (empty or written by "
                              f"hand), so it cannot say which run it is: remove it, choose another folder or pass "
                              "--force")
        what = "a different run" if self.state == "complete" else "an incomplete set of a different run"
        todo = (f"film it with --from {str(self.out)!r}, choose another --out, or pass --force to replace its run"
                if self.adding else "choose another folder or pass --force to overwrite it")
        raise OutputError(f"--out {str(self.out)!r} holds {what} ({', '.join(present)}); {todo}")

    def _refuse_strangers(self, names, listed) -> None:
        """Refuse when a file of ``names`` is in the folder but not among ``listed`` (its run's files)."""
        strangers = [n for n in names if n not in listed and os.path.lexists(self.out / n)]
        if strangers:
            raise OutputError(f"--out {str(self.out)!r} holds {', '.join(strangers)}, which the run there does not "
                              f"list in its {MANIFEST}; move {'it' if len(strangers) == 1 else 'them'} away or "
                              "choose another folder")

    @property
    def holds_complete_run(self) -> bool:
        """Whether the folder held a complete run when it was locked (one a failed run must not replace)."""
        return self.state == "complete"

    def publish(self) -> list[Path]:
        """Move the staged outputs in as one set, replacing the old run's files; return their paths."""
        from fts_mj.atomic import write_text

        state, present = folder_state(self.out)
        old_set = set(present)  # complete: the manifest's files; incomplete: the run files there
        names = sorted(p.name for p in self.staging.iterdir() if p.name != MANIFEST)
        self._refuse_strangers(names, old_set)
        keep = sorted(old_set - set(names)) if self.adding and self.same and state == "complete" else []
        if "scenario.toml" not in names and "scenario.toml" not in keep:
            write_text(self.staging / "scenario.toml", self.toml)  # every set names its scenario
            names.append("scenario.toml")
        write_manifest(self.staging, names, kept_in=self.out, kept=keep)
        old_dir = self.out / f"{OLD}{os.getpid()}"
        with _signals_held():
            replaced = (old_set | {n for n in names if os.path.lexists(self.out / n)}) - set(keep)
            old_dir.mkdir()
            if (self.out / MANIFEST).exists():  # first: the old set stops being complete
                os.replace(self.out / MANIFEST, old_dir / MANIFEST)
            for n in sorted(replaced - {MANIFEST}):
                if os.path.lexists(self.out / n):
                    os.replace(self.out / n, old_dir / n)
            _move_in(self.staging, self.out)
            self.staging.rmdir()
            shutil.rmtree(old_dir, ignore_errors=True)
        self.published = True
        return [self.out / n for n in [*names, *keep]] + [self.out / MANIFEST]

    def shown(self, text: str) -> str:
        """``text`` with the staging folder's name replaced by the folder's (for messages)."""
        return text.replace(str(self.staging), str(self.out))

    def __exit__(self, exc_type, exc, tb):
        try:
            if not self.published:
                shutil.rmtree(self.staging, ignore_errors=True)
        finally:
            self.lock.release()
        if isinstance(exc, OutputError) and str(self.staging) in str(exc):
            raise OutputError(self.shown(str(exc))) from None  # name the file as the user knows it
        return False


# -- worker processes -------------------------------------------------------------------------------

def watch_parent(parent_pid: int, *, interval: float = 0.5) -> None:
    """In a worker process: ignore Ctrl-C (the parent handles it and ends the workers) and exit
    as soon as the parent is gone, even when it was SIGKILLed, so no worker is left blocked."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch():
        import time

        while os.getppid() == parent_pid:
            time.sleep(interval)
        os._exit(1)

    threading.Thread(target=watch, name="fts-mj-watch-parent", daemon=True).start()


__all__ = ["FolderLock", "RunFolder", "Terminated", "handle_sigterm", "watch_parent",
           "folder_state", "read_manifest", "write_manifest", "recover", "is_run_folder",
           "LOCK", "MANIFEST", "RUN_FILES"]

