#!/usr/bin/env python3
"""Offline prototypes of the best configuration study's estimator options that were measured
and not shipped: they run on recorded measurement signals (numpy), not inside the FMUs.

The validation runs are open loop (the estimator feeds nothing back), so the measured
``amplifier.v_meas`` / ``amplifier.i_meas`` of one cores run can be given to any estimator
offline.  Each prototype maps (v, i) to C_hat; the calibration map of the option is fitted
on the calibration run's C_hat and applied to the validation runs, as for the shipped ones.

    python studies/best_prototypes.py      # prints the docs/BEST.md prototype lines
    python studies/best_prototypes.py --adaptive   # the Kalman rate schedules
    python studies/best_prototypes.py --second-step   # the second step's tuning rows
    python studies/best_prototypes.py --bounds     # what bounds the peaks now

Prototypes: a longer comb (P sensing periods), delay compensation by the least-squares line
through the last N comb outputs evaluated ahead of the comb's group delay, and the windowed
lock-in (DFT-bin) admittance estimator on differenced signals (an efficient single-window
estimator, the reference for the noise the paper's chain leaves).
"""
from __future__ import annotations

import numpy as np

from deasense.analysis.accuracy import self_sensing_error
from deasense.analysis.calibration_fit import calibration_map, fit_calibration, fit_physics_map
from deasense.core.estimator import SelfSensingEstimatorCore
from deasense.cosim import project as projects
from deasense.cosim.experiments import NOISE_FREE

TS, FE = 50e-6, 1000.0
RUNS = ("Sine0p5Hz", "Sweep0to2Hz", "Sweep0to10Hz", "SquareWave")


def record(name, quiet=False):
    """v_meas, i_meas and the stroke of one run (cores master), with or without noise."""
    from deasense.cosim.system import run_system
    p = dict(NOISE_FREE) if quiet else {}
    r = run_system(projects.current().ssp(name), parameters=p,
                   record=["amplifier.v_meas", "amplifier.i_meas", "plant.d", "plant.C"])
    return {"t": r.time, "v": r["amplifier.v_meas"], "i": r["amplifier.i_meas"], "d": r["plant.d"],
            "C": r["plant.C"]}


def paper_chain(D, **kw):
    """C_hat of the estimator core (Table I unless overridden) on recorded signals, aligned as in
    the co-simulation (the output after sample k is row k + 1)."""
    e = SelfSensingEstimatorCore(**kw)
    c0 = e.C_hat
    r = e.process(D["v"][:-1], D["i"][:-1], t0=float(D["t"][0]), outputs=("C_hat",))["C_hat"]
    return np.concatenate([[c0], r])


def fir(x, w):
    """Causal FIR of x with weights w (newest first); the first len(w) samples pass through."""
    y = np.convolve(x, w)[:x.size]
    y[:len(w)] = x[:len(w)]
    return y


def line_ahead_weights(N, lead):
    """FIR weights (newest first) of the LS line through the last N samples, `lead` samples ahead."""
    j = np.arange(N)
    X = np.vstack([np.ones(N), -j]).T
    return np.array([1.0, lead]) @ np.linalg.solve(X.T @ X, X.T)


def lockin(D, N=40):
    """Hann-windowed DFT bin at f_e of the differenced v and i over the last N samples:
    Z = V/I, C = -1 / (omega Im Z)."""
    v, i = D["v"].astype(float), D["i"].astype(float)
    k = np.arange(v.size)
    z = np.exp(-2j * np.pi * FE * TS * k)
    w = 0.5 - 0.5 * np.cos(2 * np.pi * (np.arange(N) + 0.5) / N)
    a = np.convolve(np.diff(v, prepend=v[0]) * z, w[::-1])[:v.size]
    b = np.convolve(np.diff(i, prepend=i[0]) * z, w[::-1])[:v.size]
    with np.errstate(divide="ignore", invalid="ignore"):
        C = -1.0 / (2 * np.pi * FE * np.imag(a / b))
    C[:N + 1] = C[N + 1]
    return np.concatenate([[C[0]], C[:-1]])


def figures(D, d_hat, settle=0.05):
    """RMS and peak of d_hat - d in % of the stroke range after the settling time."""
    e, _, _ = self_sensing_error(D["t"], D["d"], d_hat, settle)
    return float(np.sqrt(np.mean(e ** 2))), float(np.abs(e).max())


OPTIONS = {
    "paper chain, cubic": (lambda D: paper_chain(D), 0),
    "paper chain, physics map": (lambda D: paper_chain(D), 1),
    "comb over 2 periods (40 taps), physics map": (lambda D: fir(paper_chain(D, post_filter=0), np.ones(40) / 40), 1),
    "comb over 3 periods (60 taps), physics map": (lambda D: fir(paper_chain(D, post_filter=0), np.ones(60) / 60), 1),
    "comb + line through 40 outputs 6 samples ahead, physics map": (lambda D: fir(paper_chain(D), line_ahead_weights(40, 6)), 1),
    "comb + line through 80 outputs 9.5 samples ahead, physics map": (lambda D: fir(paper_chain(D), line_ahead_weights(80, 9.5)), 1),
    "lock-in, Hann 40 samples, differenced, physics map": (lambda D: lockin(D, 40), 1),
}


def scheduled_kalman(y, rates, lead=0.8e-3, P0=1e6, acc=None):
    """Post filter 3's constant-velocity Kalman filter on y (measurement variance 1) with a
    per-sample rate (q_k = rates_k^3); ``acc``: a known acceleration of C per sample, fed as
    the model's input (the oracle motion prior of ``--bounds``).  Returns (output
    c + lead c_dot, c_dot)."""
    out, vel = np.empty(y.size), np.empty(y.size)
    xc, xv, P11, P12, P22 = float(y[0]), 0.0, P0, 0.0, P0
    t2, t3 = TS * TS / 2.0, TS ** 3 / 3.0
    acc = np.zeros(y.size) if acc is None else acc
    for k in range(y.size):
        q = float(rates[k]) ** 3
        xc += TS * xv + t2 * acc[k]
        xv += TS * acc[k]
        P11 += TS * (2.0 * P12 + TS * P22) + q * t3
        P12 += TS * P22 + q * t2
        P22 += q * TS
        s = 1.0 / (P11 + 1.0)
        k1, k2 = P11 * s, P12 * s
        e = y[k] - xc
        xc += k1 * e
        xv += k2 * e
        P22 -= k2 * P12
        P12 -= k1 * P12
        P11 -= k1 * P11
        out[k], vel[k] = xc + lead * xv, xv
    return out, vel


def _held(m, n):
    """m stays true for n samples after each sample where it was true (causal)."""
    last = np.maximum.accumulate(np.where(m, np.arange(m.size), -10 ** 9))
    return np.arange(m.size) - last <= n


def _best_comb(D):
    from best_configuration import CHARGE_FIRST
    kw = {k.split(".", 1)[1]: v for k, v in CHARGE_FIRST.items()
          if k.split(".", 1)[1] not in ("kf_rest_rate", "kf_motion", "kf_motion_tau")}
    return paper_chain(D, **dict(kw, post_filter=1))


def soft_schedule(D, v0=3.0, rest=40.0, tau=5e-3, fast=241.0):
    """The shipped kf_rest_rate: the rate rises linearly from rest to fast with the fixed-rate
    twin's |dC/dt| / C averaged over tau (reaches fast at v0)."""
    from scipy.signal import lfilter
    y = _best_comb(D)
    _, vel = scheduled_kalman(y, np.full(y.size, fast))
    a = TS / tau
    m = lfilter([a], [1.0, a - 1.0], np.abs(vel / y))
    return scheduled_kalman(y, rest + (fast - rest) * np.minimum(1.0, m / v0))[0]


def hard_schedule(D, thr=3.0, rest=60.0, hold=10e-3, fast=241.0):
    """Tried, not kept: fast while the twin's |dC/dt| / C exceeded thr within the hold time."""
    y = _best_comb(D)
    _, vel = scheduled_kalman(y, np.full(y.size, fast))
    return scheduled_kalman(y, np.where(_held(np.abs(vel / y) > thr, int(hold / TS)), fast, rest))[0]


def voltage_schedule(D, thr=2000.0, rest=60.0, hold=20e-3, fast=241.0):
    """Tried, not kept: fast while the actuation voltage (v averaged over one sensing period)
    changed faster than thr [V/s] (averaged over 1 ms) within the hold time."""
    y = _best_comb(D)
    M = int(round(1.0 / (TS * FE)))
    v = np.convolve(D["v"], np.ones(M) / M)[:y.size]
    v = np.concatenate([[v[0]], v[:-1]])
    rate = np.convolve(np.abs(np.diff(v, prepend=v[0])) / TS, np.ones(M) / M)[:y.size]
    return scheduled_kalman(y, np.where(_held(rate > thr, int(hold / TS)), fast, rest))[0]


#: ``--adaptive``: the rate schedules of docs/BEST.md's "The adaptive Kalman rate"
ADAPTIVE = {
    "fixed rate 241 1/s (post_filter 3 before kf_rest_rate)": (lambda D: scheduled_kalman(_best_comb(D), np.full(D["v"].size, 241.0))[0], 1),
    "soft schedule (kf_rest_rate 40, kf_motion 3, kf_motion_tau 5 ms)": (soft_schedule, 1),
    "hard switch, 3 1/s, rest 60 1/s, hold 10 ms": (lambda D: hard_schedule(D, hold=10e-3), 1),
    "hard switch, 3 1/s, rest 60 1/s, hold 20 ms": (lambda D: hard_schedule(D, hold=20e-3), 1),
    "actuation-voltage rate 2000 V/s, rest 60 1/s, hold 20 ms": (voltage_schedule, 1),
}


def _config_kw(config):
    return {k.split(".", 1)[1]: v for k, v in config.items() if k != "estimator.calib_map"}


def _calibrated(pipe, cal):
    """The physics map of ``pipe``'s C_hat fitted on the calibration run ``cal``."""
    c = pipe(cal)
    k = cal["t"] >= cal["t"][0] + 0.05
    return calibration_map(fit_physics_map(c[k], cal["d"][k]))


def second_step(data=None):
    """``--second-step``: the tuning rows of docs/BEST.md's "The second step" that are shipped
    estimator parameters, with the shipped core on recorded signals: each point with its own
    physics map fitted on the calibration run; calibration run | Sweep0to10Hz, with the
    measurement noise and without (shipped seeds)."""
    from best_configuration import CHARGE_FIRST
    from best_configuration import CHAIN_CONFIG as CONFIG   # the chain the tuning was of
    data = data or {(n, q): record(n, q) for n in ("Calibration", "Sweep0to10Hz")
                    for q in (False, True)}
    lag = {"estimator.cf_comb_lag": 0.8e-3}
    floor = {"estimator.kf_rest_rate": 5.0, "estimator.kf_motion_floor": 0.8}
    rows = {"the charge fusion as it first landed": CHARGE_FIRST}
    for r in (20.0, 10.0, 5.0):
        rows[f"kf_rest_rate {r:g}, no floor"] = {**CHARGE_FIRST, "estimator.kf_rest_rate": r}
    for ms in (0.5, 0.65, 0.8, 0.95):
        rows[f"b against the comb {ms} ms earlier"] = {**CHARGE_FIRST, "estimator.cf_comb_lag": ms * 1e-3}
    rows["comb 0.8 ms, cf_anchor_noise 3e-13"] = {**CHARGE_FIRST, **lag, "estimator.cf_anchor_noise": 3e-13}
    for v0 in (3.0, 5.0):
        for u0 in (400.0, 600.0, 900.0):
            rows[f"+ floor 0.8, rest 5, kf_motion {v0:g}, cf_u0 {u0:g}"] = {
                **CHARGE_FIRST, **lag, **floor, "estimator.cf_anchor_noise": 3e-13,
                "estimator.kf_motion": v0, "estimator.cf_u0": u0}
    for noise in (2e-13, 4.5e-13, 6e-13, 8e-13):
        rows[f"floor 0.8, rest 5, kf_motion 5, cf_anchor_noise {noise:g}, cf_motion 1 ms"] = {
            **CONFIG, "estimator.cf_anchor_noise": noise, "estimator.cf_motion": 1e-3}
    for ms in (0.3, 0.5):
        rows[f"best, cf_motion {ms} ms"] = {**CONFIG, "estimator.cf_motion": ms * 1e-3}
    for noise in (3e-13, 6e-13):
        rows[f"best, cf_anchor_noise {noise:g}"] = {**CONFIG, "estimator.cf_anchor_noise": noise}
    rows["best (cf_motion 0)"] = CONFIG
    rows["best, rest 10"] = {**CONFIG, "estimator.kf_rest_rate": 10.0}
    for label, config in rows.items():
        pipe = lambda D, kw=_config_kw(config): paper_chain(D, **kw)
        cells = []
        for q in (False, True):
            f = _calibrated(pipe, data[("Calibration", q)])
            cells.append(" | ".join("%.3f/%.3f" % figures(data[(n, q)], f(pipe(data[(n, q)])))
                                    for n in ("Calibration", "Sweep0to10Hz")))
        print(f"| {label} | {cells[0]} | {cells[1]} |", flush=True)


def bounds(data=None):
    """``--bounds``: the measurements behind docs/BEST.md's "What bounds it now", with the best
    configuration's shipped core on recorded signals (shipped seeds):

    1. the motion indicator at rest (calibration run, actuation 300-500 V): the fixed-rate
       twin's |dC/dt| / C averaged over kf_motion_tau, with and without measurement noise;
    2. the runs replayed with one channel's noise removed (that channel from the noise-free
       run, whose plant trajectory is the same: the noise is the measurement's only);
    3. the oracle motion prior: the post filter's Kalman filter on the comb output with the
       true C's acceleration (0.8 ms late like the comb, averaged over one period) as a known
       input, exact, low-passed over 5 ms, 20 % too small (anchor alone, no charge fusion);
    4. the noise (noisy minus noise-free output, in % of the true C) of the comb, the anchor
       (the post filter's output) and the fused estimate by actuation voltage in the
       calibration run: its std, the comb's autocorrelation at one and five sensing periods,
       and the std of its 25 ms moving average against white noise's."""
    from scipy.signal import lfilter
    from deasense.analysis.best import CHAIN_CONFIG as CONFIG   # the chain, no observer
    names = ("Calibration", "Sweep0to2Hz", "Sweep0to10Hz")
    data = data or {(n, q): record(n, q) for n in names for q in (False, True)}
    kw = _config_kw(CONFIG)
    comb_kw = dict(kw, post_filter=1, kf_rest_rate=0.0, kf_motion_floor=0.0, charge_fusion=0,
                   cf_comb_lag=0.0)
    M = int(round(1.0 / (TS * FE)))
    print("1. motion indicator at rest (calibration run, 300-500 V), 10 / 50 / 90 %:")
    for q in (False, True):
        D = data[("Calibration", q)]
        y = paper_chain(D, **comb_kw)
        _, vel = scheduled_kalman(y, np.full(y.size, kw["kf_rate"]))
        a = TS / kw["kf_motion_tau"]
        m = lfilter([a], [1.0, a - 1.0], np.abs(vel / y))
        vb = np.convolve(D["v"], np.ones(10 * M) / (10 * M), "same")
        rest = (vb >= 300.0) & (vb < 500.0) & (D["t"] >= 0.1)
        print("   %-9s %s 1/s" % ("noise-free" if q else "noisy",
                                 " / ".join("%.2f" % x for x in np.percentile(m[rest], [10, 50, 90]))))
    best = lambda D: paper_chain(D, **kw)

    def peaks(get):
        runs = {n: get(n) for n in names}
        f = _calibrated(best, runs["Calibration"])
        return " / ".join("%.2f" % figures(runs[n], f(best(runs[n])))[1] for n in names)

    print("2. peaks, calibration / Sweep0to2Hz / Sweep0to10Hz [%]:")
    for label, ch in (("both noises", None), ("no voltage noise", "v"), ("no current noise", "i")):
        get = lambda n, ch=ch: dict(data[(n, False)], **({ch: data[(n, True)][ch]} if ch else {}))
        print(f"   {label:<17} {peaks(get)}")
    print("3. oracle motion prior, anchor alone, RMS/peak calibration / Sweep0to2Hz / Sweep0to10Hz [%]:")
    for label, mod, rate in (("exact, rate 5", lambda x: x, 5.0),
                             ("low-passed 5 ms, rate 10", lambda x: np.convolve(x, np.ones(100) / 100, "same"), 10.0),
                             ("x 0.8, rate 10", lambda x: 0.8 * x, 10.0),
                             ("x 0.8, rate 40", lambda x: 0.8 * x, 40.0)):
        def pipe(D, mod=mod, rate=rate):
            lagged = np.concatenate([np.full(16, D["C"][0]), D["C"][:-16]])
            acc = np.convolve(np.gradient(np.gradient(lagged, TS), TS), np.ones(M) / M, "same")
            y = paper_chain(D, **comb_kw)
            return scheduled_kalman(y, np.full(y.size, rate), lead=kw["kf_lead"], acc=mod(acc))[0]
        runs = {n: data[(n, False)] for n in names}
        f = _calibrated(pipe, runs["Calibration"])
        print(f"   {label:<26} " + " ".join("%.3f/%.2f" % figures(runs[n], f(pipe(runs[n]))) for n in names))
    print("4. noise in % of C by actuation voltage (calibration run): comb / anchor / fused std;"
          " comb autocorrelation at 1 / 5 periods; comb 25 ms average std (white noise's)")
    noisy, quiet = data[("Calibration", False)], data[("Calibration", True)]
    true = np.concatenate([[noisy["C"][0]], noisy["C"][:-1]])   # output k + 1 is after sample k
    anchor_kw = dict(kw, charge_fusion=0, cf_comb_lag=0.0)
    noise = {lab: 100.0 * (paper_chain(noisy, **o) - paper_chain(quiet, **o)) / true
             for lab, o in (("comb", comb_kw), ("anchor", anchor_kw), ("fused", kw))}
    vb = np.convolve(noisy["v"], np.ones(10 * M) / (10 * M), "same")
    for lo, hi in ((300, 500), (500, 1000), (1000, 1800), (1800, 2500)):
        band = (vb >= lo) & (vb < hi) & (noisy["t"] >= 0.1)
        z = noise["comb"][band] - noise["comb"][band].mean()
        ac = [np.mean(z[:-L] * z[L:]) / np.var(z) for L in (M, 5 * M)]
        avg = np.convolve(noise["comb"], np.ones(25 * M) / (25 * M), "same")[band]
        print("   %4d-%4d V: %s; %.2f / %.2f; %.3f (%.3f)" % (
            lo, hi, " / ".join("%.3f" % noise[k][band].std() for k in ("comb", "anchor", "fused")),
            ac[0], ac[1], avg.std(), z.std() / np.sqrt(25)))


def main(options=None):
    """Print the prototype rows of docs/BEST.md (``--adaptive``: the rate schedules;
    ``--second-step``, ``--bounds``: the measurements of the second step)."""
    import sys
    if options is None and "--second-step" in sys.argv[1:]:
        return second_step()
    if options is None and "--bounds" in sys.argv[1:]:
        return bounds()
    if options is None:
        options = ADAPTIVE if "--adaptive" in sys.argv[1:] else OPTIONS
    data = {(n, q): record(n, q) for n in ("Calibration",) + RUNS for q in (False, True)}
    for label, (pipe, cmap) in options.items():
        cells = []
        for q in (False, True):
            cal = data[("Calibration", q)]
            c = pipe(cal)
            k = cal["t"] >= cal["t"][0] + 0.05
            fit = fit_physics_map(c[k], cal["d"][k]) if cmap else fit_calibration(c[k], cal["d"][k])
            f = calibration_map(fit)
            cells.append(" ".join("%.2f/%.2f" % figures(data[(n, q)], f(pipe(data[(n, q)]))) for n in RUNS))
        print(f"| {label} | {cells[0]} | {cells[1]} |", flush=True)


if __name__ == "__main__":
    main()
