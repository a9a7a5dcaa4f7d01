"""The paper's Sec. IV regenerated from the co-simulation: ``deasense reproduce --out DIR``.

Everything runs on the in-process cores (:func:`deasense.cosim.system.run_system`,
bit-identical to the FMUs) from the packed SSPs ``ssp/SensingBench.ssp``,
``ssp/Calibration.ssp`` and the four validation SSPs; the independent runs go through
:func:`run_jobs` (Dask worker processes through :func:`deasense.cosim.parallel.imap`).  Output: ``DIR/report.md``, ``DIR/report.json`` (every number) and the PNG
figures beside them.

* Sensing bench (Sec. IV.A): 3 stage frequencies x 5 sensing frequencies; the estimator
  models 1-5 run offline on the samples the system's estimator saw
  (:mod:`deasense.analysis.bench`).  Tables II / III from ``p_meas``; Fig. 9, 10, 15, 16.
* Self-sensing (Sec. IV.B): calibration run, fit, the four validation runs with that fit
  (Table IV; Fig. 11-14, 3), and the same for each non-ideality of the plant / measurement
  (parameters default off) with its effect on Table IV.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from ..files import atomic_write
from . import bench
from . import device as devices
from .accuracy import SETTLE_TIME, error_figures
from .best import CHAIN_CONFIG
from .best import calibration_run_parameters, fit_calibration_run
from ..cosim import project as projects
from ..cosim.experiments import BENCH_MECHANICAL, BENCH_SENSING, EXPERIMENTS, NOISE_FREE, VALIDATION

STROKE_BINS = np.linspace(0.25e-3, 4.75e-3, 19)   # inside the stage's 0-5 mm
DECIMATE = 10

#: Non-idealities of the real device: name -> (title, parameters during the
#: calibration and the validation runs, parameters of the validation runs only).
NONIDEAL = {
    "thinning": ("voltage-dependent thinning, C x (1 + 2e-9 v_C^2) (+1.1 % at 2.3 kV)",
                 {"plant.c_voltage": 2e-9}, {}),
    "visco_C": ("C following the viscoelastic state, C0 (s + 0.05 (e - e_v))",
                {"plant.c_visco": 0.05}, {}),
    "drift": ("permittivity 1 % lower in the validation runs than in the calibration run",
              {}, {"plant.eps_shift": -0.01}),
    "phase_lag": ("current channel lagging by 5 us (1.8 deg at 1 kHz)",
                  {"amplifier.i_lag_tau": 5e-6}, {}),
}


#: The best configuration of each single non-ideality's device: options on top of the ideal
#: device's best self-sensing chain (:data:`deasense.analysis.best.CHAIN_CONFIG`, the best
#: configuration without the stroke observer), each calibrated on that
#: device's calibration run.  The physics map of the cone does not fit a thinning or drifting
#: C (the cubic does); a C that relaxes with the film is read through the viscoelastic-aware
#: map (``visco_tau`` > 0 turns it on; the calibration identifies visco_k and visco_tau); a
#: lagging current channel is matched by the same low-pass on the voltage (``v_match_tau``,
#: the current sensor's 5 us time constant).  With those two the ideal device's best
#: configuration holds on their devices otherwise unchanged.  A permittivity that drifts
#: between the calibration and the run is re-anchored by the drift tracker (``drift_track``,
#: which reads the viscoelastic-aware map's static capacitance and the cubic).
NONIDEAL_BEST = {
    "thinning": {"estimator.calib_map": 0},
    "visco_C": {"estimator.visco_tau": 0.05},
    "drift": {"estimator.calib_map": 0, "estimator.visco_tau": 0.05, "estimator.drift_track": 1},
    "phase_lag": {"estimator.v_match_tau": 5e-6},
}


def _quiet_nan(fn):
    """Short (quick) runs leave stroke bins empty: NaN, without numpy's warnings."""
    import functools
    import warnings

    @functools.wraps(fn)
    def wrap(*a, **k):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return fn(*a, **k)
    return wrap


def _apply(fn, job):
    return fn(*job)


def run_jobs(fn, jobs, workers=None):
    """``[fn(*job) for job in jobs]`` on the project's Dask worker processes (order kept;
    :func:`deasense.cosim.parallel.imap`, one run per one-thread worker process)."""
    import functools
    from ..cosim.parallel import imap
    return list(imap(functools.partial(_apply, fn), jobs, workers))


# ------------------------------------------------------------------------------ worker jobs

def _dec(x):
    return np.asarray(x)[::DECIMATE]


def bench_job(fm, fe, periods, stop_time, noise=True):
    """One bench run, reduced to what the report needs (picklable, small)."""
    pars = {} if noise else dict(NOISE_FREE)
    t0 = time.perf_counter()
    r = bench.run_bench(fm, fe, periods=periods, stop_time=stop_time, parameters=pars)
    keep = r["keep"]
    d = r["d"][keep]
    rising = np.gradient(d) >= 0
    out = {"f_m": fm, "f_e": fe, "wall": time.perf_counter() - t0, "cells": bench.table_cells(r),
           "comb_dB": bench.comb_attenuation(r), "t": _dec(r["time"][keep]), "d": _dec(d),
           "C": _dec(r["C"][keep]), "Rs": _dec(r["Rs"][keep]), "Rl": _dec(r["Rl"][keep]),
           "models": {}, "curves": {}}
    for m, sig in r["models"].items():
        out["models"][m] = {k: _dec(v[keep]) for k, v in sig.items()}
        _curves(out, m, sig, d, rising, keep, r)
    out["true_curves"] = {k: bench.curve_by_stroke(d, r[k][keep], STROKE_BINS) for k in ("C", "Rs", "Rl")}
    _fig16(out, r, keep, fm, noise)
    return out


@_quiet_nan
def _curves(out, m, sig, d, rising, keep, r):
    """Stroke-binned curves and error figures of one model's estimates (in place)."""
    cur = {}
    for k in ("C_hat", "Rs_hat", "Rl_hat"):
        y = sig[k][keep]
        cur[k] = bench.curve_by_stroke(d, y, STROKE_BINS)
        cur[k + "_up"] = bench.curve_by_stroke(d[rising], y[rising], STROKE_BINS)
        cur[k + "_down"] = bench.curve_by_stroke(d[~rising], y[~rising], STROKE_BINS)
    out["curves"][m] = cur
    rs = r["Rs"][keep]
    rel = sig["Rs_hat"][keep] / rs - 1
    out.setdefault("rs_err", {})[m] = float(np.sqrt(np.mean(rel ** 2)))
    out.setdefault("rs_bias", {})[m] = float(np.mean(rel))
    # scatter: RMS of Rs_hat about a 10 ms running mean (the estimate's noise, not its bias)
    if m in (1, 2, 5):
        k = 200
        sm = np.convolve(sig["Rs_hat"][keep], np.ones(k) / k, mode="same")
        out.setdefault("rs_scatter", {})[m] = float(np.sqrt(np.mean(((sig["Rs_hat"][keep] - sm) / rs)[k:-k] ** 2)))
    out.setdefault("rl_err", {})[m] = float(np.median(np.abs(sig["Rl_hat"][keep] / r["Rl"][keep] - 1)))
    out.setdefault("c_err", {})[m] = float(np.mean(sig["C_hat"][keep] / r["C"][keep] - 1))


def _fig16(out, r, keep, fm, noise):
    if fm == 1.0:
        # Fig. 16: 10 ms of C_raw / C_hat at full rate and their spectra over the evaluated part
        t = r["time"][keep]
        raw, hat = r["models"][2]["C_raw"][keep], r["models"][2]["C_hat"][keep]
        sl = slice(len(t) // 2, len(t) // 2 + 200)
        n = len(t) - len(t) % 2
        f = np.fft.rfftfreq(n, t[1] - t[0])
        spec = lambda x: np.abs(np.fft.rfft((x[:n] - x[:n].mean()) * np.hanning(n))) * 2 / n * 2  # noqa: E731
        out["fig16"] = {"t": t[sl], "raw": raw[sl], "hat": hat[sl], "f": f[::5], "S_raw": spec(raw)[::5],
                        "S_hat": spec(hat)[::5]}
        if not noise:
            out["fig16"]["clean"] = True


def validation_job(key, common, validation_only, stops, with_traces=False):
    """Calibration run, fit, the four validation runs with that fit: Table IV of one config."""
    from ..cosim.system import run_system
    t0 = time.perf_counter()
    cal = run_system(projects.current().ssp("Calibration"), stop_time=stops.get("Calibration"),
                     parameters=calibration_run_parameters(common))
    keep = cal.time >= cal.time[0] + SETTLE_TIME
    fit, resid = fit_calibration_run(common, cal)
    out = {"key": key, "fit": fit, "fit_resid_rms": float(np.sqrt(np.mean(resid ** 2))),
           "fit_resid_max": float(np.max(np.abs(resid))),
           "cal_range": (float(cal["plant.d"][keep].min()), float(cal["plant.d"][keep].max())),
           "rows": {}, "traces": {}}
    pars = dict(common)
    pars.update(validation_only)
    pars.update({f"estimator.{k}": v for k, v in fit.items()})
    if with_traces:
        out["traces"]["Calibration"] = _traces(cal)
        out["fig3_run"] = {"d": _dec(cal["plant.d"][keep]), "C_hat": _dec(cal["estimator.C_hat"][keep]),
                           "C": _dec(cal["plant.C"][keep])}
    for name in VALIDATION:
        r = run_system(projects.current().ssp(name), stop_time=stops.get(name), parameters=pars)
        e = error_figures(r)
        out["rows"][name] = {"mean": e.mean, "rms": e.rms, "peak": e.peak, "stroke": e.stroke}
        if with_traces:
            out["traces"][name] = _traces(r)
            out["windows"] = out.get("windows", {})
            out["windows"][name] = _windows(r)
    out["wall"] = time.perf_counter() - t0
    return out


def _traces(r):
    return {"t": _dec(r.time), "v": _dec(r["amplifier.v_meas"]), "i": _dec(r["amplifier.i_meas"]),
            "d": _dec(r["plant.d"]), "d_hat": _dec(r["estimator.d_hat"])}


def _windows(r, width=1.0):
    """Stroke min / max in consecutive windows [s, mm] (stroke amplitude against time)."""
    t, d = r.time, r["plant.d"]
    out = []
    a = 0.0
    while a + width <= t[-1] + 1e-9:
        sel = (t >= a) & (t < a + width)
        out.append((a, float(d[sel].min()), float(d[sel].max())))
        a += width
    return out


def reproduce(out: Path, quick: bool = False, workers=None, log=print) -> dict:
    """Run everything, write ``out/report.md``, ``out/report.json`` and the figures; returns the report.

    ``quick``: shortened runs (every table, verdict and figure, numbers not meaningful);
    ``workers``: Dask worker processes (None: the cores this process may use, 1: serial)."""
    from . import figures_reproduce as figs
    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if quick:
        bench_specs = [(fm, fe, 1.0, 0.15) for fm in BENCH_MECHANICAL for fe in BENCH_SENSING]
        stops = {"Calibration": 1.0, **{n: 0.6 for n in VALIDATION}}
    else:
        bench_specs = [(fm, fe, 2.0 if fm < 2 else 4.0, None) for fm in BENCH_MECHANICAL
                       for fe in BENCH_SENSING]
        stops = {}
    quiet = dict(NOISE_FREE)
    val_specs = [("default", {}, {}, stops, True), ("noise_free", quiet, {}, stops, False)]
    for key, (_, common, vonly) in NONIDEAL.items():
        val_specs.append((key, common, vonly, stops, False))
    # the paper device, then with each of its mechanisms switched off in turn
    dev = devices.read_device()
    for key, common in devices.ablation(dev).items():
        val_specs.append((key, common, {}, stops, False))
    # the best configuration of each device (its own calibration on that device)
    for key, (_, common, vonly) in NONIDEAL.items():
        val_specs.append((f"{key}_best", {**common, **CHAIN_CONFIG, **NONIDEAL_BEST[key]}, vonly,
                          stops, False))
    val_specs.append(("paper_device_best", {**dev, **devices.BEST_CONFIG}, {}, stops, False))
    clean_specs = [(1.0, fe, 1.0, 0.15 if quick else None, False) for fe in BENCH_SENSING]
    log(f"reproduce: {len(bench_specs) + len(clean_specs)} bench runs, {len(val_specs)} Table IV "
        f"configurations{' (quick)' if quick else ''}")
    # the long validation jobs first so that the pool ends evenly
    results = run_jobs(_dispatch, [("val", s) for s in val_specs] + [("bench", s) for s in bench_specs]
                       + [("bench", s) for s in clean_specs], workers)
    vals = {r["key"]: r for r in results[:len(val_specs)]}
    benches = {(r["f_m"], r["f_e"]): r for r in results[len(val_specs):len(val_specs) + len(bench_specs)]}
    clean = {r["f_e"]: r for r in results[len(val_specs) + len(bench_specs):]}
    log(f"reproduce: runs done in {time.perf_counter() - t_start:.0f} s")
    report = analyse(benches, clean, vals, quick)
    report["figures"] = figs.all_figures(out, benches, clean, vals, report)
    report["wall_s"] = time.perf_counter() - t_start
    report["quick"] = quick
    atomic_write(out / "report.json", json.dumps(_jsonable(report), indent=1))
    atomic_write(out / "report.md", render_markdown(report))
    log(f"reproduce: wrote {out / 'report.md'}, {out / 'report.json'} and "
        f"{len(report['figures'])} figures in {report['wall_s']:.0f} s")
    return report


def _dispatch(kind, spec):
    return validation_job(*spec) if kind == "val" else bench_job(*spec)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    return x


# ------------------------------------------------------------------------------ analysis

@_quiet_nan
def _spread(curves):
    c = np.array(curves)
    mean = np.nanmean(c, axis=0)
    return float(np.nanmax((np.nanmax(c, axis=0) - np.nanmin(c, axis=0)) / np.abs(mean)))


@_quiet_nan
def _loop(cur, key):
    """Mean (loading - unloading) of a curve over the stroke bins, relative to its mean."""
    up, down, mid = cur[key + "_up"], cur[key + "_down"], cur[key]
    return float(np.nanmean(up - down) / np.nanmean(mid))


def analyse(benches, clean, vals, quick) -> dict:
    """Tables II-IV, ratios, trends, spreads and the verdicts from the reduced runs."""
    tabs = {"II": {}, "III": {}}
    for fm in BENCH_MECHANICAL:
        tabs["II"][fm] = [benches[(fm, fe)]["cells"][0] * 1e3 for fe in BENCH_SENSING]
        tabs["III"][fm] = [benches[(fm, fe)]["cells"][1] * 1e3 for fe in BENCH_SENSING]
    ratios = {t: {fm: [a / b for a, b in zip(tabs[t][fm], paper[fm])] for fm in BENCH_MECHANICAL}
              for t, paper in (("II", bench.PAPER_TABLE_II), ("III", bench.PAPER_TABLE_III))}
    # spreads of the C-vs-stroke curves: across f_e (at 1 Hz) and across f_m (at 1 kHz)
    spread_fe = {m: _spread([benches[(1.0, fe)]["curves"][m]["C_hat"] for fe in BENCH_SENSING])
                 for m in bench.MODELS}
    spread_fm = {m: _spread([benches[(fm, 1000.0)]["curves"][m]["C_hat"] for fm in BENCH_MECHANICAL])
                 for m in bench.MODELS}
    rs_err = {fe: benches[(1.0, fe)]["rs_scatter"][2] for fe in BENCH_SENSING}
    rs_bias = {m: {fe: benches[(1.0, fe)]["rs_bias"][m] for fe in BENCH_SENSING} for m in (1, 2, 5)}
    rs_mean = {fm: float(np.nanmean(benches[(fm, 1000.0)]["curves"][2]["Rs_hat"])) for fm in BENCH_MECHANICAL}
    rs_true = {fm: float(np.nanmean(benches[(fm, 1000.0)]["true_curves"]["Rs"])) for fm in BENCH_MECHANICAL}
    rs_loop = {fm: _loop(benches[(fm, 1000.0)]["curves"][2], "Rs_hat") for fm in BENCH_MECHANICAL}
    rl_err = {fe: benches[(1.0, fe)]["rl_err"][1] for fe in BENCH_SENSING}
    c_full_vs_rc = {fe: float(np.nanmax(np.abs(benches[(1.0, fe)]["curves"][1]["C_hat"]
                                              / benches[(1.0, fe)]["curves"][2]["C_hat"] - 1)))
                    for fe in BENCH_SENSING}
    comb = {fe: clean[fe]["comb_dB"] for fe in BENCH_SENSING}
    comb_noisy = {fe: benches[(1.0, fe)]["comb_dB"] for fe in BENCH_SENSING}
    c_bias = {m: {fe: benches[(1.0, fe)]["c_err"][m] for fe in BENCH_SENSING} for m in bench.MODELS}
    table_iv = {}
    for key, v in vals.items():
        table_iv[key] = {name: dict(row, peak_over_rms=abs(row["peak"]) / row["rms"] if row["rms"] else None)
                         for name, row in v["rows"].items()}
    paper_iv = {n: EXPERIMENTS[n].paper_errors for n in VALIDATION}
    rising_fe = all(all(np.diff(tabs["II"][fm]) > 0) for fm in BENCH_MECHANICAL)
    ii_fm = [tabs["II"][2.0][k] / tabs["II"][0.5][k] for k in range(5)]
    verdicts = _verdicts(spread_fe, spread_fm, rs_err, rs_mean, rs_loop, rl_err, c_full_vs_rc,
                         comb, rising_fe, ii_fm, tabs)
    windows = vals["default"].get("windows", {})
    return {"table_II": tabs["II"], "table_III": tabs["III"], "paper_II": bench.PAPER_TABLE_II,
            "paper_III": bench.PAPER_TABLE_III, "ratios": ratios, "spread_fe": spread_fe,
            "spread_fm": spread_fm, "rs_rel_scatter_by_fe": rs_err, "rs_mean_rel_bias": rs_bias, "rs_hat_mean_by_fm": rs_mean,
            "rs_true_mean_by_fm": rs_true, "rs_hat_loop_by_fm": rs_loop, "rl_median_rel_error_by_fe": rl_err,
            "c_full_vs_rc_by_fe": c_full_vs_rc, "comb_dB_noise_free": comb, "comb_dB_noisy": comb_noisy,
            "c_mean_bias_by_model": c_bias, "table_IV": table_iv, "paper_IV": paper_iv,
            "calibration": {k: {"fit": v["fit"], "resid_rms_um": v["fit_resid_rms"] * 1e6,
                                "resid_max_um": v["fit_resid_max"] * 1e6,
                                "range_mm": [x * 1e3 for x in v["cal_range"]]} for k, v in vals.items()},
            "table_II_2Hz_over_0p5Hz": ii_fm, "windows": windows, "verdicts": verdicts,
            "nonideal": {k: t for k, (t, _, _) in NONIDEAL.items()},
            "best_per_device": _best_ratios(table_iv),
            "paper_device": {"values": devices.read_device(), "rows": devices.ABLATION_TITLES,
                             "verdicts": {k: devices.paper_criteria(table_iv[k], paper_iv)
                                          for k in devices.ABLATION_TITLES if k in table_iv}},
            "bench_wall_s": sum(b["wall"] for b in benches.values()),
            "validation_wall_s": {k: v["wall"] for k, v in vals.items()}}


def _verdicts(spread_fe, spread_fm, rs_err, rs_mean, rs_loop, rl_err, c_full_vs_rc, comb, rising_fe,
              ii_fm, tabs):
    V = []

    def add(finding, verdict, number, why=""):
        V.append({"finding": finding, "verdict": verdict, "number": number, "why": why})

    add("RC model (20): C consistent across the sensing frequencies",
        "reproduced" if spread_fe[2] < 0.015 else "partly",
        f"C-vs-stroke curves of the five f_e within {spread_fe[2] * 100:.2f} % of each other (1 Hz stage)",
        "with a continuous drive model (20) has the forward-Euler bias (T_s/2)/K - 1 (-0.03 % at "
        "200 Hz to -0.82 % at 1 kHz), small against the pure capacitor's shift")
    add("RC model (20): C consistent across the mechanical frequencies",
        "reproduced" if spread_fm[2] < 0.015 else "partly",
        f"curves at 0.5 / 1 / 2 Hz within {spread_fm[2] * 100:.2f} % (1 kHz)")
    ratio = rs_err[200.0] / rs_err[1000.0]
    add("RC model (20): Rs estimate poor at low f_e, consistent at high f_e",
        "reproduced" if ratio > 2 else "partly",
        f"scatter of Rs_hat (RMS about its 10 ms mean, relative to Rs) {rs_err[200.0] * 100:.1f} % at "
        f"200 Hz, {rs_err[1000.0] * 100:.1f} % at 1 kHz (x{ratio:.1f})",
        "at 200 Hz the reactance 1/(w C) is ~5-10x Rs: the Rs part of the voltage is small against the "
        "measurement noise.  On continuous data model (20)'s Rs_hat = theta_1 is also biased by "
        "+T_s/(2C) (+0.15 to +0.29 MOhm along the stroke; the half-sample lag of forward Euler), "
        "which model 5 does not have")
    add("RC model (20): Rs hysteretic in d",
        "reproduced" if min(rs_loop.values()) > 0.002 else "partly",
        "Rs_hat loading - unloading " + " / ".join(f"{rs_loop[f] * 100:+.2f} %" for f in BENCH_MECHANICAL)
        + " of Rs at 0.5 / 1 / 2 Hz",
        "the electrodes' resistance relaxes with tau_e = 0.2 s behind the stretch")
    incr = rs_mean[0.5] < rs_mean[1.0] < rs_mean[2.0]
    add("RC model (20): Rs rising with the mechanical frequency", "reproduced" if incr else "partly",
        "mean Rs_hat " + " / ".join(f"{rs_mean[f] / 1e6:.4f}" for f in BENCH_MECHANICAL) + " MOhm at 0.5 / 1 / 2 Hz")
    add("Full model (7): C similar to the RC model",
        "reproduced" if max(c_full_vs_rc.values()) < 0.02 else "partly",
        f"max deviation of model 1's C curve from model 2's {max(c_full_vs_rc.values()) * 100:.2f} %")
    add("Full model (7): Rl practically unobservable", "reproduced" if min(rl_err.values()) > 0.5 else "partly",
        "median |Rl_hat / Rl - 1| " + " / ".join(f"{rl_err[f]:.2g}" for f in BENCH_SENSING) + " at 200-1000 Hz",
        "Rl ~ 18 GOhm is 10^4 x the reactance at the sensing frequencies: its current is below the noise")
    add("Pure capacitor (23): C shifts with the sensing frequency",
        "reproduced" if spread_fe[3] > 3 * spread_fe[2] else "not",
        f"spread of model 3's curves over f_e {spread_fe[3] * 100:.0f} % vs model 2's {spread_fe[2] * 100:.2f} %")
    add("Pure capacitor, backward Euler: better but still shifts",
        "reproduced" if spread_fe[2] < spread_fe[4] < spread_fe[3] else "partly",
        f"model 4 spread {spread_fe[4] * 100:.1f} % (model 3 {spread_fe[3] * 100:.0f} %)")
    worst = max(max(v) for v in comb.values()) if comb else float("nan")   # the weakest line
    add("Comb filter removes the harmonics of f_e from C", "reproduced" if -worst >= 40 else "partly",
        f"f_e harmonics in C_hat at least {-worst:.0f} dB below C_raw (noise-free bench, 600 Hz with "
        f"the fractional-tap comb)")
    add("Table II rises with f_e", "reproduced" if rising_fe else "not",
        "1 Hz row " + " / ".join(f"{x:.2f}" for x in tabs["II"][1.0]) + " mW")
    add("Table II rises with the mechanical frequency (paper +5 to +24 % from 0.5 to 2 Hz)",
        "reproduced" if min(ii_fm) > 1.03 else "not",
        "2 Hz / 0.5 Hz " + " / ".join(f"{x:.3f}" for x in ii_fm),
        "in a series RC the power depends on C and Rs averaged over the stroke; the stage imposes the "
        "same strokes at every frequency and C depends on d only, so only the rate-dependent part of "
        "Rs (~1 %) can move it; the motional current v dC/dt integrates to zero over a cycle")
    eq = tabs["II"][1.0][2] / tabs["II"][1.0][3]
    add("Table II: 600 Hz equal to 800 Hz (paper 1.42 / 1.43 mW)", "not",
        f"600 / 800 Hz = {eq:.2f}",
        "P = V^2 C w^2 tau / 2 (1 + w^2 tau^2) rises strictly with w for any series RC; equal cells "
        "need a loss that falls with frequency (e.g. a 600 Hz amplitude or current-range effect)")
    return V


# ------------------------------------------------------------------------------ markdown

TITLES = {n: EXPERIMENTS[n].title for n in EXPERIMENTS}


def _best_ratios(table_iv):
    """Per device with a best configuration: best / paper configuration per run (peak, RMS)
    and whether the best is not worse on any run."""
    out = {}
    for key in [*NONIDEAL, "paper_device"]:
        best, paper = table_iv.get(f"{key}_best"), table_iv.get(key)
        if best is None or paper is None:
            continue
        ratios = {n: (abs(best[n]["peak"]) / abs(paper[n]["peak"]), best[n]["rms"] / paper[n]["rms"])
                  for n in VALIDATION}
        out[key] = {"ratios": ratios, "not_worse": all(max(r) <= 1.0 for r in ratios.values())}
    return out


def _fmt_row(vals, fmt="{:.2f}"):
    return " | ".join(fmt.format(v) for v in vals)


def _shape_paragraph(rep, names):
    """Which configuration comes closest to the paper's error shape (peak/RMS, RMS, mean)."""
    paper = rep["paper_IV"]
    p_ratio = np.mean([paper[n][2] / paper[n][1] for n in VALIDATION])
    rows = []
    for key, r in rep["table_IV"].items():
        ratio = np.mean([r[n]["peak_over_rms"] or np.nan for n in VALIDATION])
        rms = np.mean([r[n]["rms"] for n in VALIDATION])
        mean = np.mean([abs(r[n]["mean"]) for n in VALIDATION])
        rows.append((ratio, key, rms, mean))
    rows.sort()
    text = ("**The shape of the errors.** The paper's peak/RMS is %.1f on average (RMS %.2f %%, |mean| "
            "%.2f %%): a slow, systematic error. Ours, sorted by peak/RMS: " % (
                p_ratio, np.mean([paper[n][1] for n in VALIDATION]),
                np.mean([abs(paper[n][0]) for n in VALIDATION])))
    text += "; ".join(f"{names.get(k, k)}: peak/RMS {ra:.1f}, RMS {rm:.2f} %, |mean| {me:.2f} %"
                      for ra, k, rm, me in rows)
    text += (". White measurement noise gives 4-5 (its peaks are Gaussian tails); a mechanism gives "
             "the paper's shape only where its error is slow and larger than the noise: the "
             "permittivity shift between calibration and validation does (peak/RMS about 2, but as a "
             "mean offset, which the paper's small means exclude); the viscoelastic C and the "
             "thinning act during the fast parts of the stroke and raise the peaks more than the RMS; "
             "a current-channel lag is nearly absorbed by the calibration (a constant phase at one "
             "f_e changes C_hat by a constant factor). The paper's combination, |mean| small and "
             "peak/RMS 1-1.6, points to a slow error that is zero-mean over each run, e.g. a "
             "calibration map that drifts in slope rather than in offset.")
    return [text, ""]


def _paper_device_section(rep):
    """The paper device beside the paper: the criteria per run, for the device and for the
    device with each mechanism switched off."""
    pd = rep["paper_device"]
    L = ["## The paper device (ssp/PaperDevice.ssv)", "",
         "Values: " + ", ".join(f"`{k}` = {v:g}" for k, v in pd["values"].items()) + ". "
         "The criteria per run: RMS and peak each 0.7-1.4x the paper's, |mean| <= 0.7 points, "
         "peak/RMS <= 2 (the user guide's \"The paper's device\").", "",
         "| configuration | " + " | ".join(TITLES[n] for n in VALIDATION) + " |",
         "|---|" + "---|" * len(VALIDATION)]
    for key, verdict in pd["verdicts"].items():
        cells = []
        for n in VALIDATION:
            v = verdict[n]
            cells.append(f"RMS {v['rms_ratio']:.2f}x, peak {v['peak_ratio']:.2f}x, "
                         f"p/R {v['peak_over_rms']:.2f}: **{'yes' if v['ok'] else 'no'}**")
        L.append(f"| {pd['rows'][key]} | " + " | ".join(cells) + " |")
    L += ["", "### The best configuration of each device", "",
          "Best / paper configuration per run (peak, RMS), each calibrated on its device's "
          "calibration run; the target: not worse on any run (on the paper device: both at most "
          "0.5).", "", "| device | " + " | ".join(TITLES[n] for n in VALIDATION) + " | not worse |",
          "|---|" + "---|" * (len(VALIDATION) + 1)]
    for key, b in rep["best_per_device"].items():
        title = rep["nonideal"].get(key, "the paper device")
        L.append(f"| {title} | " + " | ".join(f"{p:.2f}, {r:.2f}" for p, r in b["ratios"].values())
                 + f" | {'yes' if b['not_worse'] else 'no'} |")
    return L + [""]


def render_markdown(rep) -> str:
    """The report as markdown (tables with the paper beside, verdicts, figures)."""
    L = ["# Sec. IV of Rizzello et al. regenerated from the co-simulation", ""]
    if rep.get("quick"):
        L += ["**Quick mode: shortened runs; the numbers below only exercise the code paths.**", ""]
    L += [f"Wall time {rep['wall_s']:.0f} s. Every number is also in `report.json`. "
          "All runs: in-process cores (bit-identical to the FMUs), 50 us step, continuous drive "
          "(plant `hold` = 1 from `amplifier.dv_out`).", ""]
    fe_head = " | ".join(f"{int(f)} Hz" for f in BENCH_SENSING)
    for key, name, unit in (("II", "Table II: average electrical power", "mW"),
                            ("III", "Table III: peak electrical power", "mW")):
        L += [f"## {name} [{unit}] (from `amplifier.p_meas`)", "",
              f"| stage | {fe_head} |", "|---|" + "---|" * 5]
        for fm in BENCH_MECHANICAL:
            sim = rep[f"table_{key}"][fm]
            pap = rep[f"paper_{key}"][fm]
            cells = [f"{s:.2f} / {p:.2f} ({s / p:.2f})" for s, p in zip(sim, pap)]
            L.append(f"| {fm:g} Hz | " + " | ".join(cells) + " |")
        L += ["", "Cells: simulation / paper (ratio).", ""]
    t2 = rep["table_II"]
    L += ["Trends: with f_e the simulation rises strictly (a series RC, P = V^2 C w^2 tau / 2(1 + w^2 "
          "tau^2)); the paper too, except 600 Hz = 800 Hz. With the mechanical frequency: simulation "
          "2 Hz / 0.5 Hz = " + ", ".join(f"{x:.3f}" for x in rep["table_II_2Hz_over_0p5Hz"])
          + "; paper " + ", ".join(f"{a / b:.3f}" for a, b in zip(rep["paper_II"][2.0], rep["paper_II"][0.5]))
          + ". Table III: the peak of v i rises with f_e in the simulation (the current amplitude grows "
          "with w); the paper's peaks fall from 600 to 800 Hz.", ""]
    del t2
    L += ["## Table IV: self-sensing errors [% of the stroke range] (mean / RMS / peak, peak/RMS)", "",
          "| configuration | " + " | ".join(TITLES[n] for n in VALIDATION) + " |",
          "|---|" + "---|" * len(VALIDATION)]
    L.append("| paper | " + " | ".join("{:.2f} / {:.2f} / {:.2f} ({:.1f})".format(
        *rep["paper_IV"][n], rep["paper_IV"][n][2] / rep["paper_IV"][n][1]) for n in VALIDATION) + " |")
    names = {"default": "simulation (default noise)", "noise_free": "simulation, no measurement noise"}
    names.update({k: f"+ {t}" for k, t in rep["nonideal"].items()})
    names.update(rep["paper_device"]["rows"])
    names.update({f"{k}_best": f"best configuration of that device: {t}" for k, t in rep["nonideal"].items()})
    names["paper_device_best"] = "best configuration of the paper device (ssp/PaperDeviceBest.ssv)"
    for key, rows in rep["table_IV"].items():
        L.append(f"| {names.get(key, key)} | " + " | ".join(
            "{:.2f} / {:.2f} / {:.2f} ({:.1f})".format(rows[n]["mean"], rows[n]["rms"], abs(rows[n]["peak"]),
                                                      rows[n]["peak_over_rms"] or float('nan'))
            for n in VALIDATION) + " |")
    L += ["", "Each configuration is calibrated on its own calibration run (the drift row: calibrated "
          "without, validated with the permittivity shift). Calibration residuals: "
          + "; ".join(f"{k} {c['resid_rms_um']:.1f} um RMS" for k, c in rep["calibration"].items()) + ".", ""]
    L += _shape_paragraph(rep, names)
    L += _paper_device_section(rep)
    L += ["## Verdicts per finding of Sec. IV.A", "", "| finding | verdict | number | why |",
          "|---|---|---|---|"]
    for v in rep["verdicts"]:
        L.append(f"| {v['finding']} | **{v['verdict']}** | {v['number']} | {v['why']} |")
    L += ["", "## Stroke windows (default validation runs, 1 s windows, mm)", ""]
    for name, w in rep["windows"].items():
        L.append(f"* {TITLES[name]}: " + ", ".join(f"{a:.0f}s {lo * 1e3:.2f}-{hi * 1e3:.2f}" for a, lo, hi in w))
    L += ["", "## Figures", ""]
    for f, cap in rep["figures"]:
        L += [f"### {cap}", "", f"![{cap}]({f})", ""]
    return "\n".join(L) + "\n"
