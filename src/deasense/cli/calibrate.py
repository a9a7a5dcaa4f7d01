"""``deasense calibrate``: the calibration run, the fit, the project's ``calibration.ssv``
(or with ``--config best`` the best configuration's ``best.ssv``), the SSPs repacked."""
from __future__ import annotations

from pathlib import Path

from ..analysis.best import write_best
from ..analysis.device import DEVICES, SHIPPED, write_calibration
from ..analysis.calibration import CALIBRATION_FILE, calibrate
from ..analysis.layout import CALIBRATION_DIR
from ..cosim.packaging import pack_all
from .common import project, results_options, warn_if_fmus_stale


def add_parser(sub):
    """Register ``deasense calibrate``."""
    c = sub.add_parser("calibrate", help="run the calibration experiment and write the "
                                         "calibration (ssp/src/calibration.ssv)")
    results_options(c, "calibration")
    c.add_argument("--config", choices=("paper", "best"), default="paper",
                   help="best: fit the best configuration's own calibration on the calibration "
                        "run and write best.ssv instead")
    c.add_argument("--device", choices=DEVICES, default="ideal",
                   help="paper: fit on the paper device's calibration run (ssp/PaperDevice.ssv) "
                        "and write paper_device_calibration.ssv (with --config best: "
                        "paper_device_best.ssv)")
    c.set_defaults(func=cmd_calibrate)
    return c


def cmd_calibrate(args):
    """Fit and write the calibration, repack the SSPs."""
    proj = project()
    warn_if_fmus_stale(proj)
    if args.device == "paper":
        path, values = write_calibration(args.config, proj)
        pack_all(proj)
        print(f"{args.config} configuration on the paper device: " + ", ".join(
            f"{k} = {v:.6g}" for k, v in values.items()))
        print(f"wrote {proj.display(path)} and repacked the SSPs (ssp/{SHIPPED[path.name]} is its "
              "copy)")
        return 0
    if args.config == "best":
        path, values = write_best(project=proj)
        pack_all(proj)
        print("best configuration: " + ", ".join(f"{k} = {v:.6g}" for k, v in values.items()))
        print(f"wrote {proj.display(path)} and repacked the SSPs (ssp/Best.ssv is its copy)")
        return 0
    out = Path(args.out) / CALIBRATION_DIR
    fit, _ = calibrate(out, proj, progress=not args.quiet, every=args.output_interval, csv=args.csv)
    pack_all(proj)
    print("calibration: " + ", ".join(f"{k} = {v:.6g}" for k, v in fit.items()))
    print(f"wrote {proj.display(proj.local_sources / CALIBRATION_FILE)} and repacked the SSPs; "
          f"{out}/: calibration_fit.png, Calibration_uncalibrated.npz")
    return 0
