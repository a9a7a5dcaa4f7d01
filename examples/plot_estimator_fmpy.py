"""
The estimator FMU on recorded voltage and current
=================================================

The estimator is an FMU like any other: here :func:`fmpy.simulate_fmu` feeds it a recorded
voltage and current (``fmus/SelfSensingEstimator_input.csv``, written by the build: a series
RC of 0.12 nF and 1.6 MOhm driven with a bias and the 100 V, 1 kHz sensing sine, sampled at
20 kHz). No SSP and no other FMU: the same works with measurements from a real bench. The
estimator's parameters are start values like any FMU's; here the model.
"""
import os
from pathlib import Path

import matplotlib.pyplot as plt
from fmpy import simulate_fmu
from fmpy.util import read_csv

root = Path(os.environ.get("DEASENSE_ROOT", "."))
fmu = str(root / "fmus" / "SelfSensingEstimator.fmu")
signals = read_csv(str(root / "fmus" / "SelfSensingEstimator_input.csv"))
runs = {}
for model in (2, 5):  # the paper's RC model (20), and the prewarped trapezoidal RC model
    runs[model] = simulate_fmu(fmu, input=signals, step_size=5e-5, output_interval=5e-5,
                               start_values={"model": model}, output=["C_hat", "Rs_hat"])
    C, Rs = runs[model]["C_hat"][-1], runs[model]["Rs_hat"][-1]
    print(f"model {model}: C_hat {C * 1e12:.2f} pF ({(C / 0.12e-9 - 1) * 100:+.2f} %), "
          f"Rs_hat {Rs / 1e6:.3f} MOhm ({(Rs / 1.6e6 - 1) * 100:+.1f} %)")

# %%
# Both converge from their initial guess within about 2 ms. Model 2 (forward Euler) settles
# 0.8 % low in C and 13 % high in Rs: its known bias on sampled continuous data at 1 kHz (the
# calibration absorbs the C part in a real run); model 5 is unbiased at the sensing frequency.
fig, ax = plt.subplots(2, 1, sharex=True, figsize=(7, 4.5), layout="constrained")
ax[0].plot(signals["time"], signals["v"], lw=0.8)
ax[0].set_ylabel("v [V]")
for model, res in runs.items():
    ax[1].plot(res["time"], res["C_hat"] * 1e12, lw=1.2, label=f"C_hat, model {model}")
ax[1].axhline(120, color="k", ls=":", lw=0.8, label="true C")
ax[1].set_ylim(115, 123)
ax[1].set_xlim(0, 0.01)
ax[1].set_ylabel("C [pF]")
ax[1].set_xlabel("time [s]")
ax[1].legend(loc="lower right")
plt.show()
