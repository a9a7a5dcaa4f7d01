"""The ``deasense`` command line: one thin module per subcommand, assembled here.

    deasense build [--out DIR]         # fmus/, fmus/fmi3/, ssp/ from the installed package
    deasense run ssp/Sweep0to2Hz.ssp [--stop-time T] [--set amplifier.seed=3] [--master cores]
    deasense calibrate                 # the calibration run, ssp/src/calibration.ssv
    deasense table                     # calibrate if needed, the four runs, Table IV
    deasense sweep SSP --grid comp.var=v1,v2 --out DIR
    deasense reproduce --out DIR       # the paper's Sec. IV regenerated
    deasense budget                    # the error budget against the Cramer-Rao bound
    deasense variables fmus/DEAPlant.fmu
    deasense plot results/runs/<run>/Sweep0to2Hz.npz d d_hat

Every command works in a project folder: ``--root DIR``, ``$DEASENSE_ROOT``, or the current
folder (the checkout for an editable install); ``deasense build`` makes one.
"""
from __future__ import annotations

import argparse
import sys
import zipfile

from .. import __version__
from ..core.errors import DeasenseError
from ..cosim import project as projects
from ..cosim.interrupt import Interrupted, watch
from ..files import FolderInUse
from ..cosim.runner import RunError
from . import budget, build, calibrate, plot, reproduce, run, sweep, table, variables
from .overrides import UsageError

#: the subcommands in the order of ``deasense --help``
COMMANDS = (build, run, calibrate, table, sweep, reproduce, budget, variables, plot)


def parser() -> argparse.ArgumentParser:
    """The argument parser of ``deasense`` with every subcommand."""
    ap = argparse.ArgumentParser(prog="deasense", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=f"deasense {__version__}")
    ap.add_argument("--root", metavar="DIR",
                    help="the project folder with fmus/ and ssp/ (default: $DEASENSE_ROOT, else the "
                         "current folder)")
    sub = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(sub)
    return ap


def main(argv=None) -> int:
    """Run ``deasense`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser().parse_args(argv)
    args.argv = argv
    if args.root is not None:
        projects.use_root(args.root)
    try:
        # SIGINT / SIGTERM only set a flag: the masters stop at their next communication point
        # (raising Interrupted); a signal that comes while no run is going stops the command
        # after the step it is in, which then has written its files whole
        with watch() as flag:
            status = args.func(args)
            if flag[0]:
                raise Interrupted(flag[0], what="after the command's last step",
                                  kept=["what it wrote above"])
        return status
    except Interrupted as exc:      # a master stopped at a communication point on SIGINT/SIGTERM
        print(f"deasense: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:       # Ctrl-C outside any run
        print("deasense: interrupted (SIGINT); nothing written", file=sys.stderr)
        return 130
    except FolderInUse as exc:
        print(f"deasense: {exc}", file=sys.stderr)
        return 1
    except (UsageError, RunError, DeasenseError, ValueError, zipfile.BadZipFile) as exc:
        print(f"deasense: {exc}", file=sys.stderr)
        return 1
    except FileNotFoundError as exc:
        name = exc.filename or str(exc)
        print(f"deasense: {name} does not exist ({exc.strerror or exc}); `deasense build` makes "
              f"the project folder {projects.current().root} (fmus/, ssp/)", file=sys.stderr)
        return 2
