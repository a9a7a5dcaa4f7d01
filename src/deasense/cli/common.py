"""What the subcommands share: the output-interval option, the project folder, staleness."""
from __future__ import annotations

import sys

from .. import __version__
from ..analysis.layout import OUTPUT_INTERVAL
from ..cosim import project as projects
from ..fmu.contents import fmus_are_current


def interval_option(parser):
    """``--output-interval SECONDS``: the rows kept in the saved data."""
    parser.add_argument("--output-interval", type=float, default=None, metavar="SECONDS",
                        help=f"time between the rows of the saved data, a multiple of the step "
                             f"(default {OUTPUT_INTERVAL * 1e3:g} ms; 0: every step)")


def results_options(parser, folder: str):
    """``--out``, ``--csv``, ``--output-interval`` and ``--quiet`` of a command that writes its
    data into ``<out>/<folder>/``."""
    parser.add_argument("--out", default="results",
                        help=f"results folder; files in <out>/{folder}/ (default results/)")
    parser.add_argument("--csv", action="store_true", help="write CSV beside the NPZ")
    interval_option(parser)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def project() -> projects.Project:
    """The project folder of this command (``--root``, ``$DEASENSE_ROOT``, the current folder)."""
    return projects.current()


def warn_if_fmus_stale(proj: projects.Project) -> None:
    """A line on stderr when the FMUs are missing or do not carry the installed package."""
    if not fmus_are_current(proj.fmu_dir):
        print(f"warning: {proj.display(proj.fmu_dir)}/ does not hold FMUs of the installed deasense "
              f"{__version__}; run `deasense build` (the runs below use the "
              "FMUs as they are)", file=sys.stderr)
