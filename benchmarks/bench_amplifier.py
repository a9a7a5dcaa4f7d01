"""Microseconds per step of AmplifierCore next to the bare loop of benchmarks/common.py.

Run: ``python benchmarks/bench_amplifier.py [n_steps] [--short]``.  Each configuration
is timed interleaved with the bare loop (best of several repeats, see common.py),
so a busy shared machine shows up in both numbers and the ratio stays meaningful.
The loop passes a plausible load (the plant's voltage and a sensing-size current)
so the measurement chain does its usual work, and t is recomputed from an
integer counter like a master does, which is part of every step's cost.  Every timed
run starts from t = 0 on a freshly initialized core (a core only steps on from where it is).
"""
from __future__ import annotations

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "src"))
sys.path.insert(0, HERE)

from common import SHORT, argv, bare_loop, best_of, report  # noqa: E402

from deasense.core.amplifier import AmplifierCore  # noqa: E402

H = 50e-6
TARGET_US = 3.0

CONFIGS = {
    "default (calibration sine + 1 kHz injection)": {},
    "sinesweep 0-10 Hz": {"waveform": 4, "sweep_f1": 10.0},
    "filtered increasing square": {"waveform": 3},
    "external v_ref": {"waveform": 0},
    "multisine injection": {"sense_mode": 2},
}


def make_runner(core):
    def run(n):
        core.initialize(0.0)       # from t = 0 again: the core refuses a step back in time
        step = core.step
        h = H
        for k in range(n):
            step(k * h, h, 1000.0, 1300.0, 20e-6)
    return run


def main(n: int = 50_000, repeats: int = 7) -> list[str]:
    lines = []
    for name, params in CONFIGS.items():
        core = AmplifierCore(**params)
        run = make_runner(core)
        run(1000)  # warm-up: first-step coefficients, caches
        us_core = best_of(run, n, repeats)
        us_bare = best_of(bare_loop, n, repeats)
        line = report(f"amplifier, {name}", us_core, us_bare, TARGET_US)
        print(line)
        lines.append(line)
    return lines


if __name__ == "__main__":
    args = argv()
    main(int(args[0]) if args else (2_000 if SHORT else 50_000), 2 if SHORT else 7)
