"""Shared timing helpers for the benchmarks.

The machines are shared and noisy, so every benchmark reports a *ratio* against a
baseline measured in the same process, interleaved with the measurement, and
takes the best of several repeats of each.
"""
from __future__ import annotations

import time


def best_of(fn, n: int, repeats: int = 7) -> float:
    """Best wall time per call of ``fn(n)`` (which must run n iterations), in microseconds."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(n)
        dt = time.perf_counter() - t0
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
