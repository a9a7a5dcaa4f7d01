"""The figure of a closed-loop run: reference, true and self-sensed stroke, voltage, error.

Separate from :mod:`deasense.analysis.plots` (the paper's Fig. 11-14 layout); ``deasense run``
draws it beside the standard figure when the system has a ``controller`` component.
"""
from __future__ import annotations

import numpy as np

from ..files import atomic_path
from .tracking import TRACKING_FROM, tracking_figures


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_closed_loop(result, path, title="", t_from=TRACKING_FROM):
    """Four panels over time: strokes with the NBS's bistable band shaded; command and
    amplifier output; tracking error of the true stroke and the error the controller saw;
    the self-sensing error d_hat - d (both error axes scaled to the errors after ``t_from``)."""
    from ..core.controller import static_map as sm
    plt = _plt()
    t = result.time
    ref, d = result["controller.d_ref"], result["plant.d"]
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ax[0].axhspan(sm.D_FOLD_UP * 1e3, sm.D_FOLD_DOWN * 1e3, color="tab:orange", alpha=0.12,
                  label="bistable band (open loop jumps)")
    ax[0].plot(t, ref * 1e3, color="tab:green", lw=1.4, label="reference d_ref")
    ax[0].plot(t, d * 1e3, color="k", lw=0.9, label="true stroke d (plant)")
    if "estimator.d_hat" in result:
        ax[0].plot(t, result["estimator.d_hat"] * 1e3, color="tab:red", lw=0.5, ls="--",
                   label="self-sensed d_hat")
    ax[0].set_ylabel("stroke [mm]")
    ax[0].legend(loc="best", fontsize=8)
    ax[1].plot(t, result["controller.v_ref"] / 1e3, color="tab:blue", lw=0.6, label="command v_ref")
    if "amplifier.v_out" in result:
        ax[1].plot(t, result["amplifier.v_out"] / 1e3, color="tab:gray", lw=0.2, alpha=0.5,
                   label="amplifier v_out (with injection)")
    if "controller.v_ff" in result:
        ax[1].plot(t, result["controller.v_ff"] / 1e3, color="tab:green", lw=0.8, ls=":",
                   label="feedforward v_eq(d_ref)")
    ax[1].set_ylabel("voltage [kV]")
    ax[1].legend(loc="best", fontsize=8)
    ax[2].plot(t, (ref - d) * 1e6, color="k", lw=0.6, label="d_ref - d (true)")
    if "controller.error" in result:
        ax[2].plot(t, result["controller.error"] * 1e6, color="tab:red", lw=0.3, alpha=0.7,
                   label="d_ref - d_meas (seen by the controller)")
    ax[2].set_ylabel("error [um]")
    ax[2].legend(loc="best", fontsize=8)
    if "estimator.d_hat" in result:
        ax[3].plot(t, (result["estimator.d_hat"] - d) * 1e6, color="tab:purple", lw=0.4)
    ax[3].set_ylabel("d_hat - d [um]")
    ax[3].set_xlabel("time [s]")
    # the error axes fit the errors after t_from (the estimator's convergence and the
    # engagement before it would flatten them), within 2-25 % of the reference span
    span = np.ptp(ref) * 1e6
    late = t >= t[0] + t_from
    errors = [np.abs(ref - d)]
    if "estimator.d_hat" in result:
        errors.append(np.abs(result["estimator.d_hat"] - d))
    lim = 1.2 * max(float(np.max(e[late])) for e in errors) * 1e6 if late.any() else 0.25 * span
    lim = min(max(lim, 0.02 * span), 0.25 * span)
    for a in ax[2:]:
        a.set_ylim(-lim, lim)
    if result.time[-1] - result.time[0] > t_from:
        ax[2].set_title(str(tracking_figures(result, t_from)).split(";")[0] +
                        f" (from {t_from:g} s)", fontsize=8)
    for a in ax:
        a.grid(True, lw=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path
