"""The error budget's figure: the budget per run and source, the delay/noise trade-off
against the bound, and the noise floor along the stroke (``budget.png``)."""
from __future__ import annotations

import numpy as np

from ..files import atomic_path
from .accuracy import SETTLE_TIME
from .cramer_rao import CONE_WIDTH, crb_closed_form, effective_noise, stroke_sensitivity
from .error_budget import TRADEOFF_PERIODS, figures


def plot(budgets, trade, model, peaks_paper, fixed, path):
    """results/budget/budget.png: each run's errors and its peak, the trade-off, the noise floor."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = list(budgets)
    fig, axes = plt.subplots(len(names) + 1, 2, figsize=(13, 3.0 * (len(names) + 1)))
    for row, name in enumerate(names):
        rb = budgets[name]
        ax = axes[row, 0]
        t = rb.t
        ax.plot(t, rb.err["both"], lw=0.3, color="0.6", label="(d) both noises")
        ax.plot(t, rb.err["none"], lw=0.6, color="C0", label="(a) noise-free")
        ax.plot(t, rb.err["calibration"], lw=0.8, color="C2", label="(e) calibration")
        _, _, pk, k = figures(rb.err["both"], rb.keep)
        ax.axvline(t[k], color="C3", lw=0.8, ls=":")
        ax.set_xlim(t[0] + SETTLE_TIME, t[-1])
        lim = 1.1 * np.max(np.abs(rb.err["both"][rb.keep]))
        ax.set_ylim(-lim, lim)
        ax.set_ylabel("error [% stroke]")
        ax.set_title(f"{name}: peak {abs(pk):.2f} % at t = {t[k]:.3f} s (dotted)", fontsize=9)
        if row == 0:
            ax.legend(fontsize=7, loc="upper right", ncol=3)
        ax2 = axes[row, 1]
        lo, hi = t[k] - 0.06, t[k] + 0.06
        z = (t >= lo) & (t <= hi)
        ax2.plot(t[z], rb.err["both"][z], lw=0.6, color="0.5", label="(d)")
        ax2.plot(t[z], rb.err["none"][z], lw=1.0, color="C0", label="(a)")
        ax2.plot(t[z], rb.err["delay"][z], lw=1.0, color="C1", ls="--", label="(f) pure delay")
        ax2.plot(t[z], rb.noise_err["both"][z], lw=0.6, color="C3", alpha=0.7, label="noise part (d)-(a)")
        ax3 = ax2.twinx()
        ax3.plot(t[z], rb.vel[z] * 1e3, lw=0.8, color="k", alpha=0.4)
        ax3.set_ylabel("velocity [mm/s]", fontsize=8)
        ax2.set_title(f"{name}: around the peak (grey line: stroke velocity)", fontsize=9)
        ax2.set_ylabel("error [% stroke]")
        if row == 0:
            ax2.legend(fontsize=7, loc="lower left", ncol=2)
    ax = axes[-1, 0]
    for j, name in enumerate(names):
        T = [p * 20 * budgets[name].h * 1e3 for p in TRADEOFF_PERIODS]
        ax.plot(T, [abs(trade[name][p][0][2]) for p in TRADEOFF_PERIODS], "o-", color=f"C{j}", label=name)
        ax.plot(T, [model[name]["average"][p][1] for p in TRADEOFF_PERIODS], "--", color=f"C{j}", alpha=0.7)
        ax.plot(T, [model[name]["predict"][p][1] for p in TRADEOFF_PERIODS], "-.", color=f"C{j}", alpha=0.7)
        ax.axhline(0.5 * peaks_paper[name], color=f"C{j}", lw=0.8, ls=":")
    ax.set_xlabel("window T [ms] (delay ~ T/2 for the average class)")
    ax.set_ylabel("peak error [% stroke]")
    ax.set_xlim(0, 12.5)
    ax.set_ylim(0, 6)
    ax.set_title("peak vs window: window estimator (o-), CRB model average (--) / predict (-.),"
                 " target 0.5 x paper (:)", fontsize=8)
    ax.legend(fontsize=7)
    ax = axes[-1, 1]
    dd = np.linspace(2.2e-3, 5.8e-3, 100)
    rb = budgets[names[0]]
    # Rs along the stroke: the median over 0.1 mm bins of the run (Rs is hysteretic in d)
    edges = np.arange(2.2e-3, 5.9e-3, 1e-4)
    idx = np.digitize(rb.d, edges)
    cen, med = [], []
    for b in range(1, edges.size):
        sel = idx == b
        if sel.any():
            cen.append(0.5 * (edges[b - 1] + edges[b]))
            med.append(np.median(rb.Rs[sel]))
    Rs_of_d = np.interp(dd, cen, med)
    C0 = float(np.median(rb.C / (1.0 + (rb.d / CONE_WIDTH) ** 2)))
    Cd = C0 * (1 + (dd / CONE_WIDTH) ** 2)
    sv = effective_noise(0.3, -3000.0, 3000.0, 16)
    si = effective_noise(0.2e-6, -200e-6, 200e-6, 16)
    n_d = 2.0 * rb.filter_lag + 1.0
    for n, ls, lab in ((20, "-", "N = 20 (1 ms)"), (n_d, ":", f"N = {n_d:.1f} (the paper's delay)"),
                       (80, "--", "N = 80 (4 ms)")):
        rel = crb_closed_form(Cd, Rs_of_d, 1000.0, 100.0, sv, si, n)[0]
        ax.plot(dd * 1e3, rel * stroke_sensitivity(dd) * 1e6, ls, color="C0", label=f"CRB stroke std, {lab}")
    ax.plot([f["d"] * 1e3 for f in fixed], [f["rel_hat"] * stroke_sensitivity(f["d"]) * 1e6 for f in fixed],
            "s", color="C3", label="paper estimator (fixed stroke)")
    ax.set_xlabel("stroke d [mm]")
    ax.set_ylabel("std of d_hat [um]")
    ax.set_ylim(0, None)
    ax.legend(fontsize=7)
    ax.set_title("noise floor along the stroke", fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
