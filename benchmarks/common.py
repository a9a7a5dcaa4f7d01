"""Shared timing helpers for the benchmarks.

The machines are shared and noisy, so every benchmark reports a *ratio* against a
baseline measured in the same process, interleaved with the measurement, and
takes the best of several repeats of each.

Every benchmark has a short mode, ``--short`` on its command line or
``DEASENSE_BENCH_SHORT=1`` in the environment (:data:`SHORT`): the same measurements on a
few thousand steps and fewer repeats, a smoke run of seconds that the test suite runs
(tests/test_benchmarks.py); its ratios are rough.
"""
from __future__ import annotations

import os
import sys
import time

#: True in the short mode (``--short`` or ``DEASENSE_BENCH_SHORT=1``)
SHORT = "--short" in sys.argv[1:] or os.environ.get("DEASENSE_BENCH_SHORT") == "1"


def argv() -> list[str]:
    """The command-line arguments without ``--short`` (which :data:`SHORT` holds)."""
    return [a for a in sys.argv[1:] if a != "--short"]


def best_of(fn, n: int, repeats: int = 7, clock=time.perf_counter) -> float:
    """Best time per iteration of ``fn(n)`` (which must run n iterations), in microseconds.

    ``clock``: wall time by default; ``time.process_time`` (this process's CPU time) for a
    single-threaded loop on a machine whose other processes steal the CPU.
    """
    best = float("inf")
    for _ in range(repeats):
        t0 = clock()
        fn(n)
        dt = clock() - t0
        best = min(best, dt)
    return best / n * 1e6


def bare_loop(n: int) -> None:
    """The baseline: a Python for-loop doing one float multiply-add per iteration."""
    x = 0.0
    for k in range(n):
        x = x * 0.5 + 1.0


def report(name: str, us_core: float, us_bare: float, target_us: float | None = None) -> str:
    line = (f"{name}: {us_core:.3f} us/step, bare loop {us_bare:.3f} us/iter, "
            f"ratio {us_core / us_bare:.1f}x")
    if target_us is not None:
        verdict = "within" if us_core <= target_us else "ABOVE"
        line += f"; target {target_us:g} us/step: {verdict}"
    return line
