"""The project's best self-sensing configuration and its own calibration.

:data:`CONFIG` holds the estimator options of the best configuration found (the best
configuration study in the docs: the options measured, the tuning, what bounds the result).
Its calibration is fitted on the calibration run only (``ssp/Calibration.ssp`` run with
``CONFIG``), never on a validation run, and the whole set is written as ``estimator.*``
parameters to the sources' ``best.ssv`` (shipped; ``deasense build`` copies it to
``ssp/Best.ssv``), which applies on top of every validation ``.ssp``::

    deasense calibrate --config best                 # refit and write best.ssv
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

import hashlib
import json
import re
import time
from pathlib import Path

import numpy as np

from ..files import atomic_write
from ..core.estimator import SelfSensingEstimatorCore
from ..core.estimator.filters import comb_length
from ..core.estimator.viscoelastic_map import warm_samples
from ..cosim import project as projects
from ..cosim import ssp as sspfile
from ..cosim.runner import run_ssp
from ..cosim.sweep import run_point
from ..cosim.system import run_system
from .accuracy import SETTLE_TIME
from .calibration import calibration_fingerprint
from .calibration_fit import calibration_map, fit_drift_tracker, fit_map, fit_stroke_observer

#: The best configuration (the best configuration study has the comparison behind it): the paper's Table I
#: regression form (mu 0.7, prefilter 250 us, comb M = 20), with
#:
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
#:   (cf_u0), a notch at f_e; chosen by the study's tuning;
#: * the physics calibration map of the cone (calib_map 1);
#: * the stroke observer (observer 1): an extended Kalman filter of the stroke on the
#:   membrane's mechanics identified on the calibration run, driven by the measured voltage
#:   and corrected by that map's stroke, its model trusted as a random acceleration of
#:   obs_rate^3 obs_noise^2 (15 1/s, 31.6 um: chosen on the two tuning runs), an innovation
#:   beyond 3 standard deviations handing over to the chain (obs_gate: a guard; on the ideal
#:   device it never acts).
CONFIG = {
    "estimator.model": 5,
    "estimator.mu": 0.7,
    "estimator.tau_f": 0.00025,
    "estimator.f_e": 1000.0,
    "estimator.tau_hp": 0.00159,
    "estimator.post_filter": 3,
    "estimator.kf_rate": 241.0,
    "estimator.kf_lead": 0.0008,
    "estimator.kf_rest_rate": 5.0,
    "estimator.kf_motion": 5.0,
    "estimator.kf_motion_tau": 0.005,
    "estimator.charge_fusion": 1,
    "estimator.cf_tau_l": 2.479,
    "estimator.cf_u0": 600.0,
    "estimator.cf_anchor_noise": 4.5e-13,
    "estimator.cf_motion": 0.0,
    "estimator.cf_leak_noise": 0.0001,
    "estimator.cf_rs_tau": 0.001,
    "estimator.cf_notch": 0.9,
    "estimator.calib_map": 1,
    "estimator.kf_motion_floor": 0.8,
    "estimator.cf_comb_lag": 0.0008,
    "estimator.observer": 1,
    "estimator.obs_rate": 15.0,
    "estimator.obs_noise": 3.16e-05,
    "estimator.obs_gate": 3.0,
    "estimator.obs_start": 0.01,
}

#: The best configuration's self-sensing chain: :data:`CONFIG` without the stroke observer,
#: whose model of the mechanics holds for the ideal device (on the paper device, where the
#: identified model puts the snap-through at another voltage than the device, it makes the
#: peaks worse, docs/BEST.md); the non-ideal devices' best configurations build on it.
CHAIN_CONFIG = {k: v for k, v in CONFIG.items()
                if k != "estimator.observer" and not k.startswith("estimator.obs_")}

#: The parameters a calibration fit writes.
CALIBRATION_KEYS = ("c_ref", "calib_a0", "calib_a1", "calib_a2", "calib_a3")
#: and, for a configuration with the viscoelastic-aware map (``estimator.visco_tau`` > 0), these
VISCO_KEYS = ("visco_k", "visco_tau")
#: and, with the drift tracker (``estimator.drift_track`` = 1), its identified mechanics
DRIFT_KEYS = ("drift_m", "drift_c", *(f"drift_r{j}" for j in range(6)), "drift_bv", "drift_d0",
              "drift_c_well", "drift_ridge")
#: and, with the stroke observer (``estimator.observer`` = 1), its identified mechanics
OBSERVER_KEYS = ("obs_m", "obs_c", *(f"obs_r{j}" for j in range(8)), "obs_bv", "obs_tau_v",
                 "obs_d0")


#: the file name of the best configuration among the sources
BEST_FILE = "best.ssv"


def fit_calibration_for(config: dict, calibration_ssp=None, master: str = "cores",
                        stop_time=None, project: projects.Project | None = None) -> tuple[dict, dict]:
    """Run the calibration experiment with ``config`` (``component.variable`` values) and fit
    the map its ``estimator.calib_map`` selects to (C_hat, d) after the settling time.
    Returns (``{"estimator.c_ref": ..., "estimator.calib_a0": ...}``, summary)."""
    if calibration_ssp is None:
        calibration_ssp = (project or projects.current()).ssp("Calibration")
    params = calibration_run_parameters(config)
    if master == "cores":
        result = run_system(calibration_ssp, parameters=params, stop_time=stop_time)
    else:
        result = run_ssp(calibration_ssp, parameters=params, stop_time=stop_time)
    fit, resid = fit_calibration_run(config, result)
    summary = {"samples": int(resid.size), "rms_um": float(np.sqrt(np.mean(resid ** 2)) * 1e6),
               "max_um": float(np.max(np.abs(resid)) * 1e6)}
    keys = (CALIBRATION_KEYS + (VISCO_KEYS if "visco_k" in fit else ())
            + (DRIFT_KEYS if "drift_m" in fit else ())
            + (OBSERVER_KEYS if "obs_m" in fit else ()))
    return {f"estimator.{k}": float(fit[k]) for k in keys}, summary


def calibration_run_parameters(config: dict) -> dict:
    """The parameters the calibration run of ``config`` runs with: the drift tracker and the
    stroke observer off (they change d_hat only, and their mechanics are identified on this
    run)."""
    off = {k: 0 for k in ("estimator.drift_track", "estimator.observer") if k in config}
    return {**config, **off}


def fit_calibration_run(config: dict, result) -> tuple[dict, np.ndarray]:
    """Fit the map ``config`` selects (``estimator.calib_map``; with ``estimator.visco_tau`` > 0
    of the static capacitance, visco_k and visco_tau identified too) to a recorded calibration
    run after the settling time; with the drift tracker or the stroke observer on, their
    mechanics identified on the same run.  Returns (the fitted estimator parameters, without the
    ``estimator.`` prefix; the residual d_hat - d [m] on the samples fitted)."""
    keep = result.time >= result.time[0] + SETTLE_TIME
    visco = float(config.get("estimator.visco_tau", 0.0)) > 0.0
    T_s = float(config.get("estimator.T_s", 50e-6))
    observer = bool(int(config.get("estimator.observer", 0)))
    if (visco or observer) and not np.allclose(np.diff(result.time[:3]), T_s, rtol=1e-6, atol=0.0):
        what = "viscoelastic-aware map" if visco else "stroke observer's mechanics"
        raise ValueError(f"the {what} is identified on every sample of the calibration run; it "
                         f"was recorded every {result.time[1] - result.time[0]!r} s")
    fit, c_map = fit_map(result["estimator.C_hat"], result["plant.d"], keep,
                         int(config.get("estimator.calib_map", 0)), visco, T_s)
    if int(config.get("estimator.drift_track", 0)):
        # the drift tracker's periods start with the first static capacitance (record index
        # 0 is the initial output, before the first step)
        defaults = {q.name: q.default for q in SelfSensingEstimatorCore.PARAMETERS}
        M = comb_length(T_s, float(config.get("estimator.f_e", defaults["f_e"])))
        fit.update(fit_drift_tracker(
            c_map, result["amplifier.v_meas"], result["plant.d"], keep, fit, T_s, M,
            float(config.get("estimator.drift_fc", defaults["drift_fc"])),
            float(config.get("estimator.drift_start", defaults["drift_start"])),
            warm_samples(T_s) + 1))
    if observer:
        fit.update(fit_stroke_observer(
            result["plant.d"], result["amplifier.v_meas"], result["amplifier.i_meas"],
            result["estimator.Rs_hat"], keep, fit, int(config.get("estimator.calib_map", 0)),
            T_s))
    return fit, calibration_map(fit)(c_map[keep]) - result["plant.d"][keep]


def config_digest(config: dict = CONFIG) -> str:
    """A short hash of a configuration (part of the shipped file's fingerprint)."""
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:12]


def fingerprint(config: dict = CONFIG, project: projects.Project | None = None) -> str:
    """What the shipped calibration of ``config`` depends on: the calibration run and the
    FMUs' cores (:func:`deasense.analysis.calibration.calibration_fingerprint`) and ``config``."""
    return f"{calibration_fingerprint(project)}-{config_digest(config)}"


def best_parameters(config: dict = CONFIG, **kw) -> tuple[dict, dict]:
    """``config`` with its own calibration: every ``estimator.*`` value of Best.ssv."""
    calib, summary = fit_calibration_for(config, **kw)
    return {**config, **calib}, summary


def write_best(path=None, config: dict = CONFIG,
               project: projects.Project | None = None) -> tuple[Path, dict]:
    """Fit the calibration of ``config`` on the calibration run and write the parameter set
    (default: the project's ``best.ssv``, :attr:`deasense.cosim.project.Project.local_sources`);
    returns (path, values)."""
    project = project or projects.current()
    src = project.local_sources / BEST_FILE if path is None else Path(path)
    values, summary = best_parameters(config, project=project)
    options = ", ".join(f"{k.split('.', 1)[1]} = {v!r}" for k, v in config.items())
    comment = (f"Written by deasense.analysis.best.write_best (`deasense calibrate` with the "
               f"config option best): the project's best self-sensing configuration ({options}) with its own "
               f"calibration, fitted on the Calibration run only ({summary['samples']} samples after "
               f"the settling time; fit residual RMS {summary['rms_um']:.2f} um, max "
               f"{summary['max_um']:.2f} um). Apply on top of any validation .ssp (ssp/Best.ssv, "
               f"copied there by deasense build). Do not edit by hand. fingerprint: "
               f"{fingerprint(config, project)}")
    write_estimator_set(src, "Best", values, comment)
    return src, values


def write_estimator_set(path, name: str, values: dict, comment: str) -> Path:
    """Write ``estimator.*`` ``values`` as the parameter set ``name`` with ``comment`` (one
    XML comment after the declaration: it holds the fingerprint) whole or not at all."""
    specs = {f"estimator.{p.name}": p for p in SelfSensingEstimatorCore.PARAMETERS}
    unknown = [k for k in values if k not in specs]
    if unknown:
        raise ValueError(f"{name} names unknown estimator parameters {unknown}")
    if "--" in comment:
        raise ValueError("an XML comment cannot hold '--'")
    text = sspfile.to_bytes(sspfile.parameter_set_element(name, values, specs)).decode()
    text = text.replace("?>\n", f"?>\n<!-- {comment} -->\n", 1)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, text)
    return path


def read_best(path=None, project: projects.Project | None = None) -> dict:
    """The ``estimator.*`` values of the best configuration (the project's ``best.ssv``)."""
    project = project or projects.current()
    return dict(sspfile.read_ssv(project.source(BEST_FILE) if path is None else path))


def best_state(path=None, project: projects.Project | None = None) -> str:
    """``"missing"``, ``"stale"`` or ``"current"`` (as
    :func:`deasense.analysis.calibration.calibration_state`)."""
    project = project or projects.current()
    src = project.source(BEST_FILE) if path is None else Path(path)
    if not src.exists():
        return "missing"
    m = re.search(r"fingerprint: ([\w-]+)", src.read_text())
    return "current" if m and m.group(1) == fingerprint(project=project) else "stale"


def calibrated_point(task: dict) -> dict:
    """A :func:`deasense.cosim.sweep.run_sweep` point function: calibrate with the point's
    parameters on the Calibration.ssp beside the sweep's .ssp, then run the sweep's .ssp with
    that calibration.  Same record layout as :func:`deasense.cosim.sweep.run_point`."""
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
