"""The one progress bar of the project: a line on stderr, live on a terminal, about ten lines
in a log file (``lines``), with the elapsed time and an estimate of the time left.

The runner draws it over communication steps, the cores and the stock master through
:func:`step_callback`, a sweep over points (:meth:`ProgressBar.step`, with the failures in
its note and every failure on a line of its own in a log).
"""
from __future__ import annotations

import sys
import time


class ProgressBar:
    """A one-line text progress bar over ``total`` units (steps, points).

    ``done`` units may be finished before the bar starts (a resumed sweep): they count in the
    bar but not in the rate behind the estimate of the time left.
    """

    def __init__(self, total, label, stream=None, unit="", done=0, lines=10):
        self.total = max(int(total), 1)
        self.label = label
        self.unit = unit
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self.start = self.k = int(done)
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        #: how many units between two redraws
        self.every = max(self.total // (200 if self.tty else lines), 1)
        self.shown = None
        #: units that failed (:meth:`step`), counted in the note
        self.failed = 0

    def update(self, k, note="", detail=""):
        """Draw the bar at ``k`` of ``total`` units; ``note`` follows the time on the bar,
        ``detail`` only on a log's line."""
        self.shown = self.k = k
        frac = min(k / self.total, 1.0)
        elapsed = time.perf_counter() - self.t0
        ran = k - self.start
        eta = elapsed / ran * (self.total - k) if ran > 0 else 0.0
        bar = "#" * int(30 * frac)
        count = f" {k}/{self.total} {self.unit}" if self.unit else ""
        text = (f"{self.label} [{bar:<30}] {100 * frac:5.1f}%{count}  "
                f"{elapsed:6.1f}s elapsed, ETA {eta:6.1f}s{note}")
        self.stream.write(("\r" + text + "\x1b[K") if self.tty else (text + detail + "\n"))
        self.stream.flush()

    def step(self, detail="", failed=False):
        """One more unit done (``failed``: a failed one): redraw on a terminal; in a log a line
        every ``every`` units, at the end, and for every failure, with ``detail``."""
        self.k += 1
        self.failed += bool(failed)
        note = f", {self.failed} failed" if self.failed else ""
        if self.tty or failed or self.k >= self.total or self.k % self.every == 0:
            self.update(self.k, note, detail)
        if self.tty and self.k >= self.total:
            self.stream.write("\n")
            self.stream.flush()

    def close(self, note=""):
        """Draw the final state (100 % unless stopped earlier) and end the line."""
        if self.shown != self.total:
            self.update(self.total, note)
        if self.tty:
            self.stream.write("\n")
        self.stream.flush()

    def abandon(self):
        """End a live line without drawing more (a run stopped by a signal)."""
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def step_callback(label, on=True):
    """A progress callback ``report(k, n)`` (the cores' and the stock master's), drawing a
    :class:`ProgressBar`; None when ``on`` is false."""
    if not on:
        return None
    state = {"bar": None, "next": 0}

    def report(k, n):
        if state["bar"] is None:
            state["bar"] = ProgressBar(n, label)
            state["next"] = state["bar"].every
        bar = state["bar"]
        if k >= n:
            bar.close()
        elif k >= state["next"]:
            bar.update(k)
            state["next"] = (k // bar.every + 1) * bar.every
    return report
