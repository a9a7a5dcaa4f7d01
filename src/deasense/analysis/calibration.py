"""The calibration workflow of Sec. IV.B: run the calibration experiment, fit the paper's
cubic d_hat(C_hat) against the plant's stroke, write ``calibration.ssv`` with a fingerprint.

The fingerprint hashes what the fit depends on: the calibration run's SSD with its bindings
and the modules the FMUs that run it carry, as built (editing a plot, the CLI or the runner
changes nothing inside an FMU and so leaves the calibration current).  Only the FMUs the
calibration SSD uses count: the position controller is not in that run.
:func:`calibration_state` compares a calibration file's fingerprint with the FMUs of a
project folder (:mod:`deasense.cosim.project`).
"""
from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np

from ..files import atomic_write
from ..core.estimator import SelfSensingEstimatorCore
from ..core.estimator.calibration import polynomial
from ..cosim import project as projects
from ..cosim import ssp as sspfile
from ..cosim.masters import simulate
from ..cosim.packaging import compose_ssd, fmus_of, pack
from ..fmu.contents import fmu_sources
from ..fmu.table import FMUS
from .accuracy import SETTLE_TIME
from .calibration_fit import fit_calibration
from .layout import OUTPUT_INTERVAL, decimation, save_result
from .plots import plot_calibration

#: the file name of the paper configuration's calibration among the sources
CALIBRATION_FILE = "calibration.ssv"


def calibration_fingerprint(project: projects.Project | None = None) -> str:
    """Hash of the calibration run (SSD with its bindings) and the modules its FMUs carry."""
    project = project or projects.current()
    ssd = compose_ssd("Calibration", project)[0]
    h = hashlib.sha256(ssd)
    for name in fmus_of(ssd):
        for rel, data in sorted(fmu_sources(project.fmu_dir / f"{name}.fmu").items()):
            h.update(rel.encode())
            h.update(data)
    return h.hexdigest()[:16]


def calibration_state(project: projects.Project | None = None) -> str:
    """``"missing"``, ``"stale"`` or ``"current"``: the project's calibration against its FMUs."""
    project = project or projects.current()
    path = project.source(CALIBRATION_FILE)
    if not path.exists():
        return "missing"
    if not all((project.fmu_dir / f"{spec.name}.fmu").exists() for spec in FMUS):
        return "stale"
    m = re.search(r"fingerprint: (\w+)", path.read_text())
    return "current" if m and m.group(1) == calibration_fingerprint(project) else "stale"


def calibrate(out: Path, project: projects.Project | None = None, progress=True, master="runner",
              every=None, csv=False):
    """Run the calibration experiment, fit d_hat(C_hat) against the plant's stroke and write
    the project's ``calibration.ssv``; ``out`` gets calibration_fit.png and the run's data
    (Calibration_uncalibrated.npz).  Returns (fit, result)."""
    project = project or projects.current()
    pack("Calibration", project)
    result = simulate(project.ssp("Calibration"), master, progress=progress)
    keep = result.time >= result.time[0] + SETTLE_TIME
    c_hat, d = result["estimator.C_hat"][keep], result["plant.d"][keep]
    fit = fit_calibration(c_hat, d)
    values = {f"estimator.{k}": v for k, v in fit.items()}
    specs = {f"estimator.{p.name}": p for p in SelfSensingEstimatorCore.PARAMETERS}
    text = sspfile.to_bytes(sspfile.parameter_set_element("calibration", values, specs)).decode()
    coef = [fit[k] for k in ("c_ref", "calib_a0", "calib_a1", "calib_a2", "calib_a3")]
    resid = np.array([polynomial(c, *coef) for c in c_hat]) - d
    header = (f"<!-- Written by `deasense calibrate` from the Calibration run (0.5 Hz unipolar sine, "
              f"Sec. IV.B): third-order least-squares fit of the plant stroke d against C_hat, "
              f"{c_hat.size} samples after {SETTLE_TIME} s; fit residual RMS "
              f"{np.sqrt(np.mean(resid ** 2)) * 1e6:.2f} um, max {np.max(np.abs(resid)) * 1e6:.2f} um. "
              f"Do not edit by hand. fingerprint: {calibration_fingerprint(project)} -->\n")
    text = text.replace("?>\n", "?>\n" + header, 1)
    target = project.local_sources / CALIBRATION_FILE
    target.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(target, text)
    out.mkdir(parents=True, exist_ok=True)
    poly = np.vectorize(lambda c: polynomial(c, *coef))
    plot_calibration(c_hat, d, poly, out / "calibration_fit.png", fit["c_ref"], kind="fit",
                     run="Calibration")
    h = result.meta["step_size"]
    save_result(result, out, "Calibration_uncalibrated", csv=csv,
                every=decimation(OUTPUT_INTERVAL if every is None else every, h))
    return fit, result


def calibration_check(result, path):
    """The bound polynomial on a validation run: its d_hat against the plant's stroke, and the
    residual in bins of the stroke (calibration_check.png)."""
    p = result.meta["parameters"]["estimator"]
    coef = [p[k] for k in ("c_ref", "calib_a0", "calib_a1", "calib_a2", "calib_a3")]
    keep = result.time >= result.time[0] + SETTLE_TIME
    poly = np.vectorize(lambda c: polynomial(c, *coef))
    seed = result.meta["parameters"].get("amplifier", {}).get("seed")
    run = "0.5 Hz validation run" + (f" (Sine0p5Hz, noise seed {seed})" if seed is not None else "")
    return plot_calibration(result["estimator.C_hat"][keep], result["plant.d"][keep], poly, path,
                            coef[0], kind="check", run=run)
