"""What stands between the best configuration and half the paper configuration's errors on
the paper device (docs/guide/paper_device.md, "What is in reach" and "The drift tracker").

The best configuration on the paper device (:data:`deasense.analysis.device.BEST_CONFIG`, with
the viscoelastic-aware map and the drift tracker), the same without the tracker, and without
the tracker and the map are run on the device, and the last two on the device without its
session drift, as if a drift tracker were perfect.  Each is calibrated on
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
    # C_hat and v do not depend on the drift tracker, which changes d_hat only
    params = {**device.read_device(), **device.BEST_CONFIG, "estimator.drift_track": 0}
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


def device_drift():
    """The paper device's flat-state capacitance and its session drift: (c0, drift_c0,
    drift_cs, drift_tau)."""
    dev = device.read_device()
    plant = {p.name: p.default for p in DEAPlantCore.PARAMETERS}
    plant.update({k.split(".", 1)[1]: v for k, v in dev.items() if k.startswith("plant.")})
    return (derived_constants(plant)["c0"], plant["drift_c0"], plant["drift_cs"],
            plant["drift_tau"])


def tracker_bound(runs, ref):
    c0, a, b, tau_d = device_drift()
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


#: the bottom well's samples used by the second anchor: u = LP(v^2) at most U_MAX [V^2], the
#: static capacitance below BOTTOM, |dC_s/dt| / C0 below ANCHOR_SLOW [1/s] (5 ms average)
U_MAX, ANCHOR_SLOW = 1.6e3 ** 2, 0.5
#: u: v^2 low-passed by 2 ms (the sensing sine's 2 kHz ripple of v^2) and then by TAU_U [s],
#: the stroke's lag behind the force (the calibration run traverses the well at up to 3.5 kV/s)
TAU_US = (0.005, 0.01, 0.02)


def bottom_well_anchor(runs, ref):
    from scipy.signal import lfilter
    T_s = 50e-6
    c0, a, b, tau_d = device_drift()
    source = projects.current().source

    def lowpass(x, tau):
        z = np.exp(-T_s / tau)
        return lfilter([1.0 - z], [1.0, -z], x, zi=[z * x[0]])[0]

    t, d, c, v = runs["Calibration"]
    keep = t >= t[0] + SETTLE_TIME
    fit, _ = fit_map(c, d, keep, 0, True, T_s)
    dmap = calibration_map(fit)

    def signals(t, c, v, tau_u):
        cs = static_capacitance(c, fit["visco_k"], fit["visco_tau"], T_s)
        u = lowpass(lowpass(v ** 2, 0.002), tau_u)
        rate = np.abs(np.gradient(lowpass(cs / c0, 0.005), t))
        well = ((t >= t[0] + SETTLE_TIME) & (cs < BOTTOM) & (u < U_MAX) & (rate < ANCHOR_SLOW))
        return cs / c0, u / 1e6, well

    def truth(name, t_at):
        start = float(dict(sspfile.read_ssv(source(f"experiments/{name}.ssv")))["plant.session_start"])
        g = 1.0 - np.exp(-(start + t_at) / tau_d)
        return (a + b) * g, -b * g

    print("\nthe bottom well's second anchor (offline), per band of u before the run's first top: "
          "C_s / C0 - s_cal(u) observed,\npredicted with the true drift, and without the "
          "mechanics' term; the stroke's offset from the calibration's at the same u, observed\n"
          "and predicted (u = LP(v^2), LP 10 ms)")
    s_cal, u_c, w_c = signals(t, c, v, 0.01)
    p_c = np.polyfit(u_c[w_c], s_cal[w_c], 4)
    p_d = np.polyfit(u_c[w_c], d[w_c], 4)
    for name in ("Sine0p5Hz", "SquareWave"):
        tr, dr, cr, vr = runs[name]
        s_r, u_r, w_r = signals(tr, cr, vr, 0.01)
        j = np.argmax((cr > TOP) & (tr > tr[0] + SETTLE_TIME))
        w_r &= tr < tr[j]
        gam, o = truth(name, tr[j] - tr[0])
        print(f"  {name}\n  {'u [MV^2]':>9s} {'observed':>10s} {'predicted':>10s} {'no mech.':>10s}"
              f" {'stroke [um]':>12s} {'predicted':>10s}")
        for lo in np.arange(0.1, 2.5, 0.4):
            sel = w_r & (u_r >= lo) & (u_r < lo + 0.4)
            if not sel.any():
                continue
            uu = u_r[sel]
            sc = np.polyval(p_c, uu)
            full = np.mean(gam * (sc + uu * np.polyval(np.polyder(p_c), uu)) + o)
            dd = np.mean(dr[sel] - np.polyval(p_d, uu)) * 1e6
            dd_pred = np.mean(gam * uu * np.polyval(np.polyder(p_d), uu)) * 1e6
            print(f"  {lo + 0.2:9.1f} {np.mean(s_r[sel] - sc):+10.5f} {full:+10.5f} "
                  f"{np.mean(gam * sc + o):+10.5f} {dd:+12.1f} {dd_pred:+10.1f}")

    print("\n(gamma, o) fitted on each run's bottom well before its first top (true values in "
          "brackets) and best / paper configuration with the corrected C_s: peak, RMS")
    for tau_u in TAU_US:
        s_cal, u_c, w_c = signals(t, c, v, tau_u)
        p_c = np.polyfit(u_c[w_c], s_cal[w_c], 4)
        row = []
        for name in VALIDATION:
            tr, dr, cr, vr = runs[name]
            s_r, u_r, w_r = signals(tr, cr, vr, tau_u)
            j = np.argmax((cr > TOP) & (tr > tr[0] + SETTLE_TIME))
            w_r &= tr < tr[j]
            uu = u_r[w_r]
            sc = np.polyval(p_c, uu)
            phi = sc + uu * np.polyval(np.polyder(p_c), uu)
            (g_fit, o_fit), *_ = np.linalg.lstsq(np.c_[phi, np.ones_like(phi)], s_r[w_r] - sc,
                                                 rcond=None)
            g_true, o_true = truth(name, tr[j] - tr[0])
            e, _, _ = self_sensing_error(tr, dr, dmap((s_r - o_fit) / (1.0 + g_fit) * c0),
                                         SETTLE_TIME)
            row.append(f"{name}: gamma {g_fit:+.4f} ({g_true:+.4f}), o {o_fit:+.4f} ({o_true:+.4f}): "
                       f"{np.max(np.abs(e)) / abs(ref[name]['peak']):.2f}, "
                       f"{np.sqrt(np.mean(e ** 2)) / ref[name]['rms']:.2f}")
        print(f"  LP {tau_u * 1e3:.0f} ms:\n    " + "\n    ".join(row))


def main():
    dev = device.read_device()
    nodrift = {k: v for k, v in dev.items() if not k.startswith("plant.drift")}
    tracked = device.BEST_CONFIG
    best = {k: v for k, v in tracked.items() if k != "estimator.drift_track"}
    plain = {k: v for k, v in best.items() if k != "estimator.visco_tau"}
    specs = [("paper", dev), ("best", {**dev, **tracked}),
             ("best without the drift tracker", {**dev, **best}),
             ("best without the tracker and the viscoelastic-aware map", {**dev, **plain}),
             ("no drift: best without the tracker", {**nodrift, **best}),
             ("no drift: best without the tracker and the map", {**nodrift, **plain})]
    with mp.Pool(2) as pool:
        res = {k: (rows, fit) for k, rows, fit in pool.map(job, specs)}
    ref = res["paper"][0]
    print("best / paper configuration on the paper device, per run: peak, RMS")
    print(f"{'':56s}" + "".join(f"{n:>14s}" for n in VALIDATION))
    for key, (rows, fit) in res.items():
        if key == "paper":
            continue
        print(f"{key:56s}" + "".join(
            f"{abs(rows[n]['peak']) / abs(ref[n]['peak']):8.2f}, {rows[n]['rms'] / ref[n]['rms']:4.2f}"
            for n in VALIDATION))
        if "visco_k" in fit:
            print(f"{'':4s}identified on the calibration run: visco_k = {fit['visco_k']}, "
                  f"visco_tau = {fit['visco_tau']} s")
    with mp.Pool(2) as pool:
        runs = dict(pool.map(record, ["Calibration", *VALIDATION]))
    mechanics_refit(runs)
    tracker_bound(runs, ref)
    bottom_well_anchor(runs, ref)


if __name__ == "__main__":
    main()
