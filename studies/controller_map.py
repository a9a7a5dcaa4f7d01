#!/usr/bin/env python3
"""Print or rewrite :mod:`deasense.core.controller.static_map`, the position controller's
static map, from the plant core's statics (:mod:`deasense.analysis.controller_map`).

    python studies/controller_map.py           # print the module text
    python studies/controller_map.py --write   # rewrite static_map.py (in the checkout)
"""
from __future__ import annotations

import argparse
import sys

from deasense.analysis.controller_map import TARGET, module_text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--write", action="store_true", help=f"rewrite {TARGET.name}")
    args = ap.parse_args(argv)
    text = module_text()
    if args.write:
        TARGET.write_text(text)
        print(f"wrote {TARGET}")
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
