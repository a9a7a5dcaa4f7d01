"""
A sweep of the estimator's forgetting factor
============================================

:func:`~deasense.cosim.sweep.run_sweep` runs a grid of parameter values on Dask (here a
local cluster of two one-thread worker processes) and records, per point, the Table IV
figures of the self-sensed stroke. Three values of the RLS forgetting factor ``mu``
(eq. (13); the paper's Table I uses 0.7) on 1.5 s of the 0.5 Hz sine (its first rise), on
the in-process cores (bit-identical to the FMUs, about three times faster). The paper's
runs are 10-20 s; a short run is one noise realisation of one snap-through.
"""
import os
import tempfile
import warnings
from pathlib import Path

import matplotlib.pyplot as plt

from deasense.analysis.accuracy import SETTLE_TIME, sweep_figures
from deasense.cosim.sweep import parse_grid, run_sweep

# the dashboard moves to another port when 8787 is taken, and says so
warnings.filterwarnings("ignore", message="Port 8787 is already in use")
root = Path(os.environ.get("DEASENSE_ROOT", "."))

# Dask's workers are new processes that import this script again: the sweep runs only in
# the process that was started, never on import.
if __name__ == "__main__":
    out = Path(tempfile.mkdtemp(prefix="deasense-sweep-"))
    grid = [parse_grid("estimator.mu=0.6,0.7,0.8")]
    # each point is scored by the Table IV figures after the 50 ms settling time
    s = run_sweep(root / "ssp" / "Sine0p5Hz.ssp", grid, out=out, stop_time=1.5,
                  metrics=sweep_figures, settle_time=SETTLE_TIME,
                  master="cores", workers=2, progress=False)
    for row in s.rows:
        print(f"mu = {row['estimator.mu']}: RMS {row['rms']:.2f} %, "
              f"peak {row['peak']:.2f} % of {row['stroke_mm']:.2f} mm ({row['status']})")

# %%
# Table I's 0.7 has the lowest peak here: a shorter memory (0.6) lets more noise through, a
# longer one (0.8) lags more in the snap-through. One short run per point is one noise
# realisation; the RMS hardly moves.
if __name__ == "__main__":
    fig, ax = plt.subplots(figsize=(6, 3.5), layout="constrained")
    mu = s.column("estimator.mu")
    ax.plot(mu, s.column("rms"), "o-", label="RMS")
    ax.plot(mu, s.column("peak"), "s-", label="peak")
    ax.set_xlabel("estimator.mu")
    ax.set_ylabel("error [% of the stroke range]")
    ax.legend()
    plt.show()
