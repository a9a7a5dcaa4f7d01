"""Peak resident memory of long runs: output interval and streaming keep it flat.

Run: ``python benchmarks/bench_memory.py [--runner-600] [--short]``.
Each run is a fresh process (``resource.getrusage(RUSAGE_SELF).ru_maxrss``), so the
figures are the peak of that run alone.  Printed: peak RSS of 5 s, 60 s and 600 s runs
of ssp/Sine0p5Hz.ssp on the cores master at a 1 ms output interval, in memory and
streamed to .npz; the runner (FMUs through fmpy) for 5 s and 60 s (600 s with
``--runner-600``: ~7 min); and, for scale, a 5 s run at every step as before the output
interval existed (4.8 MB per simulated second of recorded rows).  The ratio against the
5 s run of the same configuration is the figure to read (machines differ).  The short mode
runs 0.1 s and 0.4 s instead (the ratio then mostly shows the imports) and leaves out the
every-step run.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
SSP = os.path.join(ROOT, "ssp", "Sine0p5Hz.ssp")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import SHORT, argv  # noqa: E402

SCRIPT = r"""
import resource, sys
master, stop, interval, stream = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4]
kw = {} if interval == "-" else {"output_interval": float(interval)}
if stream != "-":
    kw["stream_to"] = stream
if master == "cores":
    from deasense.cosim.system import run_system as run
else:
    from deasense.cosim.runner import run_ssp as run
r = run(sys.argv[5], stop_time=stop, **kw)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
"""


def peak_mb(master, stop, interval="1e-3", stream=False):
    with tempfile.TemporaryDirectory() as tmp:
        target = os.path.join(tmp, "rows.npz") if stream else "-"
        t = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", SCRIPT, master, str(stop), interval, target, SSP],
                             capture_output=True, text=True, check=True,
                             env=dict(os.environ, PYTHONPATH=os.path.join(ROOT, "src")))
        return float(out.stdout.split()[-1]), time.perf_counter() - t


def main(argv):
    rows = []
    configs = [("cores", "1e-3", False), ("cores", "1e-3", True), ("runner", "1e-3", False)]
    for master, interval, stream in configs:
        stops = (5.0, 60.0, 600.0) if master == "cores" or "--runner-600" in argv else (5.0, 60.0)
        if SHORT:
            stops = (0.1, 0.4)
        base = None
        for stop in stops:
            mb, wall = peak_mb(master, stop, interval, stream)
            base = mb if base is None else base
            label = f"{master:6s} {'streamed .npz' if stream else 'in memory':13s} dt = 1 ms"
            rows.append(f"{label}  {stop:6g} s: peak RSS {mb:7.1f} MB  ({mb - base:+6.1f} MB vs {stops[0]:g} s, "
                        f"ratio {mb / base:.3f}; {wall:.0f} s wall)")
            print(rows[-1], flush=True)
    if not SHORT:
        mb, wall = peak_mb("cores", 5.0, "-", False)
        print(f"cores  every step (old)     5 s: peak RSS {mb:7.1f} MB  ({wall:.0f} s wall)")


if __name__ == "__main__":
    main(argv())
