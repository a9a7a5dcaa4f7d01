"""What stands between the best configuration and half the paper configuration's errors on
the paper device (docs/guide/paper_device.md, "What is in reach").

The best configuration on the paper device (:data:`deasense.analysis.device.BEST_CONFIG`) is
run on the device and on the device without its session drift, as if a drift tracker were
perfect.  On each, a viscoelastic-aware map is tried offline: the capacitance estimate is
taken back to its static value by inverting a C that follows the film's Maxwell branch,

    C_s = (C_hat + k LP_tau(C_s)) / (1 + k),

(LP_tau a first-order low-pass), with (k, tau) chosen on the calibration run alone as the
pair whose refitted cubic leaves the smallest residual there, then the cubic refitted.  The
paper configuration on the device is the reference of every ratio.  Shipped seeds
(calibration 1, validation 2-5), the cores master.

    python studies/paper_device_bound.py       # about 2 min on 2 cores
"""
from __future__ import annotations

import itertools
import multiprocessing as mp

import numpy as np
from scipy.signal import lfilter

from deasense.analysis import device
from deasense.analysis.accuracy import SETTLE_TIME, self_sensing_error
from deasense.analysis.best import calibration_map
from deasense.analysis.calibration_fit import fit_calibration
from deasense.cosim import project as projects
from deasense.cosim.experiments import VALIDATION
from deasense.cosim.system import run_system

RUNS = ("Calibration", *VALIDATION)
KS = (-0.06, -0.05, -0.04, -0.03, -0.02)
TAUS = (0.02, 0.035, 0.05, 0.07, 0.1)
TS = 50e-6


def record(job):
    name, params = job
    r = run_system(projects.current().ssp(name), parameters=params,
                   record=["plant.d", "estimator.C_hat"])
    return r.time, r["plant.d"], r["estimator.C_hat"]


def static_c(c, k, tau):
    """C_s of the module docstring, vectorised: LP_tau(C_s) is a first-order low-pass of C_hat
    with the coefficient a / (1 + k), a = T_s / tau."""
    if k == 0.0:
        return c
    a = TS / tau / (1.0 + k)
    lp = lfilter([a], [1.0, a - 1.0], c, zi=[(1.0 - a) * c[0]])[0]
    prev = np.concatenate(([c[0]], lp[:-1]))
    return (c + k * prev) / (1.0 + k)


def fit(cal, k, tau):
    t, d, c = cal
    keep = t >= t[0] + SETTLE_TIME
    cs = static_c(c, k, tau)
    m = calibration_map(fit_calibration(cs[keep], d[keep]))
    return m, float(np.sqrt(np.mean((m(cs[keep]) - d[keep]) ** 2)))


def figures(runs, k=0.0, tau=1.0):
    m, _ = fit(runs["Calibration"], k, tau)
    out = {}
    for name in VALIDATION:
        t, d, c = runs[name]
        err, _, _ = self_sensing_error(t, d, m(static_c(c, k, tau)), SETTLE_TIME)
        out[name] = (float(np.sqrt(np.mean(err ** 2))), float(np.max(np.abs(err))))
    return out


def identified(runs):
    """(k, tau) of the smallest calibration residual, on the calibration run only."""
    return min(itertools.product(KS, TAUS), key=lambda kt: fit(runs["Calibration"], *kt)[1])


def main():
    dev = device.read_device()
    nodrift = {k: v for k, v in dev.items() if not k.startswith("plant.drift")}
    sets = {"paper": {**dev}, "best": {**dev, **device.BEST_CONFIG},
            "best, no drift": {**nodrift, **device.BEST_CONFIG}}
    jobs = [(name, params) for params in sets.values() for name in RUNS]
    with mp.Pool(2) as pool:
        rec = pool.map(record, jobs)
    runs = {key: dict(zip(RUNS, rec[i * len(RUNS):(i + 1) * len(RUNS)]))
            for i, key in enumerate(sets)}
    ref = figures(runs["paper"])
    print("best / paper configuration on the paper device, per run: peak, RMS")
    print(f"{'':34s}" + "".join(f"{n:>14s}" for n in VALIDATION))
    for key in ("best", "best, no drift"):
        kt = identified(runs[key])
        print(f"{key}: the calibration run identifies k = {kt[0]}, tau = {kt[1]} s")
        for label, args in ((key, ()), (f"{key}, viscoelastic map", kt)):
            f = figures(runs[key], *args)
            print(f"{label:34s}" + "".join(
                f"{f[n][1] / ref[n][1]:8.2f}, {f[n][0] / ref[n][0]:4.2f}" for n in VALIDATION))

if __name__ == "__main__":
    main()
