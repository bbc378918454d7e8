"""The paper's figures drawn in processes of their own, so that they cost a run little wall time.

``fts-mj run`` forks a :class:`FigureWorker` before it imports MuJoCo and numba. The worker
imports matplotlib (about a second of CPU) while the run imports, sets up and simulates on
the other core, then waits. Given the finished trajectory (:meth:`FigureWorker.submit`) it
forks one process per further figure (when this process may use more than one core), and
each process draws and writes its figure through
:func:`fts_mj.analysis.plots.paper_figures`, the one place the figures are drawn, with the
one writer (a file appears complete or not at all), while the run writes its other files.
The files are the bytes the run writes when it draws them itself: the same function on the
same data (``tests/test_warm_run.py`` compares them).

It starts only on Linux (``os.fork``), where this process may use two cores or more and one
of them is free (:data:`SETTING`: ``FTS_MJ_FIGURE_WORKER`` = auto, on or off), in a process
that has not imported matplotlib and runs no other thread: the command line's. A fork of a process whose threads run (a notebook, a
test runner) could inherit a lock one of them holds, and where matplotlib is imported
already there is nothing to overlap; :meth:`FigureWorker.start` returns None there, and the
figures are drawn in the process itself (:func:`~fts_mj.outputs.write_outputs` without a
worker).

The run owns its helpers: they ignore Ctrl-C and SIGTERM's handler (the run's cleanup ends
them: :meth:`FigureWorker.close` kills their process group), and they die with the process
that forked them (Linux's parent-death signal), so none outlives an interrupted or killed run.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path


# the environment variable that chooses: "auto" (the default) starts the worker only while a
# core is free for it (_core_free: the 1-minute load average at most the usable cores less one,
# or the threads running right now leaving one): on a
# machine whose cores other jobs hold, the worker's processes only share the run's core, and
# measured there they cost the run about a second more than drawing in its own process;
# "on" starts it wherever it can run at all, "off" never
SETTING = "FTS_MJ_FIGURE_WORKER"


def _core_free(cores: int, others) -> bool:
    """Whether a core of ``cores`` is free for the worker beside the run: the 1-minute load
    average leaves one, or the threads running right now (``others()``, besides this one, or
    None: :func:`~fts_mj.workers.others_running`, read only when the average says no) do.
    Either will do: the average lags a minute behind a job that has just ended, and a single
    moment can miss a job that is waiting."""
    if os.getloadavg()[0] <= cores - 1:
        return True
    now = others()
    return now is not None and now <= cores - 2


def _die_with_parent(parent: int) -> None:
    """Ask Linux to SIGKILL this process when ``parent`` ends (prctl PR_SET_PDEATHSIG); end now
    if it has ended already."""
    import signal

    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # no prctl: the pipe's end (EOF) still ends the worker
        pass
    if os.getppid() != parent:
        os._exit(1)


def _portable(exc: BaseException) -> BaseException:
    """``exc`` if it survives a pickle round trip (OSError, the FtsMjError family), else a
    RuntimeError naming it; the worker's traceback is added as a note for ``--debug``."""
    import pickle
    import traceback

    text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    try:
        out = pickle.loads(pickle.dumps(exc))
    except Exception:  # an exception class that does not unpickle
        out = RuntimeError(f"drawing the figures failed: {type(exc).__name__}: {exc}")
    if hasattr(out, "add_note"):  # Python 3.11+
        out.add_note(f"in the figure worker (pid {os.getpid()}):\n{text}")
    return out


def _draw(job: tuple, stems) -> tuple:
    """Draw and write ``stems`` of ``job`` here: ("ok", paths, warnings) or ("error", exception, warnings);
    warnings as (category, text) pairs, for the run to issue as its own."""
    import warnings

    from fts_mj.analysis.plots import paper_figures

    traj, rest, out, formats, dpi = job
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result = ("ok", paper_figures(traj, rest, out, formats=formats, dpi=dpi, only=stems))
        except Exception as exc:  # reported to the run, which raises it
            result = ("error", _portable(exc))
    return (*result, [(w.category, str(w.message)) for w in caught])


def _in_child(body) -> None:
    """Run ``body()`` in this freshly forked process, then end it (never returns: no cleanup,
    atexit handler or buffered output of the process it was forked from runs here twice)."""
    code = 1
    try:
        body()
        code = 0
    except BaseException:  # noqa: BLE001 - a child ends here whatever happened; its parent sees EOF
        pass
    finally:
        os._exit(code)


def _split(job: tuple, stems: tuple[str, ...], upstream) -> tuple:
    """Draw every one of ``stems``: the first here, each other in a process of its own (the
    worker runs only where two cores or more are usable, :meth:`FigureWorker.start`); a helper
    that dies unreported has its figure drawn here instead. Returns what :func:`_draw`
    returns, for all of them in order. ``upstream``: the worker's pipe to the run, which a
    helper closes."""
    from multiprocessing.connection import Pipe

    helpers = []
    me = os.getpid()
    for stem in stems[1:]:
        reader, writer = Pipe(duplex=False)
        pid = os.fork()
        if pid == 0:
            reader.close()

            def one(stem=stem, writer=writer):
                upstream.close()  # the run's end of the pipe stays the worker's alone
                _die_with_parent(me)
                writer.send(_draw(job, (stem,)))

            _in_child(one)
        writer.close()
        helpers.append((stem, pid, reader))
    mine = stems[:1]
    results = {stem: _draw(job, (stem,)) for stem in mine}
    for stem, pid, reader in helpers:
        try:
            results[stem] = reader.recv()
        except (EOFError, OSError):  # it died (killed, out of memory): its figure is drawn here
            results[stem] = _draw(job, (stem,))
        reader.close()
        os.waitpid(pid, 0)
    caught = [w for stem in stems for w in results[stem][2]]
    for stem in stems:
        if results[stem][0] == "error":
            return ("error", results[stem][1], caught)
    return ("ok", [p for stem in stems for p in results[stem][1]], caught)


def _warm_up() -> None:
    """Load, once and before the helpers are forked, what each of them would otherwise load
    again for its first figure: the fonts, and matplotlib's mathtext parser (a pyparsing
    grammar, built on first use), by drawing a small figure with a mathtext label on a log axis.

    Not :func:`fts_mj.analysis.plots.prepare_text`: with every string of the figures parsed here
    before the fork, the worker and its helpers drew with FreeType faces loaded before it, and
    one in three runs of tests/test_warm_run.py's byte comparison failed in FT_Load_Glyph
    ("invalid outline"); drawn this way, none in a row of runs did."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2.0, 2.0), dpi=120)
    ax = fig.add_subplot()
    ax.set_yscale("log")
    ax.set_ylim(1e-3, 1e1)
    ax.set_ylabel(r"$|\hat v_i - \dot x_0|$ [rad/s]")
    ax.set_title("Fig.")
    FigureCanvasAgg(fig).draw()


def _serve(conn, parent: int) -> None:
    """The worker's life: import matplotlib, wait for one job, draw it, send what came of it."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the run's Ctrl-C is the run's: it ends us
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _die_with_parent(parent)
    # the imports this process exists to overlap with the run's: matplotlib, its Agg canvas
    # and the PNG writer
    import matplotlib.backends.backend_agg  # noqa: F401
    import PIL.PngImagePlugin  # noqa: F401

    import fts_mj.analysis.plots  # noqa: F401
    from fts_mj.runfolder import FIGURES

    _warm_up()
    try:
        job = conn.recv()
    except EOFError:  # the run ended (or needs no figures): nothing to draw
        return
    conn.send(_split(job, FIGURES, conn))


class FigureWorker:
    """A process, forked early, that draws and writes a run's paper figures (module docstring).

    ``start()`` (None where it cannot help), then once ``submit(...)`` and ``result()``;
    ``close()`` always (a context manager closes it). Where the worker cannot draw (it died),
    :meth:`result` draws the figures in this process instead."""

    def __init__(self, pid: int, conn):
        self.pid: int | None = pid
        self._conn = conn
        self._job: tuple | None = None

    @classmethod
    def start(cls) -> "FigureWorker | None":
        """Fork the worker now; None where that would not pay or not be safe (module docstring),
        or where ``FTS_MJ_FIGURE_WORKER`` says so (:data:`SETTING`)."""
        import threading

        from fts_mj.workers import others_running, usable_cores

        setting = os.environ.get(SETTING, "auto").strip().lower()
        if setting not in ("auto", "on", "off"):
            from fts_mj.errors import OutputError

            raise OutputError(f"{SETTING}={os.environ[SETTING]!r}: give auto (the default), on or off")
        if setting == "off":
            return None
        if not sys.platform.startswith("linux") or "matplotlib" in sys.modules or threading.active_count() > 1:
            return None
        cores = usable_cores()
        if cores < 2:  # one core: nothing would run beside the run, the fork would only cost
            return None
        if setting == "auto" and not _core_free(cores, others_running):  # none free for it now (see SETTING)
            return None
        from multiprocessing.connection import Pipe

        ours, theirs = Pipe()
        parent = os.getpid()
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            ours.close()
            os.setpgid(0, 0)  # a group of its own: Ctrl-C at a terminal reaches the run alone
            _in_child(lambda: _serve(theirs, parent))
        theirs.close()
        try:
            os.setpgid(pid, pid)  # also here, whichever of the two runs first
        except OSError:  # it has set it already, or ended
            pass
        return cls(pid, ours)

    def submit(self, traj, rest_intervals, out, *, formats=("png",), dpi: int = 120) -> None:
        """Hand the worker its one job: ``paper_figures(traj, rest_intervals, out, formats=..., dpi=...)``;
        returns at once (the worker draws while the caller writes its other files)."""
        if self._job is not None:
            raise RuntimeError("a FigureWorker draws one run's figures; this one has its job already")
        self._job = (traj, [tuple(r) for r in rest_intervals], Path(out), tuple(formats), dpi)
        try:
            self._conn.send(self._job)
        except OSError:  # it has died: result() draws here
            pass

    def result(self) -> list[Path]:
        """Wait for the figures of :meth:`submit`: their paths, in ``paper_figures``' order.
        Raises what drawing them raised (an unwritable folder's OSError, ...), and issues the
        warnings drawing them issued. A worker that died drew nothing: the figures are drawn
        here."""
        import warnings

        if self._job is None:
            raise RuntimeError("FigureWorker.result() before submit()")
        try:
            status, value, caught = self._conn.recv()
        except (EOFError, OSError):
            status = None
        self.close()
        if status is None:
            from fts_mj.analysis.plots import paper_figures

            traj, rest, out, formats, dpi = self._job
            warnings.warn("the figure worker ended without drawing; the figures are drawn in this process", stacklevel=2)
            return paper_figures(traj, rest, out, formats=formats, dpi=dpi)
        for category, text in caught:
            warnings.warn(text, category, stacklevel=2)
        if status == "error":
            raise value
        return value

    def close(self) -> None:
        """End the worker and every helper it forked (their process group), and reap it;
        idempotent. Whatever they left half-written lies in the run's staging folder, which
        the run folder removes."""
        import signal

        if self.pid is None:
            return
        pid, self.pid = self.pid, None
        try:
            os.killpg(pid, signal.SIGKILL)
        except OSError:  # no group of its own (setpgid lost a race with its end): the worker alone
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
        try:
            os.waitpid(pid, 0)
        except ChildProcessError:
            pass
        self._conn.close()

    def __enter__(self) -> "FigureWorker":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
