"""``deasense build``: the FMUs (FMI 2.0 and 3.0) and the SSPs of the installed package into a
project folder (:func:`deasense.cosim.build.build_project`).

    deasense build                  # ./fmus/, ./fmus/fmi3/, ./ssp/
    deasense build --out mydea      # mydea/fmus/, mydea/ssp/
"""
from __future__ import annotations

from ..cosim.build import build_project
from ..fmu.table import BY_NAME
from .common import project
from .overrides import UsageError


def add_parser(sub):
    """Register ``deasense build``."""
    b = sub.add_parser("build", help="build the FMUs (fmus/, fmus/fmi3/) and the SSPs (ssp/) into "
                                     "a folder (default: the project folder)")
    b.add_argument("--out", metavar="DIR",
                   help="the folder to build into (default: the project folder, i.e. --root, "
                        "$DEASENSE_ROOT or the current folder)")
    b.add_argument("--fmus-only", action="store_true", help="build the FMUs only")
    b.add_argument("--ssp-only", action="store_true", help="pack the SSPs only (from the built FMUs)")
    b.add_argument("--no-fmi3", action="store_true", help="skip the FMI 3.0 builds")
    b.add_argument("names", nargs="*", metavar="NAME",
                   help=f"FMUs to build (default all: {', '.join(BY_NAME)}); with names only those "
                        "FMUs are built and no SSP is packed")
    b.set_defaults(func=cmd_build)
    return b


def cmd_build(args):
    """Build the folder."""
    if args.fmus_only and args.ssp_only:
        raise UsageError("--fmus-only and --ssp-only exclude each other")
    root = args.out if args.out else project().root
    build_project(root, fmus=not args.ssp_only, ssp=not args.fmus_only and not args.names,
                  fmi3=not args.no_fmi3, names=args.names or None)
    return 0
