"""Write files under a temporary name and rename: a reader sees a complete file or none."""
from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
from pathlib import Path

from fts_mj.errors import OutputError


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; on success rename it to ``path``, else delete it."""
    path = Path(path)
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
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError):  # a full disk, a read-only folder: one line naming the file
            err = write_error(path, exc)
            if err is not None:
                raise err from None
        raise


def remove_stale_parts(folder) -> list[Path]:
    """Delete temporary files a killed writer left in ``folder`` (never complete outputs)."""
    folder = Path(folder)
    stale = list(folder.glob(".*.part")) if folder.is_dir() else []
    for p in stale:
        with contextlib.suppress(FileNotFoundError):
            p.unlink()
    return stale


def write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (complete file or none)."""
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text)


def write_json(path, obj) -> None:
    """Write ``obj`` as indented JSON (no NaN or inf allowed) to ``path`` atomically."""
    write_text(path, json.dumps(obj, indent=2, allow_nan=False) + "\n")


# errors of writing that are the machine's state, not a bug: reported as one line naming the file
WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO, errno.EACCES, errno.EPERM}


def write_error(path, exc: OSError) -> OutputError | None:
    """The one-line OutputError for an OSError met while writing ``path`` (a full disk...), or None."""
    if exc.errno not in WRITE_ERRNOS:
        return None
    return OutputError(f"cannot write {str(path)!r}: {exc.strerror or os.strerror(exc.errno)}")
