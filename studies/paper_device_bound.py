"""What stands between the best configuration and half the paper configuration's errors on
the paper device (docs/guide/paper_device.md, "What is in reach").

The best configuration on the paper device (:data:`deasense.analysis.device.BEST_CONFIG`, with
the viscoelastic-aware map) and the same without that map are run on the device, and on the
device without its session drift, as if a drift tracker were perfect.  Each is calibrated on
its device's calibration run (the map's visco_k and visco_tau identified there too); the
reference of every ratio is the paper configuration on the whole paper device.  Shipped
seeds (calibration 1, validation 2-5), the cores master, as ``deasense reproduce`` runs them.

Then the re-fit against the mechanics, offline: the electrostatic force takes the map's slope
change, so at slow samples the relation between v^2 and the capacitance the calibration saw,
C_cal = (C_hat - beta) / alpha, is the one the calibration run traced (learned there per well,
a polynomial of C in v^2).  (alpha, beta) are fitted per run over all its slow samples by
nonlinear least squares, and the paper's cubic is applied to the corrected C.

Last, the bound of any tracker that learns the drift within the run: the drift is taken out
of C_hat by its true value (the device's drift parameters and the runs' session clocks),
offline, with the calibration run treated alike and the viscoelastic-aware map refitted;
either from the start (a perfect tracker), or only from the first arrival in the top well on
(exactly, at once: the earliest a tracker can see the top of the map), with the rest state at
the run's start anchoring an offset before that.

    python studies/paper_device_bound.py       # about 3 min on 2 cores
"""
from __future__ import annotations

import multiprocessing as mp

import numpy as np
from scipy.optimize import least_squares

from deasense.analysis import device
from deasense.analysis.accuracy import SETTLE_TIME, self_sensing_error
from deasense.analysis.calibration_fit import (calibration_map, fit_calibration, fit_map,
                                               static_capacitance)
from deasense.analysis.reproduce import validation_job
from deasense.core.plant.plant import DEAPlantCore, derived_constants
from deasense.cosim import project as projects
from deasense.cosim import ssp as sspfile
from deasense.cosim.experiments import VALIDATION
from deasense.cosim.system import run_system


def job(spec):
    key, params = spec
    r = validation_job(key, params, {}, {})
    return key, r["rows"], r["fit"]


#: slow samples: |dC_hat/dt| / C_hat below this [1/s] (5 ms average); the snap-throughs reach ~16
SLOW = 0.3
#: the wells: C_hat below BOTTOM or above TOP [F] (between them the membrane snaps through)
BOTTOM, TOP = 1.30e-10, 1.38e-10


def record(name):
    params = {**device.read_device(), **device.BEST_CONFIG}
    r = run_system(projects.current().ssp(name), parameters=params,
                   record=["plant.d", "estimator.C_hat", "amplifier.v_meas"])
    return name, (r.time, r["plant.d"], r["estimator.C_hat"], r["amplifier.v_meas"])


def slow(t, c):
    w = 100
    cs = np.convolve(c, np.ones(w) / w, mode="same")
    return (t >= t[0] + SETTLE_TIME) & (np.abs(np.gradient(cs, t) / cs) < SLOW)


def mechanics_refit(runs):
    t, d, c, v = runs["Calibration"]
    keep = t >= t[0] + SETTLE_TIME
    cmap = calibration_map(fit_calibration(c[keep], d[keep]))
    q = slow(t, c)
    wells = {}
    for name, sel in (("bottom", c < BOTTOM), ("top", c > TOP)):
        wells[name] = np.polyfit(c[q & sel] * 1e10, v[q & sel] ** 2 / 1e6, 4)

    def v2(cc):
        return np.where(cc < BOTTOM, np.polyval(wells["bottom"], cc * 1e10),
                        np.polyval(wells["top"], cc * 1e10))

    print("\nre-fit against the mechanics (offline, whole runs): mean / RMS / peak % of the stroke")
    for name in VALIDATION:
        t, d, c, v = runs[name]
        q = slow(t, c) & ((c < 0.99 * BOTTOM) | (c > 1.01 * TOP))
        sol = least_squares(lambda p: p[0] * v[q] ** 2 / 1e6 - v2((c[q] - p[1] * 1e-10) / p[0]),
                            [1.0, 0.0])
        alpha, beta = sol.x
        fig = []
        for dh in (cmap(c), cmap((c - beta * 1e-10) / alpha)):
            e, _, _ = self_sensing_error(t, d, dh, SETTLE_TIME)
            fig.append(f"{e.mean():5.2f} / {np.sqrt(np.mean(e ** 2)):.2f} / {np.max(np.abs(e)):.2f}")
        print(f"  {name:13s} alpha {alpha:.4f}, beta {beta * 100:+.2f} pF: {fig[0]}  ->  {fig[1]}")


def tracker_bound(runs, ref):
    dev = device.read_device()
    plant = {p.name: p.default for p in DEAPlantCore.PARAMETERS}
    plant.update({k.split(".", 1)[1]: v for k, v in dev.items() if k.startswith("plant.")})
    c0 = derived_constants(plant)["c0"]
    a, b, tau_d = plant["drift_c0"], plant["drift_cs"], plant["drift_tau"]
    source = projects.current().source

    def undrifted(name, t, c):
        start = 0.0 if name == "Calibration" else float(
            dict(sspfile.read_ssv(source(f"experiments/{name}.ssv")))["plant.session_start"])
        g = 1.0 - np.exp(-(start + t - t[0]) / tau_d)
        return (c + b * g * c0) / (1.0 + (a + b) * g)

    t, d, c, _ = runs["Calibration"]
    keep = t >= t[0] + SETTLE_TIME
    cal = undrifted("Calibration", t, c)
    fit, _ = fit_map(cal, d, keep, 0, True)
    dmap = calibration_map(fit)
    rest_cal = cal[(t >= t[0] + SETTLE_TIME) & (t < t[0] + 0.1)].mean()
    print("\nthe drift taken out by its true value (offline), best / paper configuration: peak, RMS")
    for label, perfect in (("from the start", True),
                           ("from the first arrival at the top, a rest offset before", False)):
        row = []
        for name in VALIDATION:
            t, d, c, _ = runs[name]
            x = undrifted(name, t, c)
            if not perfect:
                off = c[(t >= t[0] + SETTLE_TIME) & (t < t[0] + 0.1)].mean() - rest_cal
                x = np.where(t >= t[np.argmax(c > TOP)], x, c - off)
            e, _, _ = self_sensing_error(t, d, dmap(static_capacitance(
                x, fit["visco_k"], fit["visco_tau"], 50e-6)), SETTLE_TIME)
            row.append(f"{np.max(np.abs(e)) / abs(ref[name]['peak']):8.2f}, "
                       f"{np.sqrt(np.mean(e ** 2)) / ref[name]['rms']:4.2f}")
        print(f"  {label:58s}" + "".join(row))


def main():
    dev = device.read_device()
    nodrift = {k: v for k, v in dev.items() if not k.startswith("plant.drift")}
    best = device.BEST_CONFIG
    plain = {k: v for k, v in best.items() if k != "estimator.visco_tau"}
    specs = [("paper", dev), ("best", {**dev, **best}),
             ("best without the viscoelastic-aware map", {**dev, **plain}),
             ("no drift: best", {**nodrift, **best}),
             ("no drift: best without the viscoelastic-aware map", {**nodrift, **plain})]
    with mp.Pool(2) as pool:
        res = {k: (rows, fit) for k, rows, fit in pool.map(job, specs)}
    ref = res["paper"][0]
    print("best / paper configuration on the paper device, per run: peak, RMS")
    print(f"{'':52s}" + "".join(f"{n:>14s}" for n in VALIDATION))
    for key, (rows, fit) in res.items():
        if key == "paper":
            continue
        print(f"{key:52s}" + "".join(
            f"{abs(rows[n]['peak']) / abs(ref[n]['peak']):8.2f}, {rows[n]['rms'] / ref[n]['rms']:4.2f}"
            for n in VALIDATION))
        if "visco_k" in fit:
            print(f"{'':4s}identified on the calibration run: visco_k = {fit['visco_k']}, "
                  f"visco_tau = {fit['visco_tau']} s")
    with mp.Pool(2) as pool:
        runs = dict(pool.map(record, ["Calibration", *VALIDATION]))
    mechanics_refit(runs)
    tracker_bound(runs, ref)


if __name__ == "__main__":
    main()
