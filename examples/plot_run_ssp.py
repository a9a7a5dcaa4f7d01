"""
Run an SSP and plot it
======================

The paper's 0.5 Hz validation run (``ssp/Sine0p5Hz.ssp``: amplifier, plant and estimator at a
50 us communication step) on the project's own master, shortened to 1.5 s. The self-sensed
stroke ``estimator.d_hat`` is compared with the plant's true stroke ``plant.d``, from the
co-simulation output only, as Table IV does.
"""
import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from deasense.cosim.runner import run_ssp

# where `make fmus` (checkout) or `deasense build` (pip install) wrote fmus/ and ssp/
root = Path(os.environ.get("DEASENSE_ROOT", "."))
r = run_ssp(root / "ssp" / "Sine0p5Hz.ssp", stop_time=1.5, output_interval=2.5e-4)

t, d, d_hat = r.time, r["plant.d"], r["estimator.d_hat"]
settled = t >= 0.05  # the estimator settles in the first 50 ms (left out, as in Table IV)
err = d_hat[settled] - d[settled]
stroke = np.ptp(d[settled])
print(f"{len(t)} rows; stroke range {stroke * 1e3:.2f} mm; "
      f"error RMS {np.sqrt(np.mean(err**2)) / stroke * 100:.2f} %, "
      f"peak {np.max(np.abs(err)) / stroke * 100:.2f} % of the stroke range")

# %%
# The voltage the amplifier applies (actuation plus the 100 V, 1 kHz sensing injection),
# the two strokes, and the self-sensing error.
fig, ax = plt.subplots(3, 1, sharex=True, figsize=(7, 6), layout="constrained")
ax[0].plot(t, r["amplifier.v_out"], lw=0.3, color="0.4")
ax[0].set_ylabel("v_out [V]")
ax[1].plot(t, d * 1e3, "k", lw=2, label="d (plant)")
ax[1].plot(t, d_hat * 1e3, "r", lw=0.8, label="d_hat (self-sensed)")
ax[1].set_ylabel("stroke [mm]")
ax[1].legend(loc="lower right")
ax[2].plot(t[settled], err * 1e6, lw=0.6)
ax[2].set_ylabel("d_hat - d [um]")
ax[2].set_xlabel("time [s]")
plt.show()
