#!/usr/bin/env python3
"""The self-sensing actuator FMU at a 1 ms step against the three-FMU SSP at 50 us.

Both run the same system with the same parameters (the Table IV validation sine,
ssp/Sine0p5Hz.ssv) for the same simulated time, interleaved in one process, each timed as
a user would call it (unpacking and instantiation included):

* ``SelfSensingActuator.fmu`` in fmpy (``simulate_fmu``, co-simulation, 1 ms communication
  step, 20 inner steps of 50 us per step, the main outputs recorded every step);
* ``ssp/Sine0p5Hz.ssp`` (amplifier, plant, estimator FMUs) on the project runner
  (``run_ssp``) at its 50 us step.

The two give the same stroke and estimate at every millisecond (checked here on d, d_hat).
Printed: wall time per simulated second, the actuator's real-time factor and its speed-up
over the SSP, as ratios of best-of-N times measured side by side; the same from the
process CPU time, which a loaded machine (the wall clock of a shared one) moves less.
Targets: actuator >= 3x real time, >= 1.8x faster than the SSP.

    python benchmarks/bench_actuator.py [--short]

``--short``: 0.5 s simulated, one repeat each (a smoke run for the test suite).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from fmpy import simulate_fmu  # noqa: E402

from deasense.cosim import ssp as sspfile  # noqa: E402
from deasense.cosim.runner import run_ssp  # noqa: E402

FMU = ROOT / "fmus" / "SelfSensingActuator.fmu"
SSP = ROOT / "ssp" / "Sine0p5Hz.ssp"
SSV = ROOT / "ssp" / "Sine0p5Hz.ssv"
H_COMM = 1e-3
OUTPUTS = ("d", "velocity", "d_hat", "C_hat", "excited", "v_out", "v_meas", "i_meas", "clamped")
TARGET_REAL_TIME = 3.0
TARGET_SPEEDUP = 1.8


def actuator_run(stop: float):
    return simulate_fmu(str(FMU), start_time=0.0, stop_time=stop, step_size=H_COMM,
                        output_interval=H_COMM, start_values=sspfile.read_ssv(SSV),
                        output=list(OUTPUTS), fmi_type="CoSimulation")


def ssp_run(stop: float):
    return run_ssp(SSP, stop_time=stop)


def timed(fn, stop):
    w, c = time.perf_counter(), time.process_time()
    out = fn(stop)
    return time.perf_counter() - w, time.process_time() - c, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--short", action="store_true", help="0.5 s simulated, one repeat")
    ap.add_argument("--stop-time", type=float, default=None, help="simulated time [s] (default 4)")
    ap.add_argument("--repeats", type=int, default=None, help="repeats of each (default 3)")
    args = ap.parse_args(argv)
    if not (FMU.exists() and SSP.exists()):
        print("build first: python build_fmus.py", file=sys.stderr)
        return 1
    stop = args.stop_time or (0.5 if args.short else 4.0)
    repeats = args.repeats or (1 if args.short else 3)
    best = {"actuator": [np.inf, np.inf], "ssp": [np.inf, np.inf]}
    results = {}
    for _ in range(repeats):  # interleaved: the machine is shared and its load moves
        for name, fn in (("actuator", actuator_run), ("ssp", ssp_run)):
            wall, cpu, results[name] = timed(fn, stop)
            best[name] = [min(best[name][0], wall), min(best[name][1], cpu)]
    act, ref = results["actuator"], results["ssp"]
    stride = int(round(H_COMM / ref.meta["step_size"]))
    for mine, theirs in (("d", "plant.d"), ("d_hat", "estimator.d_hat")):
        if not np.array_equal(act[mine], ref[theirs][::stride]):
            print(f"the actuator's {mine} differs from the SSP's {theirs}: not the same run",
                  file=sys.stderr)
            return 1
    print(f"{stop:g} s of the 0.5 Hz validation sine, best of {repeats}, interleaved; "
          f"same d and d_hat at every 1 ms point")
    for i, clock in enumerate(("wall", "CPU")):
        a, s = best["actuator"][i], best["ssp"][i]
        rt, speed = stop / a, s / a
        verdict = ("within" if rt >= TARGET_REAL_TIME and speed >= TARGET_SPEEDUP
                   else "BELOW (a loaded machine moves the wall clock)")
        print(f"  {clock:4s}: actuator FMU at 1 ms (fmpy) {a / stop:6.3f} s per simulated s "
              f"({rt:.2f}x real time); three-FMU SSP at 50 us (runner) {s / stop:6.3f} s per "
              f"simulated s ({stop / s:.2f}x real time); speed ratio SSP / actuator {speed:.2f}x; targets "
              f">= {TARGET_REAL_TIME:g}x real time, >= {TARGET_SPEEDUP:g}x faster: {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
