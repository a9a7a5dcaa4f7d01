#!/usr/bin/env python3
"""Run every benchmark of this folder, one after the other (`make bench`).

``--short`` (or ``DEASENSE_BENCH_SHORT=1``) runs each in its short mode (benchmarks/common.py).
"""
import subprocess
import sys
from pathlib import Path

here = Path(__file__).resolve().parent
status = 0
for script in sorted(here.glob("bench_*.py")):
    print(f"== {script.name}", flush=True)
    status |= subprocess.run([sys.executable, str(script), *sys.argv[1:]], cwd=here.parent).returncode
sys.exit(status)
