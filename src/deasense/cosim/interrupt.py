"""Stopping a run cleanly on Ctrl-C (SIGINT) or SIGTERM, at the next communication point.

Python turns SIGINT into a ``KeyboardInterrupt`` raised wherever the main thread happens
to be, and with pythonfmu that is often inside an FMU's own Python code, which then
reports a failed step ("fmi2DoStep refused the step ... KeyboardInterrupt"); SIGTERM
kills the process with nothing cleaned up.  Inside :func:`watch` both signals only set a
flag; the masters look at it once per communication step (:func:`requested`, or the list
:data:`FLAG` directly in a hot loop), stop there, terminate and free their FMUs, remove
their temporary folders, close their streams (marked incomplete) and raise
:class:`Interrupted`.

The handlers are installed only from the main thread (elsewhere :func:`watch` only
shares the flag), never over a signal that is ignored (``nohup``, a background job), and
the previous handlers are restored when the outermost :func:`watch` ends; nested watches
share one flag.  A second signal of the same kind while the first is being honoured
restores the previous handler and re-delivers the signal: the way out of an FMU that
hangs inside one step.
"""
from __future__ import annotations

import contextlib
import os
import signal
import threading

__all__ = ["Interrupted", "watch", "requested", "check", "FLAG", "EXIT_CODES"]

#: ``FLAG[0]``: the number of the signal received inside :func:`watch`, else 0.
FLAG = [0]

#: The exit codes a command line gives an interrupted run (128 + the signal's number).
EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_lock = threading.Lock()
_depth = 0
_saved: dict = {}


class Interrupted(BaseException):
    """A run stopped on SIGINT / SIGTERM at a communication point, after cleaning up.

    Like ``KeyboardInterrupt`` it is not an ``Exception``: handlers that record a failed
    run (``except Exception``) let it through.

    Attributes
    ----------
    signal : int
        the signal received (``signal.SIGINT`` or ``signal.SIGTERM``).
    time : float or None
        [s] the communication point reached (None: before the first step).
    stop_time : float or None
        [s] the run's stop time.
    kept : list of str
        what was kept on disk (a closed, incomplete stream; a sweep's finished points).
    partial : Result or None
        the rows recorded in memory up to ``time`` (None when streaming or not a run).
    exit_code : int
        130 for SIGINT, 143 for SIGTERM (128 + the signal's number).
    """

    def __init__(self, signum: int, time=None, stop_time=None, kept=(), partial=None,
                 what: str = ""):
        self.signal = int(signum)
        self.time = time
        self.stop_time = stop_time
        self.kept = [os.fspath(k) if isinstance(k, os.PathLike) else str(k) for k in kept]
        self.partial = partial
        self.what = what
        super().__init__(self.line())

    @property
    def signame(self) -> str:
        try:
            return signal.Signals(self.signal).name
        except ValueError:
            return f"signal {self.signal}"

    @property
    def exit_code(self) -> int:
        return 128 + self.signal

    def line(self) -> str:
        """One line: where the run stopped and what was kept, e.g. ``interrupted (SIGINT)
        at t = 4.9 s of 20 s; nothing written``."""
        where = f"interrupted ({self.signame})"
        if self.what:
            where += f" {self.what}"
        elif self.time is not None:
            where += f" at t = {self.time:.6g} s" + (f" of {self.stop_time:g} s"
                                                      if self.stop_time is not None else "")
        kept = ("kept " + ", ".join(self.kept)) if self.kept else "nothing written"
        return f"{where}; {kept}"

    def __str__(self) -> str:
        return self.line()

    def __reduce__(self):   # picklable (a Dask worker may raise it)
        return (_rebuild, (self.signal, self.time, self.stop_time, self.kept, None, self.what))


def _rebuild(*args):
    return Interrupted(*args)


def _handler(signum, frame):
    if FLAG[0] == signum:
        # asked twice: give the signal back to the previous handler (a hung step)
        previous = _saved.get(signum, signal.SIG_DFL)
        signal.signal(signum, previous)
        if callable(previous):
            previous(signum, frame)
        else:
            signal.raise_signal(signum)
        return
    FLAG[0] = signum


def requested() -> int:
    """The signal received inside :func:`watch` (0: none)."""
    return FLAG[0]


def check(time=None, stop_time=None, kept=(), partial=None) -> None:
    """Raise :class:`Interrupted` if a signal was received inside :func:`watch`."""
    if FLAG[0]:
        raise Interrupted(FLAG[0], time, stop_time, kept, partial)


@contextlib.contextmanager
def watch():
    """Within the block SIGINT and SIGTERM set :data:`FLAG` instead of raising / killing.

    Reentrant; handlers only from the main thread, restored by the outermost exit (which
    also clears the flag).  A ``KeyboardInterrupt`` that still arrives (a signal received
    before the block, or in a thread) is not touched.
    """
    global _depth
    main = threading.current_thread() is threading.main_thread()
    with _lock:
        outer = _depth == 0
        _depth += 1
        if outer:
            FLAG[0] = 0
            if main:
                for sig in _SIGNALS:
                    current = signal.getsignal(sig)
                    if current is signal.SIG_IGN or current is None:
                        continue  # ignored on purpose (nohup, a background job), or not Python's
                    _saved[sig] = current
                    signal.signal(sig, _handler)
    try:
        yield FLAG
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                if threading.current_thread() is threading.main_thread():
                    for sig, previous in list(_saved.items()):
                        signal.signal(sig, previous)
                    _saved.clear()
                FLAG[0] = 0
