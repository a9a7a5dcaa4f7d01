"""
The estimator FMU on recorded voltage and current
=================================================

The estimator is an FMU like any other: here :func:`fmpy.simulate_fmu` feeds it a recorded
voltage and current (``fmus/SelfSensingEstimator_input.csv``, written by the build: a series
RC of 0.12 nF and 1.6 MOhm driven with a bias and the 100 V, 1 kHz sensing sine, sampled at
20 kHz). No SSP and no other FMU: the same works with measurements from a real bench.
"""
import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from fmpy import simulate_fmu
from fmpy.util import read_csv

root = Path(os.environ.get("DEASENSE_ROOT", "."))
fmu = root / "fmus" / "SelfSensingEstimator.fmu"
signals = read_csv(str(root / "fmus" / "SelfSensingEstimator_input.csv"))
res = simulate_fmu(str(fmu), input=signals, step_size=5e-5, output_interval=5e-5,
                   output=["C_hat", "C_raw", "Rs_hat", "excited"])
print(f"C_hat -> {res['C_hat'][-1] * 1e9:.4f} nF, Rs_hat -> {res['Rs_hat'][-1] / 1e6:.3f} MOhm "
      "(model 2, forward Euler: its known small bias on sampled continuous data)")

# %%
# The raw RLS estimate carries a ripple at the sensing frequency; the comb filter (29)
# removes it.
fig, ax = plt.subplots(2, 1, sharex=True, figsize=(7, 4.5), layout="constrained")
ax[0].plot(signals["time"], signals["v"], lw=0.6)
ax[0].set_ylabel("v [V]")
ax[1].plot(res["time"], res["C_raw"] * 1e12, lw=0.5, label="C_raw")
ax[1].plot(res["time"], res["C_hat"] * 1e12, lw=1.5, label="C_hat (after the comb)")
ax[1].axhline(120, color="k", ls=":", lw=0.8, label="true C")
ax[1].set_ylim(100, 140)
ax[1].set_ylabel("C [pF]")
ax[1].set_xlabel("time [s]")
ax[1].legend(loc="lower right")
plt.show()
