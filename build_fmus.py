#!/usr/bin/env python3
"""Build the FMUs into fmus/ (FMI 2.0; FMI 3.0 in fmus/fmi3/) and pack the .ssp archives into
ssp/, in this checkout: the same as ``deasense build`` (:func:`deasense.cosim.build.build_project`).

    python build_fmus.py            # FMUs + all SSPs
    python build_fmus.py --fmus     # FMUs only
    python build_fmus.py --ssp      # SSPs only (from the FMUs already in fmus/)
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT / "src"))

from deasense.cli import main  # noqa: E402

if __name__ == "__main__":
    args = ["--root", str(ROOT), "build"]
    for flag in sys.argv[1:]:
        args.append({"--fmus": "--fmus-only", "--ssp": "--ssp-only"}.get(flag, flag))
    sys.exit(main(args))
