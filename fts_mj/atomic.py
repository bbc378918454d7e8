"""The one writer: every file fts-mj writes goes through this module.

A file is written under a temporary name beside its target and renamed over it, so a reader
sees a complete file or none (:func:`atomic_path`, :func:`write_text`, :func:`write_bytes`,
:func:`write_json`, :func:`move_in`). Before it replaces anything, the writer checks what is
there (:func:`check_replaceable`): it replaces a regular file, and refuses, in one line naming
the path, a symbolic link (renaming over it would drop the link; writing through it would
reach a file elsewhere), a device node, a FIFO, a socket or a folder. The lock files of run
folders are opened here too (:func:`open_lock`), never through a link.

Which files of a folder belong to the set being written (and which are a user's own) is the
run folder's concern (:mod:`fts_mj.runfolder`); it moves its files in with :func:`move_in`.

JSON is written without NaN or infinity: :func:`json_safe` writes a non-finite number as
``null`` and names it, with what it was, under the top-level key ``"non_finite"``.
"""
from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import stat
import tempfile
from pathlib import Path

from fts_mj.errors import OutputError

NON_FINITE = "non_finite"  # the key of a JSON document naming the values written as null


# -- what may be replaced ---------------------------------------------------------------------------

def _kind(mode: int) -> str | None:
    """What a file of ``mode`` is, when the writer must not replace it (None: a regular file)."""
    if stat.S_ISREG(mode):
        return None
    for test, name in ((stat.S_ISLNK, "symbolic link"), (stat.S_ISDIR, "folder"), (stat.S_ISFIFO, "FIFO (named pipe)"),
                       (stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device"), (stat.S_ISSOCK, "socket")):
        if test(mode):
            return name
    return "special file"


def check_replaceable(path) -> None:
    """Refuse (:class:`OutputError`, one line) to replace ``path`` unless it is absent or a
    regular file: a symbolic link (even to a regular file), a device node, a FIFO, a socket or a
    folder stays as it is."""
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise OutputError(f"cannot write {str(path)!r}: {exc.strerror}") from None
    kind = _kind(st.st_mode)
    if kind is None:
        return
    if kind == "symbolic link":
        raise OutputError(f"{str(path)!r} is a symbolic link (to {os.readlink(path)!r}); fts-mj does not write through "
                          "or over links: remove the link or choose another name")
    raise OutputError(f"{str(path)!r} is a {kind}, not a file fts-mj may replace; choose another name")


# -- writing ----------------------------------------------------------------------------------------

@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; on success rename it to ``path``, else delete it.

    Refuses (OutputError) when ``path`` is there and not a regular file (see
    :func:`check_replaceable`), before anything is written and again before the rename."""
    path = Path(path)
    check_replaceable(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    except OSError as exc:
        raise OutputError(f"cannot write {str(path)!r}: {exc.strerror}") from None
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual mode
    try:
        yield Path(tmp)
        check_replaceable(path)  # a link or FIFO put there while we wrote
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError):  # a full disk, a read-only folder: one line naming the file
            err = write_error(path, exc)
            if err is not None:
                raise err from None
        raise


def move_in(src, dst) -> None:
    """Rename the complete file ``src`` to ``dst`` (same file system), refusing as
    :func:`check_replaceable` does when ``dst`` is there and not a regular file."""
    check_replaceable(dst)
    os.replace(src, dst)


def remove_stale_parts(folder) -> list[Path]:
    """Delete temporary files a killed writer left in ``folder`` (never complete outputs)."""
    folder = Path(folder)
    stale = list(folder.glob(".*.part")) if folder.is_dir() else []
    for p in stale:
        with contextlib.suppress(FileNotFoundError):
            if p.is_file() and not p.is_symlink():  # ours are regular files; a link named so is not ours
                p.unlink()
    return stale


def write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (complete file or none)."""
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)


def write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (complete file or none)."""
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text)


def write_json(path, obj) -> None:
    """Write ``obj`` as indented JSON to ``path`` atomically; non-finite numbers become null,
    named under ``"non_finite"`` (see :func:`json_safe`)."""
    write_text(path, json.dumps(json_safe(obj), indent=2, allow_nan=False) + "\n")


def json_safe(obj):
    """``obj`` with every non-finite float (NaN, ±inf; numpy's too) replaced by None, numpy
    scalars and arrays as Python numbers and lists. When ``obj`` is a dict and some value was
    not finite, the copy gains ``"non_finite"``: {dotted path: "nan" | "inf" | "-inf"}, so that a
    null says why it is one (``{"metrics": {"max_abs_torque": nan}}`` gives
    ``"non_finite": {"metrics.max_abs_torque": "nan"}``). Merged with one ``obj`` already has."""
    found: dict[str, str] = {}

    def clean(v, where: str):
        if hasattr(v, "tolist") and not isinstance(v, (str, bytes)):  # numpy scalar or array
            v = v.tolist()
        if isinstance(v, float):
            if math.isfinite(v):
                return v
            found[where] = repr(v)
            return None
        if isinstance(v, dict):
            return {k: clean(x, f"{where}.{k}" if where else str(k)) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x, f"{where}[{i}]") for i, x in enumerate(v)]
        return v

    out = clean(obj, "")
    if found and isinstance(out, dict):
        out[NON_FINITE] = {**(out.get(NON_FINITE) or {}), **found}
    return out


# -- lock files -------------------------------------------------------------------------------------

def open_lock(path) -> int:
    """A read-write descriptor of the lock file ``path``, created if missing; never through a
    symbolic link (a lock must not truncate the file a link points to) and never of a FIFO or
    device. Raises OutputError naming the path."""
    path = Path(path)
    check_replaceable(path)
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as exc:
        if exc.errno == errno.ELOOP:  # a link put there since the check
            check_replaceable(path)
        raise
    kind = _kind(os.fstat(fd).st_mode)
    if kind is not None:
        os.close(fd)
        raise OutputError(f"{str(path)!r} is a {kind}, not a lock file fts-mj may use; remove it")
    return fd


# errors of writing that are the machine's state, not a bug: reported as one line naming the file
WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO, errno.EACCES, errno.EPERM}


def write_error(path, exc: OSError) -> OutputError | None:
    """The one-line OutputError for an OSError met while writing ``path`` (a full disk...), or None."""
    if exc.errno not in WRITE_ERRNOS:
        return None
    return OutputError(f"cannot write {str(path)!r}: {exc.strerror or os.strerror(exc.errno)}")
