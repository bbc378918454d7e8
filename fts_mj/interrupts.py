"""Ctrl-C and SIGTERM held back while C extensions are being set up, delivered right after.

A KeyboardInterrupt raised inside an extension's initialisation or one of its calls does not
come out as a KeyboardInterrupt: ``import mujoco`` fails with "ImportError: initialization
failed", a pybind11 setter turns it into a TypeError (``MjsMaterial.rgba``), a C callback
prints "Exception ignored" and goes on (the run then completes with exit status 0). So
during the imports and the scene build the signal only sets a flag, and the block ends by
calling the handler it stood in for (Python's, which raises KeyboardInterrupt, or the CLI's
SIGTERM handler, which raises :class:`~fts_mj.runfolder.Terminated`), from plain Python,
where every cleanup path runs. The blocks are short (the imports and the composition of the
scene, seconds at most), so a Ctrl-C stays prompt; a second one raises at once.

Only Python-level handlers are stood in for: a signal ignored (a pool worker's SIGINT) or
left to the system (SIGTERM outside the CLI: the process ends), and any thread other than
the main one, leave the block a no-op.
"""
from __future__ import annotations

import contextlib

# the C module under `signal`: importing `signal` itself builds its enums (milliseconds, far
# more on a loaded machine), a window at the very start of the `fts-mj` process that a
# Ctrl-C would hit before anything holds it back
import _signal as signal

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_depth = 0
_pending: list[int] = []
_saved: dict[int, object] = {}


def _note(signum, frame):  # the deferred handler: remember, raise later; a second signal raises now
    _pending.append(signum)
    if len(_pending) > 1 and signum in _saved:  # pressed twice: the user will not wait for the block's end
        _saved[signum](signum, frame)


def _stand_in() -> None:
    for sig in SIGNALS:  # also those given a Python handler since the outermost block began
        current = signal.getsignal(sig)
        if sig not in _saved and current is not _note and callable(current):  # not SIG_IGN, SIG_DFL, None
            try:
                signal.signal(sig, _note)
            except ValueError:  # not the main thread: nothing to stand in for
                return
            _saved[sig] = current


def _enter() -> None:
    global _depth
    if _depth == 0:
        _pending.clear()
        _saved.clear()
    _stand_in()
    _depth += 1


def _exit() -> None:
    global _depth
    _depth -= 1
    if _depth == 0:
        for sig, handler in _saved.items():
            signal.signal(sig, handler)
        _saved.clear()
        if _pending:
            first = _pending[0]
            _pending.clear()
            signal.getsignal(first)(first, None)  # raises, as it would have at the signal


@contextlib.contextmanager
def deferred():
    """Within the block, SIGINT and SIGTERM only set a flag; when the outermost block ends, the
    handler of the first one received is called (it raises KeyboardInterrupt, or Terminated
    for the CLI's SIGTERM). Nests; a no-op outside the main thread."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _enter()
    try:
        yield
    finally:
        _exit()


_held = False


def hold() -> None:
    """Begin holding signals back with no block to end it: the `fts-mj` process calls this
    first thing in ``import fts_mj`` (before the package's own imports), and its entry point
    :func:`fts_mj.cli.main` calls :func:`release` at the end of its start-up. Calling it again
    adds the signals given a Python handler since (the CLI's SIGTERM)."""
    global _held
    if _held:
        _stand_in()  # the same level: only the new handlers are stood in for
        return
    _enter()
    _held = True


def holding() -> bool:
    """Whether :func:`hold` is in force (the `fts-mj` process, until its start-up is over)."""
    return _held


def release() -> None:
    """End :func:`hold`: a signal received meanwhile is raised now, or at the end of the
    enclosing :func:`deferred` block."""
    global _held
    if _held:
        _held = False
        _exit()
