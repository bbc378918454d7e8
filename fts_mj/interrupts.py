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
import signal
import threading

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_depth = 0
_pending: list[int] = []
_saved: dict[int, object] = {}


def _note(signum, frame):  # the deferred handler: remember, raise later; a second signal raises now
    _pending.append(signum)
    if len(_pending) > 1 and signum in _saved:  # pressed twice: the user will not wait for the block's end
        _saved[signum](signum, frame)


@contextlib.contextmanager
def deferred():
    """Within the block, SIGINT and SIGTERM only set a flag; when the outermost block ends, the
    handler of the first one received is called (it raises KeyboardInterrupt, or Terminated
    for the CLI's SIGTERM). Nests; a no-op outside the main thread."""
    global _depth
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if _depth == 0:
        _pending.clear()
        _saved.clear()
        for sig in SIGNALS:
            current = signal.getsignal(sig)
            if callable(current):  # not SIG_IGN, SIG_DFL or a C-level handler (None)
                _saved[sig] = current
                signal.signal(sig, _note)
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if _depth == 0:
            for sig, handler in _saved.items():
                signal.signal(sig, handler)
            _saved.clear()
            if _pending:
                first = _pending[0]
                _pending.clear()
                signal.getsignal(first)(first, None)  # raises, as it would have at the signal


