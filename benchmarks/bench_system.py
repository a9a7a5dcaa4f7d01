#!/usr/bin/env python3
"""Co-simulation masters: microseconds per 50 us step of the whole system.

Compares, in one run on the default SSP: the project runner over FMI, fmpy's stock
``simulate_ssp`` (same FMUs, same parameters from the flat .ssv) and the cores
stepped in-process without FMI.  The ratios against the stock master are what to
read; absolute numbers move with the machine's load.

Run: ``python benchmarks/bench_system.py [--short]`` (after build_fmus.py); the short mode
runs 0.02 s of simulated time once per master instead of 0.25 s twice.
"""
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "benchmarks"))

from common import SHORT  # noqa: E402

from deasense.cosim.runner import run_ssp  # noqa: E402
from deasense.cosim.stock import stock_rows  # noqa: E402
from deasense.cosim.system import run_system  # noqa: E402

SSP = ROOT / "ssp" / "DEASelfSensing.ssp"
T = 0.02 if SHORT else 0.25
H = 50e-6


def timed(fn):
    best = float("inf")
    for _ in range(1 if SHORT else 2):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best / (T / H) * 1e6


if __name__ == "__main__":
    if not SSP.exists():
        sys.exit("build first: python build_fmus.py")
    stock = timed(lambda: stock_rows(SSP, T, H, SSP.with_suffix(".ssv")))
    runner = timed(lambda: run_ssp(SSP, stop_time=T))
    cores = timed(lambda: run_system(SSP, stop_time=T))
    real = H * 1e6
    print(f"stock fmpy simulate_ssp: {stock:7.1f} us/step ({real / stock:.2f}x real time)")
    print(f"project runner (FMI):    {runner:7.1f} us/step ({real / runner:.2f}x real time), "
          f"ratio stock / runner {stock / runner:.2f}x; target >= 1.5x real time (the continuous "
          f"drive voltage included): {'within' if real / runner >= 1.5 else 'BELOW (or a loaded machine)'}")
    print(f"cores in-process:        {cores:7.1f} us/step ({real / cores:.2f}x real time), "
          f"ratio stock / cores {stock / cores:.2f}x")
