"""Which mechanisms can give the paper's Table IV shape?  The search behind the paper device.

The ideal device's calibration run and four validation runs are run once on the cores, with
and without measurement noise.  A candidate mechanism changes the capacitance by a small
relative amount dC/C = c * B(t), with B computed from the recorded stroke and voltage; the
estimator follows C within about a millisecond, so the estimate changes by the same factor.
The map is refitted on the changed calibration run and the error of each validation run is
computed again.  For small c the change of the error is linear in c, so a combination of
mechanisms is a weighted sum of per-mechanism error traces, and an optimiser can look for the
combination closest to the paper's Table IV (the targets of docs/guide/paper_device.md).

Two sets are searched:

* mechanisms within a run only (thinning, C following relaxing strain states of 50 ms, 0.3 s
  and 1 s, a rate-independent play of 20 or 40 um in the stroke that C sees);
* the same plus a drift of the map between the calibration run and the validation runs (its
  constant part and its strain part).

Measured 2026-12-20 (3.4 min), noise 0.2x the default: within a run only, the best
combination found keeps peak/RMS at 2.2-2.4 on every run, with peaks 1.6-1.9x the paper's;
with the drift, it meets the targets on three runs and reaches 0.65x of the sine's RMS
(peak/RMS 1.8-1.9).  The optimiser is local (Powell from 20 random starts).  The shipped
device (ssp/PaperDevice.ssv) keeps the drift and the 50 ms state only, tuned on the full
co-simulation, and meets the targets on all four runs.

    python studies/paper_device_search.py [--noise 0.2]
"""
from __future__ import annotations

import argparse
import multiprocessing as mp

import numpy as np
from scipy.optimize import minimize
from scipy.signal import lfilter

from deasense.analysis.calibration_fit import calibration_map, fit_calibration
from deasense.analysis.device import paper_criteria
from deasense.cosim import project as projects
from deasense.cosim.experiments import EXPERIMENTS, NOISE_FREE, VALIDATION
from deasense.cosim.system import run_system

RUNS = ("Calibration",) + VALIDATION
RECORD = ["plant.d", "estimator.C_hat", "plant.v_C"]
W = 5e-3          # the cone's width (C = C0 (1 + d^2 / W^2))
SCALE = 2e-3      # size of the probing change of C
PAPER = {n: EXPERIMENTS[n].paper_errors for n in VALIDATION}


def _run(job):
    name, quiet = job
    r = run_system(projects.current().ssp(name), parameters=dict(NOISE_FREE) if quiet else {},
                   record=RECORD)
    return (name, quiet), {"t": r.time, **{k.split(".")[1]: r[k] for k in RECORD}}


def _relax(t, x, tau):
    a = np.exp(-(t[1] - t[0]) / tau)
    return lfilter([1 - a], [1, -a], x, zi=[a * x[0]])[0]


def _play(d, r, lam=3e-6):
    """A smoothed play of half-width r [m] on the stroke (a rate-independent loop)."""
    h = np.empty_like(d)
    y, prev = 0.0, d[0]
    for i, di in enumerate(d.tolist()):
        dd, prev = di - prev, di
        if dd > 0:
            y = 1 - (1 - y) * np.exp(-dd / lam)
        elif dd < 0:
            y = -1 + (y + 1) * np.exp(dd / lam)
        h[i] = y
    return d - r * h


def bases(data):
    """name -> {run: dC/C per unit coefficient}."""
    out = {}
    for n in RUNS:
        r = data[(n, True)]
        t, d = r["t"], r["d"]
        e, u = (d / W) ** 2, (r["v_C"] / 2300.0) ** 2
        val = 0.0 if n == "Calibration" else 1.0
        b = {"thinning (v_C / 2.3 kV)^2": u,
             **{f"C following strain relaxing in {tau:g} s": (e - _relax(t, e, tau)) / (1 + e)
                for tau in (0.05, 0.3, 1.0)},
             **{f"play of {r_ * 1e6:.0f} um in the stroke C sees": ((_play(d, r_) / W) ** 2 - e) / (1 + e)
                for r_ in (20e-6, 40e-6)},
             "drift between calibration and run: constant": np.full_like(d, val),
             "drift between calibration and run: strain term": val * e / (1 + e)}
        for k, v in b.items():
            out.setdefault(k, {})[n] = v
    return out


def errors(data, k, deltas):
    """Error traces [% of the stroke] of the validation runs, map refitted on the changed
    calibration run; noise scaled by k."""
    def c_hat(n):
        q, z = data[(n, True)]["C_hat"], data[(n, False)]["C_hat"]
        return (q + k * (z - q)) * (1 + deltas.get(n, 0.0))
    cal = data[("Calibration", True)]
    keep = cal["t"] >= 0.05
    f = calibration_map(fit_calibration(c_hat("Calibration")[keep], cal["d"][keep]))
    out = {}
    for n in VALIDATION:
        r = data[(n, True)]
        kk = r["t"] >= 0.05
        d = r["d"][kk]
        out[n] = 100 * (f(c_hat(n))[kk] - d) / (d.max() - d.min())
    return out


def search(data, names, base, per_basis, seed=1, trials=20):
    B = {n: np.stack([per_basis[b][n][::5] for b in names]) for n in VALIDATION}
    E0 = {n: base[n][::5] for n in VALIDATION}

    def rows(c):
        out = {}
        for n in VALIDATION:
            e = E0[n] + c @ B[n]
            out[n] = {"mean": e.mean(), "rms": np.sqrt(np.mean(e * e)), "peak": np.abs(e).max()}
        return out

    def cost(c):
        s = 0.0
        for n, r in rows(c).items():
            pm, pr, pp = PAPER[n]
            s += (np.log(r["rms"] / pr) ** 2 + np.log(r["peak"] / pp) ** 2
                  + 10 * max(0.0, r["peak"] / r["rms"] - 1.9) ** 2 + 10 * max(0.0, abs(r["mean"]) - 0.6) ** 2)
        return s
    rng = np.random.default_rng(seed)
    best = None
    for _ in range(trials):
        x0 = rng.normal(0, 0.5, len(names)) * np.array([1.0 if "play" in b else 0.01 for b in names])
        res = minimize(cost, x0, method="Powell", options={"maxiter": 3000, "xtol": 1e-4, "ftol": 1e-6})
        if best is None or res.fun < best.fun:
            best = res
    return best.x, rows(best.x)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--noise", type=float, default=0.2, help="measurement noise, times the default")
    args = ap.parse_args(argv)
    with mp.Pool(2) as pool:
        data = dict(pool.map(_run, [(n, q) for n in RUNS for q in (True, False)]))
    per = bases(data)
    e0 = errors(data, 0.0, {})
    traces = {}
    for name, b in per.items():
        eb = errors(data, 0.0, {n: SCALE * v for n, v in b.items()})
        traces[name] = {n: (eb[n] - e0[n]) / SCALE for n in VALIDATION}
    base = errors(data, args.noise, {})
    within = [b for b in per if not b.startswith("drift")]
    for title, names in (("within a run only", within), ("with the drift between calibration and run", list(per))):
        c, rows = search(data, names, base, traces)
        verdict = paper_criteria(rows, PAPER)
        print(f"\n{title} (noise {args.noise:g}x the default):")
        for b, x in zip(names, c):
            print(f"  {b:50s} {x:+.4f}")
        for n in VALIDATION:
            r, v = rows[n], verdict[n]
            print(f"  {n:13s} {r['mean']:5.2f} / {r['rms']:4.2f} / {r['peak']:4.2f}  RMS {v['rms_ratio']:.2f}x "
                  f"peak {v['peak_ratio']:.2f}x peak/RMS {v['peak_over_rms']:.2f}  "
                  f"{'meets' if v['ok'] else 'misses'} the targets")


if __name__ == "__main__":
    main()
