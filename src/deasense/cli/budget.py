"""``deasense budget``: the error budget of the paper configuration against the Cramer-Rao
bound of C_hat (:mod:`deasense.analysis.error_budget`); ``<out>/budget.txt``, ``budget.png``."""
from __future__ import annotations

import os

from ..analysis.error_budget import run_budget
from ..analysis.error_budget_plots import plot
from ..cosim.experiments import VALIDATION
from ..cosim.project import current


def add_parser(sub):
    """Register ``deasense budget``."""
    b = sub.add_parser("budget", help="error budget of the paper configuration and the Cramer-Rao "
                                      "bound of C_hat; results in <out>/")
    b.add_argument("--ssp-dir", default=None,
                   help="folder of the packed .ssp files (default: the project's ssp/)")
    b.add_argument("--out", default=os.path.join("results", "budget"),
                   help="folder of budget.txt and budget.png (default results/budget/)")
    b.add_argument("--stop-time", type=float, default=None,
                   help="shorten every validation run (default: the full runs)")
    b.add_argument("--runs", nargs="*", default=list(VALIDATION), choices=list(VALIDATION),
                   help="validation runs (default: all four)")
    b.set_defaults(func=cmd_budget)
    return b


def cmd_budget(args):
    """Run the budget, print the report, write the text and the figure."""
    ssp_dir = args.ssp_dir or str(current().ssp_dir)
    text, data = run_budget(args.out, ssp_dir, args.stop_time, args.runs)
    plot(*data, os.path.join(args.out, "budget.png"))
    print(text)
    print(f"wrote {os.path.join(args.out, 'budget.txt')} and budget.png")
    return 0
