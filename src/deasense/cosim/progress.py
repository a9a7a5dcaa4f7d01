"""The one progress bar of the project: a line on stderr, live on a terminal, one line per
10 % in a log file, with the elapsed time and an estimate of the time left."""
from __future__ import annotations

import sys
import time


class ProgressBar:
    """A one-line text progress bar over ``total`` units (steps, points)."""

    def __init__(self, total, label, stream=None, unit=""):
        self.total = max(int(total), 1)
        self.label = label
        self.unit = unit
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        #: how many units between two redraws
        self.every = max(self.total // (200 if self.tty else 10), 1)
        self.shown = None

    def update(self, k, note=""):
        """Draw the bar at ``k`` of ``total`` units."""
        self.shown = k
        frac = min(k / self.total, 1.0)
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        bar = "#" * int(30 * frac)
        count = f" {k}/{self.total}{self.unit}" if self.unit else ""
        text = (f"{self.label} [{bar:<30}] {100 * frac:5.1f}%{count}  "
                f"{elapsed:6.1f}s elapsed, ETA {eta:6.1f}s{note}")
        self.stream.write(("\r" + text) if self.tty else (text + "\n"))
        self.stream.flush()

    def close(self, note=""):
        """Draw the final state (100 % unless stopped earlier) and end the line."""
        if self.shown != self.total:
            self.update(self.total, note)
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
