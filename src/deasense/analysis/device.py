"""The paper's device: the simulated bench whose errors are shaped like the paper's.

The default plant and amplifier are an ideal device: on it the paper's configuration has
Table IV errors 4-5 times smaller in RMS than the paper's, nearly all of it measurement
noise and filter delay.  ``paper_device.ssv`` among the sources (``ssp/PaperDevice.ssv``
after ``deasense build``) holds plant and amplifier parameters only, every mechanism a
parameter that is off by default (the user guide's "The paper's device" argues each value):

* the session drift of the capacitance-stroke map between the calibration run and the
  validation runs recorded after it (``plant.drift_c0``, ``plant.drift_cs``,
  ``plant.drift_tau``; each experiment binds its ``plant.session_start``);
* the capacitance following the film's viscoelastic state (``plant.c_visco``);
* the measurement noise of the paper's current and voltage channels
  (``amplifier.i_noise``, ``amplifier.v_noise``).

Each configuration is calibrated on that device's own calibration run, never on a
validation run, and the fit is shipped with a fingerprint like ``calibration.ssv``:
``paper_device_calibration.ssv`` for the paper configuration (``ssp/PaperDeviceCalibration.ssv``)
and ``paper_device_best.ssv`` for :data:`BEST_CONFIG` (``ssp/PaperDeviceBest.ssv``, estimator
parameters only, its calibration included)::

    deasense calibrate --device paper [--config best]
    deasense table --device paper [--config best]
"""
from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

from ..cosim import project as projects
from ..cosim import ssp as sspfile
from ..cosim.packaging import SHIPPED_SETS
from .best import CHAIN_CONFIG
from .best import fit_calibration_for, write_estimator_set
from .calibration import calibration_fingerprint

#: the devices `deasense table --device` knows
DEVICES = ("ideal", "paper")

#: source file names (``deasense build`` copies them to ssp/ under the names in SHIPPED)
DEVICE_FILE = "paper_device.ssv"
CALIBRATION_FILE = "paper_device_calibration.ssv"
BEST_FILE = "paper_device_best.ssv"
SHIPPED = {k: v for k, v in SHIPPED_SETS.items() if k != "best.ssv"}

#: The best configuration on the paper device: the ideal device's best self-sensing chain
#: (:data:`deasense.analysis.best.CHAIN_CONFIG`: its best configuration without the stroke
#: observer, whose identified model misplaces this device's snap-throughs) with the paper's cubic instead of the physics map
#: of the cone (the drifted map is no longer the cone's; measured, the cubic is the better
#: of the two on every run) and the viscoelastic-aware map (``visco_tau`` > 0: the device's C
#: relaxes with the film; its calibration identifies visco_k and visco_tau) and the drift
#: tracker (``drift_track`` = 1: the session drift re-anchored on the membrane's mechanics,
#: identified on the calibration run), calibrated on the paper device's calibration run.
BEST_CONFIG = {**CHAIN_CONFIG, "estimator.calib_map": 0, "estimator.visco_tau": 0.05,
               "estimator.drift_track": 1}

#: what each configuration's calibration file is
FILES = {"paper": CALIBRATION_FILE, "best": BEST_FILE}


class DeviceError(ValueError):
    """A device file that is missing or names what a device may not hold."""


def read_device(project: projects.Project | None = None, path=None) -> dict:
    """The ``component.variable`` values of the paper device: plant and amplifier parameters
    only (anything else is refused with the file and the parameter named)."""
    project = project or projects.current()
    src = project.source(DEVICE_FILE) if path is None else Path(path)
    if not src.exists():
        raise DeviceError(f"{project.display(src)}: the paper device file does not exist")
    values = dict(sspfile.read_ssv(src))
    for name in values:
        if not name.startswith(("plant.", "amplifier.")):
            raise DeviceError(f"{project.display(src)}: parameter {name!r} is not a plant or "
                              "amplifier parameter (a device file holds the device only)")
    return values


def _digest(values: dict) -> str:
    return hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()[:12]


def config_of(config: str) -> dict:
    """The estimator options of ``config`` (``"paper"``: none, the SSPs' defaults)."""
    if config not in FILES:
        raise ValueError(f"config = {config!r}: one of {', '.join(FILES)}")
    return {} if config == "paper" else dict(BEST_CONFIG)


def fingerprint(config: str = "paper", project: projects.Project | None = None) -> str:
    """What a device calibration depends on: the calibration run and the FMUs' cores, the
    device's values and the configuration's options."""
    project = project or projects.current()
    return (f"{calibration_fingerprint(project)}-{_digest(read_device(project))}-"
            f"{_digest(config_of(config))}")


def calibration_state(config: str = "paper", project: projects.Project | None = None) -> str:
    """``"missing"``, ``"stale"`` or ``"current"``: the shipped device calibration of ``config``."""
    project = project or projects.current()
    src = project.source(FILES[config])
    if not src.exists():
        return "missing"
    m = re.search(r"fingerprint: ([\w-]+)", src.read_text())
    return "current" if m and m.group(1) == fingerprint(config, project) else "stale"


def write_calibration(config: str = "paper", project: projects.Project | None = None,
                      path=None) -> tuple[Path, dict]:
    """Run the calibration experiment on the paper device with ``config``, fit the map the
    configuration selects and write the configuration's file (estimator parameters only:
    the options and the fit).  Returns (path, values)."""
    project = project or projects.current()
    device = read_device(project)
    options = config_of(config)
    calib, summary = fit_calibration_for({**device, **options}, project=project)
    values = {**options, **calib}
    name = "PaperDeviceCalibration" if config == "paper" else "PaperDeviceBest"
    what = ("the paper configuration's calibration" if config == "paper" else
            "the best configuration for the paper device, options and calibration")
    comment = (f"Written by `deasense calibrate` with the device option paper"
               f"{' and the config option best' if config == 'best' else ''}: {what}, fitted on "
               f"the Calibration run of the paper device (PaperDevice.ssv) only ({summary['samples']} "
               f"samples after the settling time; fit residual RMS {summary['rms_um']:.2f} um, max "
               f"{summary['max_um']:.2f} um). Apply together with PaperDevice.ssv on top of a "
               f"validation .ssp. Do not edit by hand. fingerprint: {fingerprint(config, project)}")
    target = project.local_sources / FILES[config] if path is None else Path(path)
    write_estimator_set(target, name, values, comment)
    return target, values


def read_calibration(config: str = "paper", project: projects.Project | None = None) -> dict:
    """The ``estimator.*`` values of a configuration's device calibration file."""
    project = project or projects.current()
    return dict(sspfile.read_ssv(project.source(FILES[config])))


def run_parameters(config: str = "paper", project: projects.Project | None = None) -> dict:
    """Everything a validation run of the paper device binds on top of its .ssp: the device
    and the configuration's estimator values (options and calibration)."""
    project = project or projects.current()
    return {**read_device(project), **read_calibration(config, project)}


#: The paper device's mechanisms (``component.variable`` names): switching one off puts its
#: parameters back to their defaults (the ideal device's values).
MECHANISMS = {
    "drift": ("session drift of the C-stroke map", ("plant.drift_c0", "plant.drift_cs")),
    "visco": ("C following the viscoelastic state", ("plant.c_visco",)),
    "noise": ("low noise of the paper's channels (the default noise instead)", ("amplifier.i_noise", "amplifier.v_noise")),
}

#: report rows of :func:`ablation`
ABLATION_TITLES = {"paper_device": "the paper device",
                   **{f"paper_device_no_{k}": f"the paper device without the {t}"
                      for k, (t, _) in MECHANISMS.items()}}


def ablation(device: dict) -> dict:
    """``{key: parameters}``: the device, then the device with each mechanism switched off
    (its parameters left out, so the runs take the defaults)."""
    out = {"paper_device": dict(device)}
    for key, (_, names) in MECHANISMS.items():
        out[f"paper_device_no_{key}"] = {k: v for k, v in device.items() if k not in names}
    return out


#: the paper device's targets per run: RMS and peak within these factors of the paper's,
#: |mean| at most MEAN_LIMIT points of the stroke, peak/RMS at most SHAPE_LIMIT
RATIO_RANGE = (0.7, 1.4)
MEAN_LIMIT = 0.7
SHAPE_LIMIT = 2.0


def paper_criteria(rows: dict, paper: dict) -> dict:
    """Per run: the ratios to the paper's Table IV and whether the device reproduces it.
    ``rows``: run -> {"mean", "rms", "peak"} [%]; ``paper``: run -> (mean, RMS, peak)."""
    lo, hi = RATIO_RANGE
    out = {}
    for name, (pm, pr, pp) in paper.items():
        r = rows[name]
        rms_ratio, peak_ratio = r["rms"] / pr, abs(r["peak"]) / pp
        shape = abs(r["peak"]) / r["rms"]
        out[name] = {"rms_ratio": rms_ratio, "peak_ratio": peak_ratio, "peak_over_rms": shape,
                     "mean": r["mean"],
                     "ok": bool(lo <= rms_ratio <= hi and lo <= peak_ratio <= hi
                                and abs(r["mean"]) <= MEAN_LIMIT and shape <= SHAPE_LIMIT)}
    return out


__all__ = ["MECHANISMS", "ABLATION_TITLES", "ablation", "paper_criteria", "RATIO_RANGE",
           "MEAN_LIMIT", "SHAPE_LIMIT", "DEVICES", "DEVICE_FILE", "CALIBRATION_FILE", "BEST_FILE", "SHIPPED", "BEST_CONFIG",
           "DeviceError", "read_device", "fingerprint", "calibration_state", "write_calibration",
           "read_calibration", "run_parameters", "config_of"]
