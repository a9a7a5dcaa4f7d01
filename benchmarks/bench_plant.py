"""Microseconds per 50 us communication step of DEAPlantCore, next to the bare loop.

Run: ``python benchmarks/bench_plant.py [--short]``.  The plant is stepped in the free
membrane mode (drive 0, the most expensive) with a precomputed 300 V + 100 V 1 kHz input,
so the loop measures step() and nothing else.  Target: at most 8 us per step.
Also the cost of the continuous drive voltage: ``hold`` 1 (cubic Hermite from v, dv)
against ``hold`` 0 (first-order hold), interleaved in one run, as a ratio.
"""
from __future__ import annotations

import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src"))

from common import SHORT, bare_loop, best_of, report  # noqa: E402

from deasense.core.plant import DEAPlantCore  # noqa: E402

H = 50e-6
N = 2000 if SHORT else 20000
REPEATS = 2 if SHORT else 7
TARGET_US = 8.0
# One period of the sensing sine is 20 steps; the bias keeps the membrane moving slightly.
WAVE = [300.0 + 100.0 * math.sin(2.0 * math.pi * 1000.0 * k * H) for k in range(N)]
SLOPE = [2.0 * math.pi * 1000.0 * 100.0 * math.cos(2.0 * math.pi * 1000.0 * k * H) for k in range(N)]


def make_runner(drive: int, hold: int = 0):
    core = DEAPlantCore(drive=drive, hold=hold)

    def run(n: int) -> None:
        core.initialize(0.0)
        step = core.step
        wave, slope = WAVE, SLOPE
        d_in = 4e-3
        t = 0.0
        for k in range(n):
            step(t, H, wave[k], d_in, slope[k])
            t += H
    return run


def main() -> None:
    results = []
    # Interleave the baseline with each measurement: the machine is shared and noisy.
    for drive in (0, 1, 2):
        run = make_runner(drive)
        us_bare = best_of(bare_loop, N, REPEATS)
        us_core = best_of(run, N, REPEATS)
        results.append((drive, us_core, us_bare))
    for drive, us_core, us_bare in results:
        print(report(f"DEAPlantCore.step (drive {drive})", us_core, us_bare,
                     TARGET_US if drive == 0 else None))
    # hold 1 against hold 0, interleaved (best of 7 each, three rounds; short: 2, one)
    h0 = h1 = float("inf")
    run0, run1 = make_runner(0, 0), make_runner(0, 1)
    for _ in range(1 if SHORT else 3):
        h0 = min(h0, best_of(run0, N, REPEATS))
        h1 = min(h1, best_of(run1, N, REPEATS))
    print(f"DEAPlantCore.step hold 1 (cubic Hermite) {h1:.3f} us/step against hold 0 (first-order "
          f"hold) {h0:.3f} us/step: ratio {h1 / h0:.3f}")


if __name__ == "__main__":
    main()
