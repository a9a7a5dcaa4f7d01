#!/usr/bin/env python3
"""Run every benchmark of this folder, one after the other (`make bench`)."""
import subprocess
import sys
from pathlib import Path

here = Path(__file__).resolve().parent
status = 0
for script in sorted(here.glob("bench_*.py")):
    print(f"== {script.name}", flush=True)
    status |= subprocess.run([sys.executable, str(script)], cwd=here.parent).returncode
sys.exit(status)
