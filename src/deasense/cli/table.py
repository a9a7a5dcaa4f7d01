"""``deasense table``: the main job: calibrate if needed, the paper's four validation runs,
Table IV beside the paper's (:func:`deasense.analysis.table.table_iv`); ``<out>/table/``
(``--device paper``: on the paper device, ``<out>/table_paper_device/``)."""
from __future__ import annotations

import sys
from pathlib import Path

from ..analysis.layout import TABLE_DIR
from ..analysis.device import DEVICES
from ..analysis.table import table_iv
from ..cosim.masters import MASTERS
from .common import project, results_options, warn_if_fmus_stale


def add_parser(sub):
    """Register ``deasense table``."""
    t = sub.add_parser("table", help="calibrate if needed, run the paper's runs, print Table IV; "
                                     "results in <out>/table/")
    results_options(t, "table")
    t.add_argument("--master", choices=MASTERS, default="runner",
                   help="the master of the validation runs (the noise-free pass runs on the cores)")
    t.add_argument("--recalibrate", action="store_true",
                   help="run the calibration experiment even when the calibration is current")
    t.add_argument("--no-noise-free", action="store_true",
                   help="skip the second table (the same runs without measurement noise)")
    t.add_argument("--jobs", type=int, metavar="N",
                   help="run the independent runs in N worker processes (default: all cores; "
                        "1: one after the other in this process); the output is the same")
    t.add_argument("--config", choices=("paper", "best"), default="paper",
                   help="best: also the best configuration (ssp/Best.ssv) on the same runs, its "
                        "Table IV beside the paper configuration's and the ratios")
    t.add_argument("--device", choices=DEVICES, default="ideal",
                   help="paper: every run on the paper device (ssp/PaperDevice.ssv), each "
                        "configuration calibrated on that device's calibration run when its "
                        "calibration is not current; results in <out>/table_paper_device/")
    t.set_defaults(func=cmd_table)
    return t


def cmd_table(args):
    """Run the main job and print Table IV."""
    proj = project()
    warn_if_fmus_stale(proj)
    folder = TABLE_DIR if args.device == "ideal" else f"{TABLE_DIR}_{args.device}_device"
    table_iv(Path(args.out) / folder, proj, master=args.master, jobs=args.jobs,
             recalibrate=args.recalibrate, noise_free=not args.no_noise_free, csv=args.csv,
             output_interval=args.output_interval, quiet=args.quiet, config=args.config,
             echo=print, note=lambda s: print(s, file=sys.stderr), device=args.device)
    return 0
