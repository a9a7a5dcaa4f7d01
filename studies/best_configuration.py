#!/usr/bin/env python3
"""The best configuration study: the historical configurations it went through, the options
table and the fresh-seed comparison (results in the docs' best configuration study).

    python studies/best_configuration.py --options         # the options table (shipped seeds)
    python studies/best_configuration.py --compare 301 302  # paper vs best on fresh seeds
    python studies/best_configuration.py --figure docs/figures/best_square_wave.png
    python studies/best_configuration.py --observer   # the stroke observer's section (~10 min)

The shipped configuration is :data:`deasense.analysis.best.CONFIG`; the ones here are kept
only to reproduce the study's tables.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from deasense.analysis.accuracy import error_figures
from deasense.analysis.best import CHAIN_CONFIG, CONFIG, fit_calibration_for, read_best
from deasense.cosim import project as projects
from deasense.cosim.experiments import NOISE_FREE, VALIDATION
from deasense.cosim.system import run_system

#: The RLS chain the historical configurations share after the model: Table I's mu,
#: prefilter and comb, the high-pass and the Kalman filter.
_CHAIN = {
    "estimator.mu": 0.7,
    "estimator.tau_f": 250e-6,
    "estimator.f_e": 1000.0,
    "estimator.tau_hp": 1.59e-3,
    "estimator.post_filter": 3,
    "estimator.kf_rate": 241.0,
    "estimator.kf_lead": 0.8e-3,
    "estimator.kf_rest_rate": 40.0,
    "estimator.kf_motion": 3.0,
    "estimator.kf_motion_tau": 5e-3,
}

#: The charge fusion as it first landed (b against the post filter's output, the adaptive rate
#: without a noise floor), kept for the comparison tables and the prototypes.
CHARGE_FIRST = {
    "estimator.model": 5,
    **_CHAIN,
    "estimator.charge_fusion": 1,
    "estimator.cf_tau_l": 2.479,
    "estimator.cf_u0": 600.0,
    "estimator.cf_anchor_noise": 5e-13,
    "estimator.cf_motion": 1e-3,
    "estimator.cf_leak_noise": 1e-4,
    "estimator.cf_rs_tau": 1e-3,
    "estimator.cf_notch": 0.9,
    "estimator.calib_map": 1,
}

#: The best configuration before the charge fusion (model 2 with the cleaned voltage and the
#: adaptive Kalman filter), kept for the comparison tables.
BEFORE_CHARGE = {"estimator.model": 2, **_CHAIN, "estimator.v_clean_tau": 5e-3,
                 "estimator.calib_map": 1}


#: The best configuration without the stroke observer (the RLS chain and the charge fusion).
WITHOUT_OBSERVER = CHAIN_CONFIG


def compare(seeds, names=None, stop_time=None):
    """Yield one line per (run, seed): RMS / peak of the paper and the best configuration (% of
    the stroke range) and the ratios best / paper (cores master)."""
    ssp_dir = projects.current().ssp_dir
    best = read_best()
    for seed in seeds:
        for name in names or VALIDATION:
            ssp = ssp_dir / f"{name}.ssp"
            p = error_figures(run_system(ssp, parameters={"amplifier.seed": seed}, stop_time=stop_time))
            b = error_figures(run_system(ssp, parameters={**best, "amplifier.seed": seed},
                                         stop_time=stop_time))
            yield (f"{name:13s} seed {seed}: paper RMS {p.rms:.3f} peak {abs(p.peak):.3f} | best RMS "
                   f"{b.rms:.3f} peak {abs(b.peak):.3f} | ratio RMS {b.rms / p.rms:.3f} peak "
                   f"{abs(b.peak) / abs(p.peak):.3f}")


#: The options of the study's comparison table, each a set of estimator parameters on top
#: of the validation .ssp (the paper's Table I estimator).
OPTIONS = {
    "paper (Table I, cubic)": {},
    "calib_map 1 (physics map)": {"estimator.calib_map": 1},
    "tau_hp 1.59 ms (100 Hz high-pass), cubic": {"estimator.tau_hp": 1.59e-3},
    "tau_hp 1.59 ms + physics map": {"estimator.tau_hp": 1.59e-3, "estimator.calib_map": 1},
    "post_filter 3 (kf_rate 241/s, kf_lead 0.8 ms) + physics map, no high-pass": {
        "estimator.post_filter": 3, "estimator.kf_rate": 241.0, "estimator.kf_lead": 0.8e-3,
        "estimator.calib_map": 1},
    "tau_hp + post_filter 3 + physics map (no v_clean)": {
        "estimator.tau_hp": 1.59e-3, "estimator.post_filter": 3, "estimator.kf_rate": 241.0,
        "estimator.kf_lead": 0.8e-3, "estimator.calib_map": 1},
    "tau_hp + v_clean_tau 5 ms + physics map (comb, no Kalman filter)": {
        "estimator.tau_hp": 1.59e-3, "estimator.v_clean_tau": 5e-3, "estimator.calib_map": 1},
    "tau_hp + v_clean_tau + post_filter 3 (fixed rate) + physics map (the best before kf_rest_rate)": {
        k: v for k, v in BEFORE_CHARGE.items() if k not in ("estimator.kf_rest_rate",
                                                            "estimator.kf_motion",
                                                            "estimator.kf_motion_tau")},
    "tau_hp + v_clean_tau + post_filter 3 with kf_rest_rate 40 + physics map (the best before the charge fusion)": BEFORE_CHARGE,
    "model 5 + tau_hp + post_filter 3 with kf_rest_rate 40 + physics map (the anchor alone)": {
        k: v for k, v in CHARGE_FIRST.items() if not k.startswith("estimator.cf_")
        and k != "estimator.charge_fusion"},
    "the anchor + charge_fusion 1 + physics map (the charge fusion as it first landed)": CHARGE_FIRST,
    "... + kf_rest_rate 5, kf_motion_floor 0.8, kf_motion 5 (the anchor's rest rate at rest)": {
        **CHARGE_FIRST, **{k: CONFIG[k] for k in ("estimator.kf_rest_rate", "estimator.kf_motion",
                                                  "estimator.kf_motion_floor")}},
    "... + cf_comb_lag 0.8 ms, cf_anchor_noise 4.5e-13 F, cf_motion 0 (b against the comb; the best before the observer)": WITHOUT_OBSERVER,
    "... + observer 1, obs_rate 15 1/s (the stroke observer) = best": CONFIG,
}


def options_table(options=None):
    """Yield one markdown row per option: its own calibration (fitted on the calibration run),
    then RMS / peak of the four validation runs with their shipped seeds, with and without the
    measurement noise (the noise-free pass keeps the calibration, as `deasense table` does)."""
    ssp_dir = projects.current().ssp_dir
    for label, config in (options or OPTIONS).items():
        calib, summary = fit_calibration_for(config)
        params = {**config, **calib}
        cells = []
        for extra in ({}, NOISE_FREE):
            figs = [error_figures(run_system(ssp_dir / f"{n}.ssp", parameters={**params, **extra}))
                    for n in VALIDATION]
            cells.append(" ".join(f"{e.rms:.2f}/{abs(e.peak):.2f}" for e in figs))
        yield f"| {label} | {cells[0]} | {cells[1]} | {summary['rms_um']:.2f} um |"


def figure(path, name="SquareWave"):
    """The docs' figure: the stroke of one validation run (shipped seed) and the self-sensing
    error of the paper configuration, of the best configuration's chain without the stroke
    observer and of the best configuration (each configuration with its own calibration,
    fitted on the calibration run; the same noise realisation for all three)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from deasense.analysis.accuracy import self_sensing_error
    from deasense.files import atomic_path
    ssp = projects.current().ssp_dir / f"{name}.ssp"
    chain_calib, _ = fit_calibration_for(CHAIN_CONFIG)
    runs = (("paper configuration", {}, "0.55", 0.6),
            ("best chain without the stroke observer", {**CHAIN_CONFIG, **chain_calib}, "tab:blue", 0.8),
            ("best configuration (ssp/Best.ssv)", read_best(), "tab:red", 1.2))
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 5.2), sharex=True,
                                   gridspec_kw={"height_ratios": [1, 1.2]})
    for label, params, colour, lw in runs:
        r = run_system(ssp, parameters=params)
        e = error_figures(r)
        err, _, keep = self_sensing_error(r.time, r["plant.d"], r["estimator.d_hat"])
        if label.startswith("paper"):
            ax1.plot(r.time, r["plant.d"] * 1e3, "k", lw=1.2)
        ax2.plot(r.time[keep], err, color=colour, lw=lw,
                 label=f"{label}: RMS {e.rms:.2f} %, peak {abs(e.peak):.2f} %")
    ax1.set_ylabel("stroke d [mm]")
    ax1.set_title(f"{name}, shipped seed: self-sensing error of the configurations")
    ax2.set_ylabel("d_hat - d [% of\nstroke range]")
    ax2.set_xlabel("time [s]")
    ax2.legend(loc="lower left", fontsize=8)
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    ax2.set_xlim(0.0, r.time[-1])
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return path


#: the observer's parameters of :data:`CONFIG` (the options; its mechanics are fitted)
OBSERVER = {k: v for k, v in CONFIG.items() if k not in CHAIN_CONFIG}


def _figures(config, names, extra=None, record=None):
    """Each run of ``names`` (shipped seeds) with ``config`` and its own calibration."""
    calib, _ = fit_calibration_for(config)
    ssp_dir = projects.current().ssp_dir
    return {n: run_system(ssp_dir / f"{n}.ssp", parameters={**config, **calib, **(extra or {})},
                          record=record) for n in names}


def _cells(results):
    return " ".join(f"{e.rms:.3f}/{abs(e.peak):.3f}"
                    for e in (error_figures(r) for r in results.values()))


def observer_checks():
    """Yield the lines behind docs/BEST.md's "The stroke observer" and "What bounds it"
    (cores master, shipped seeds, each configuration with its own calibration)."""
    from deasense.analysis import device
    from deasense.analysis.accuracy import self_sensing_error
    from deasense.core.estimator import stroke_observer
    tuning = ("Calibration", "Sweep0to10Hz")
    yield "obs_rate: calibration run | Sweep0to10Hz, RMS/peak [%]; peak sum"
    for rate in (10.0, 12.5, 15.0, 18.0, 21.5, 30.0):
        res = _figures({**CONFIG, "estimator.obs_rate": rate}, tuning)
        peaks = sum(abs(error_figures(r).peak) for r in res.values())
        yield f"  {rate:5g} 1/s: {_cells(res)}; {peaks:.3f}"
    map_keys = {"estimator.calib_map": 1}
    chains = {
        "the paper's chain + physics map": map_keys,
        "high-pass + fixed-rate Kalman filter + physics map": {
            "estimator.tau_hp": 1.59e-3, "estimator.post_filter": 3, "estimator.kf_rate": 241.0,
            "estimator.kf_lead": 0.8e-3, **map_keys},
        "the charge fusion's anchor alone": {
            k: v for k, v in CHAIN_CONFIG.items()
            if not k.startswith("estimator.cf_") and k != "estimator.charge_fusion"},
    }
    yield "the observer on other chains, Table IV's runs, RMS/peak [%]:"
    for label, chain in chains.items():
        yield f"  {label}: {_cells(_figures({**chain, **OBSERVER}, VALIDATION))}"
    dev = device.read_device()
    yield "the paper device, its best with the observer, peaks [%] (without it: deasense table --device paper --config best):"
    for gate in (0.0, 3.0):
        res = _figures({**dev, **device.BEST_CONFIG, **OBSERVER, "estimator.obs_gate": gate},
                       VALIDATION)
        yield f"  obs_gate {gate:g}: " + " / ".join(f"{abs(error_figures(r).peak):.2f}"
                                                    for r in res.values())
    yield ("without measurement noise: peak [%] at t [s], |d'| [mm/s], v_out [V]; RMS in "
           "motion (|d'| > 20 mm/s) / at rest [%]")
    record = ["plant.d", "estimator.d_hat", "plant.velocity", "amplifier.v_out"]
    rows = (("best", CONFIG, None), ("chain without the observer", CHAIN_CONFIG, None),
            ("best, 4 steps per period", CONFIG, 4), ("best, 8 steps per period", CONFIG, 8),
            ("best, obs_rate 8", {**CONFIG, "estimator.obs_rate": 8.0}, None))
    shipped = stroke_observer.SUBSTEPS
    for label, config, steps in rows:
        stroke_observer.SUBSTEPS = steps or shipped   # the cores run in this process
        try:
            res = _figures(config, ("Sweep0to10Hz", "SquareWave"), NOISE_FREE, record)
        finally:
            stroke_observer.SUBSTEPS = shipped
        for name, r in res.items():
            err, _, keep = self_sensing_error(r.time, r["plant.d"], r["estimator.d_hat"])
            vel, v = r["plant.velocity"][keep], r["amplifier.v_out"][keep]
            k = int(np.argmax(np.abs(err)))
            fast = np.abs(vel) > 0.02
            yield (f"  {label}, {name}: {err[k]:+.3f} at {r.time[keep][k]:.3f} s, "
                   f"{abs(vel[k]) * 1e3:.0f} mm/s, {v[k]:.0f} V; "
                   f"{np.sqrt(np.mean(err[fast] ** 2)):.3f} / {np.sqrt(np.mean(err[~fast] ** 2)):.3f}")


def main(argv=None) -> int:
    """``python studies/best_configuration.py``: --compare SEEDS, --options, --figure PNG,
    --observer."""
    ap = argparse.ArgumentParser(prog="studies/best_configuration.py", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--compare", type=int, nargs="+", metavar="SEED",
                    help="the four validation runs (cores master, full length) with these noise "
                         "seeds for both configurations: figures and ratios best / paper")
    ap.add_argument("--options", action="store_true",
                    help="the study's comparison: each option calibrated on the calibration run, "
                         "the four validation runs (shipped seeds) with and without noise")
    ap.add_argument("--figure", metavar="PNG",
                    help="the docs' square-wave figure: the paper configuration, the best chain "
                         "without the stroke observer and the best configuration")
    ap.add_argument("--observer", action="store_true",
                    help="the stroke observer's tuning, the observer on other chains and on the "
                         "paper device, and what bounds the best configuration (no noise)")
    args = ap.parse_args(argv)
    if args.observer:
        for line in observer_checks():
            print(line, flush=True)
        return 0
    if args.figure:
        print(figure(args.figure))
        return 0
    if args.options:
        print("| option | with noise: RMS/peak per run | no noise | calibration residual RMS |")
        print("|---|---|---|---|")
        for line in options_table():
            print(line, flush=True)
        return 0
    if args.compare:
        for line in compare(args.compare):
            print(line, flush=True)
        return 0
    ap.print_help()
    return 2


if __name__ == "__main__":
    sys.exit(main())
