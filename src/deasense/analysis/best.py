"""The project's best self-sensing configuration (issue 16) and its own calibration.

``CONFIG`` holds the estimator options of the best configuration found (docs/BEST.md: the
options measured, the tuning, what bounds the result).  Its calibration is fitted on the
calibration run only (``ssp/Calibration.ssp`` run with ``CONFIG``), never on a validation
run, and the whole set is written as ``estimator.*`` parameters to ``ssp/src/best.ssv``
(committed; ``python build_fmus.py`` copies it to ``ssp/Best.ssv``), which applies on top
of every validation ``.ssp``::

    python -m deasense.analysis.best --write        # or: deasense calibrate --config best
    deasense run ssp/SquareWave.ssp --parameter-set ssp/Best.ssv
    deasense table --config best                     # Table IV of both configurations

The file carries a fingerprint of what the fit depends on (the calibration run, the cores
the FMUs carry, ``CONFIG``); :func:`best_state` says whether the shipped file is current.

:func:`calibrated_point` is a point function for :func:`deasense.cosim.sweep.run_sweep`
that tunes honestly: each point first runs the calibration run with the point's estimator
parameters, fits the map that point's ``estimator.calib_map`` selects, then runs the
validation ``.ssp`` of the sweep with that calibration.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import re
import sys
from pathlib import Path

import numpy as np

#: The best configuration (docs/BEST.md has the comparison behind it): the paper's Table I
#: regression form (mu 0.7, prefilter 250 us, comb M = 20), with
#: * model 5, the RC regression prewarped at f_e (the exact discrete model of the sine-driven
#:   RC: C and Rs unbiased at f_e, which the charge fusion needs);
#: * a 100 Hz high-pass on v and i ahead of the prefilter (tau_hp = 1.59 ms): the regression
#:   no longer reads the slow actuation and C-dot v currents as capacitance;
#: * a constant-velocity Kalman filter after the comb whose output leads by 0.8 ms (the
#:   comb's, prefilter's and RLS's delay), post_filter 3, its rate adaptive: 5 1/s (a position
#:   bandwidth of ~40 rad/s, ~25 ms of averaging) while its fixed-rate twin's motion indicator
#:   |dC/dt| / C (averaged over 5 ms) is below its noise floor 0.8 /s, rising to 241 1/s
#:   (~1.4 ms) at 5 /s (kf_rest_rate, kf_motion_floor, kf_motion);
#: * that estimate as the anchor of the charge fusion (charge_fusion 1): C = q / (v - Rs i)
#:   with q the integrated current, the offset of q tracked against the comb output 0.8 ms
#:   earlier (cf_comb_lag: white per period, its motion error a delay, so the offset filter
#:   needs no extra doubt in motion: cf_motion 0), blended with the anchor below ~600 V
#:   (cf_u0), a notch at f_e; chosen by the tuning in docs/BEST.md;
#: * the physics calibration map of the cone (calib_map 1).
#: The RLS chain all three configurations share after the model: Table I's mu, prefilter and
#: comb, the high-pass and the Kalman filter.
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

CONFIG = {
    **CHARGE_FIRST,
    "estimator.kf_rest_rate": 5.0,
    "estimator.kf_motion": 5.0,
    "estimator.kf_motion_floor": 0.8,
    "estimator.cf_anchor_noise": 4.5e-13,
    "estimator.cf_comb_lag": 0.8e-3,
    "estimator.cf_motion": 0.0,
}

#: The best configuration before the charge fusion (model 2 with the cleaned voltage and the
#: adaptive Kalman filter), kept for the comparison tables.
BEFORE_CHARGE = {"estimator.model": 2, **_CHAIN, "estimator.v_clean_tau": 5e-3,
                 "estimator.calib_map": 1}

#: The parameters a calibration fit writes.
CALIBRATION_KEYS = ("c_ref", "calib_a0", "calib_a1", "calib_a2", "calib_a3")


def _paths():
    from ..cli.commands import SSP_DIR
    return SSP_DIR / "src" / "best.ssv", SSP_DIR / "Best.ssv", SSP_DIR / "Calibration.ssp"


def fit_calibration_for(config: dict, calibration_ssp=None, master: str = "cores",
                        stop_time=None) -> tuple[dict, dict]:
    """Run the calibration experiment with ``config`` (``component.variable`` values) and fit
    the map its ``estimator.calib_map`` selects to (C_hat, d) after the settling time.
    Returns (``{"estimator.c_ref": ..., "estimator.calib_a0": ...}``, summary)."""
    from .accuracy import SETTLE_TIME
    from .calibration_fit import calibration_map, fit_calibration, fit_physics_map
    if calibration_ssp is None:
        calibration_ssp = _paths()[2]
    params = {k: v for k, v in config.items()}
    if master == "cores":
        from ..cosim.system import run_system
        result = run_system(calibration_ssp, parameters=params, stop_time=stop_time)
    else:
        from ..cosim.runner import run_ssp
        result = run_ssp(calibration_ssp, parameters=params, stop_time=stop_time)
    keep = result.time >= result.time[0] + SETTLE_TIME
    c_hat, d = result["estimator.C_hat"][keep], result["plant.d"][keep]
    cmap = int(config.get("estimator.calib_map", 0))
    fit = fit_physics_map(c_hat, d) if cmap == 1 else fit_calibration(c_hat, d)
    resid = calibration_map(fit)(c_hat) - d
    summary = {"samples": int(c_hat.size), "rms_um": float(np.sqrt(np.mean(resid ** 2)) * 1e6),
               "max_um": float(np.max(np.abs(resid)) * 1e6)}
    return {f"estimator.{k}": float(fit[k]) for k in CALIBRATION_KEYS}, summary


def config_digest(config: dict = CONFIG) -> str:
    """A short hash of a configuration (part of the shipped file's fingerprint)."""
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:12]


def fingerprint(config: dict = CONFIG) -> str:
    """What the shipped calibration of ``config`` depends on: the calibration run and the
    FMUs' cores (:func:`deasense.cli.commands.calibration_fingerprint`) and ``config``."""
    from ..cli.commands import calibration_fingerprint
    return f"{calibration_fingerprint()}-{config_digest(config)}"


def best_parameters(config: dict = CONFIG, **kw) -> tuple[dict, dict]:
    """``config`` with its own calibration: every ``estimator.*`` value of Best.ssv."""
    calib, summary = fit_calibration_for(config, **kw)
    return {**config, **calib}, summary


def write_best(path=None, config: dict = CONFIG) -> tuple[Path, dict]:
    """Fit the calibration of ``config`` on the calibration run and write the parameter set
    (default ``ssp/src/best.ssv``); returns (path, values)."""
    from ..core.estimator import SelfSensingEstimatorCore
    from ..cosim import ssp as sspfile
    src = _paths()[0] if path is None else Path(path)
    values, summary = best_parameters(config)
    specs = {f"estimator.{p.name}": p for p in SelfSensingEstimatorCore.PARAMETERS}
    unknown = [k for k in values if k not in specs]
    if unknown:
        raise ValueError(f"the best configuration names unknown estimator parameters {unknown}")
    text = sspfile.to_bytes(sspfile.parameter_set_element("Best", values, specs)).decode()
    options = ", ".join(f"{k.split('.', 1)[1]} = {v!r}" for k, v in config.items())
    header = (f"<!-- Written by deasense.analysis.best.write_best (`deasense calibrate` with the "
              f"config option best; issue 16, docs/BEST.md): "
              f"the project's best self-sensing configuration ({options}) with its own calibration, "
              f"fitted on the Calibration run only ({summary['samples']} samples after the settling "
              f"time; fit residual RMS {summary['rms_um']:.2f} um, max {summary['max_um']:.2f} um). "
              f"Apply on top of any validation .ssp (ssp/Best.ssv, copied there by build_fmus.py). "
              f"Do not edit by hand. fingerprint: {fingerprint(config)} -->\n")
    if "--" in header[4:-4]:
        raise ValueError("an XML comment cannot hold '--'")
    text = text.replace("?>\n", "?>\n" + header, 1)
    src.write_text(text)
    return src, values


def read_best(path=None) -> dict:
    """The ``estimator.*`` values of the shipped best configuration (ssp/src/best.ssv)."""
    from ..cosim import ssp as sspfile
    return dict(sspfile.read_ssv(_paths()[0] if path is None else path))


def best_state(path=None) -> str:
    """'missing', 'stale' or 'current' (as :func:`deasense.cli.commands.calibration_state`)."""
    src = _paths()[0] if path is None else Path(path)
    if not src.exists():
        return "missing"
    m = re.search(r"fingerprint: ([\w-]+)", src.read_text())
    return "current" if m and m.group(1) == fingerprint() else "stale"


def calibrated_point(task: dict) -> dict:
    """A :func:`deasense.cosim.sweep.run_sweep` point function: calibrate with the point's
    parameters on the Calibration.ssp beside the sweep's .ssp, then run the sweep's .ssp with
    that calibration.  Same record layout as :func:`deasense.cosim.sweep.run_point`."""
    import time
    from ..cosim.sweep import run_point
    t = time.perf_counter()
    params = dict(task["parameters"])
    cal = Path(task["ssp"]).with_name("Calibration.ssp")
    try:
        calib, _ = fit_calibration_for({k: v for k, v in params.items() if k.startswith("estimator.")
                                        or k.startswith("plant.")}, cal, master=task["master"])
    except Exception as exc:      # recorded like run_point's errors
        return {"status": "error", "error": f"calibration: {type(exc).__name__}: {exc}",
                "wall_s": time.perf_counter() - t}
    record = run_point(dict(task, parameters={**params, **calib}))
    record["wall_s"] = time.perf_counter() - t
    return record


def compare(seeds, names=None, stop_time=None):
    """Yield one line per (run, seed): RMS / peak of the paper and the best configuration (% of
    the stroke range) and the ratios best / paper (cores master)."""
    from ..cli.commands import SSP_DIR
    from ..cosim.experiments import VALIDATION
    from ..cosim.system import run_system
    from .accuracy import error_figures
    best = read_best()
    for seed in seeds:
        for name in names or VALIDATION:
            ssp = SSP_DIR / f"{name}.ssp"
            p = error_figures(run_system(ssp, parameters={"amplifier.seed": seed}, stop_time=stop_time))
            b = error_figures(run_system(ssp, parameters={**best, "amplifier.seed": seed},
                                         stop_time=stop_time))
            yield (f"{name:13s} seed {seed}: paper RMS {p.rms:.3f} peak {abs(p.peak):.3f} | best RMS "
                   f"{b.rms:.3f} peak {abs(b.peak):.3f} | ratio RMS {b.rms / p.rms:.3f} peak "
                   f"{abs(b.peak) / abs(p.peak):.3f}")


#: The options of docs/BEST.md's comparison table, each a set of estimator parameters on top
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
    "... + cf_comb_lag 0.8 ms, cf_anchor_noise 4.5e-13 F, cf_motion 0 (b against the comb) = best": CONFIG,
}


def options_table(options=None):
    """Yield one markdown row per option: its own calibration (fitted on the calibration run),
    then RMS / peak of the four validation runs with their shipped seeds, with and without the
    measurement noise (the noise-free pass keeps the calibration, as `deasense table` does)."""
    from ..cli.commands import NOISE_FREE, SSP_DIR
    from ..cosim.experiments import VALIDATION
    from ..cosim.system import run_system
    from .accuracy import error_figures
    for label, config in (options or OPTIONS).items():
        calib, summary = fit_calibration_for(config)
        params = {**config, **calib}
        cells = []
        for extra in ({}, NOISE_FREE):
            figs = [error_figures(run_system(SSP_DIR / f"{n}.ssp", parameters={**params, **extra}))
                    for n in VALIDATION]
            cells.append(" ".join(f"{e.rms:.2f}/{abs(e.peak):.2f}" for e in figs))
        yield f"| {label} | {cells[0]} | {cells[1]} | {summary['rms_um']:.2f} um |"


def main(argv=None) -> int:
    """`python -m deasense.analysis.best`: --write, --check, --compare SEEDS, --options."""
    ap = argparse.ArgumentParser(prog="python -m deasense.analysis.best", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--write", action="store_true", help="fit and write ssp/src/best.ssv")
    ap.add_argument("--check", action="store_true", help="exit 1 unless the shipped file is current")
    ap.add_argument("--compare", type=int, nargs="+", metavar="SEED",
                    help="the four validation runs (cores master, full length) with these noise "
                         "seeds for both configurations: figures and ratios best / paper")
    ap.add_argument("--options", action="store_true",
                    help="docs/BEST.md's comparison: each option calibrated on the calibration run, "
                         "the four validation runs (shipped seeds) with and without noise")
    args = ap.parse_args(argv)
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
    if args.write:
        path, values = write_best()
        print(f"wrote {path}: " + ", ".join(f"{k} = {v:.6g}" for k, v in values.items()))
        from ..cli.commands import FMU_DIR, SSP_DIR
        from ..cosim.packaging import pack_all
        pack_all(FMU_DIR, SSP_DIR)
        print(f"repacked the SSPs; {SSP_DIR / 'Best.ssv'} is its copy")
        return 0
    state = best_state()
    print(f"ssp/src/best.ssv is {state}")
    return 0 if state == "current" or not args.check else 1


if __name__ == "__main__":
    sys.exit(main())
