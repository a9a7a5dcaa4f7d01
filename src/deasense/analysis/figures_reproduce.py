"""Figures of ``deasense reproduce`` (Fig. 3, 9-16 of the paper and the stroke amplitude).

The true (plant) curve is always drawn first, thick and grey, so that it stays visible under
the estimates; units on every axis.
"""
from __future__ import annotations

import numpy as np

from ..files import atomic_path
from ..cosim.experiments import BENCH_MECHANICAL, BENCH_SENSING, EXPERIMENTS, VALIDATION

MODEL_STYLE = {1: ("tab:green", "model 1: full (7)"), 2: ("tab:blue", "model 2: RC, forward Euler (20)"),
               3: ("tab:red", "model 3: capacitor, forward Euler (23)"),
               4: ("tab:orange", "model 4: capacitor, backward Euler"),
               5: ("tab:purple", "model 5: RC, trapezoidal prewarped")}
TRUE = dict(color="0.55", lw=3.2, zorder=1)
FE_COLORS = dict(zip(BENCH_SENSING, ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")))
FM_COLORS = dict(zip(BENCH_MECHANICAL, ("tab:blue", "tab:orange", "tab:red")))


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, out, name, caption, figs):
    fig.tight_layout()
    with atomic_path(out / name) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    _plt().close(fig)
    figs.append((name, caption))


def _sorted(d, y):
    k = np.argsort(d, kind="stable")
    return d[k], y[k]


def fig9(out, benches, figs):
    """Fig. 9: C, Rs, Rl against the true stroke, models 1-5, one column per f_e (stage 1 Hz)."""
    plt = _plt()
    fig, ax = plt.subplots(3, 5, figsize=(18, 10), sharex=True)
    for j, fe in enumerate(BENCH_SENSING):
        b = benches[(1.0, fe)]
        d = b["d"] * 1e3
        lo, hi = np.min(b["C"]), np.max(b["C"])
        ax[0, j].plot(*_sorted(d, b["C"] * 1e12), label="true C (plant)", **TRUE)
        ax[1, j].plot(d, b["Rs"] / 1e6, **TRUE)             # time order: the loop, not a band
        for m in (1, 2, 3, 4, 5):
            col, lab = MODEL_STYLE[m]
            c = b["models"][m]["C_hat"]
            off = np.nanmedian(np.abs(c / b["C"] - 1)) > 0.15
            ax[0, j].plot(d, c * 1e12, color=col, lw=0.6, zorder=2,
                          label=lab + (" (off scale)" if off else ""))
            if m in (1, 2, 5):
                ax[1, j].plot(d, b["models"][m]["Rs_hat"] / 1e6, color=col, lw=0.4, alpha=0.6,
                              zorder=2, label=lab)
        # the true curves once more on top, thin and dashed, so they stay visible in the noise
        ax[0, j].plot(*_sorted(d, b["C"] * 1e12), color="k", lw=0.8, ls="--", zorder=5)
        ax[1, j].plot(d, b["Rs"] / 1e6, color="k", lw=0.8, ls="--", zorder=5,
                      label="true Rs (plant; the loop)")
        rl = b["models"][1]["Rl_hat"] / 1e9
        ax[2, j].plot(d, rl, ".", ms=1.0, alpha=0.25, color=MODEL_STYLE[1][0], zorder=2,
                      label="Rl_hat samples, model 1")
        bins = np.linspace(d.min(), d.max(), 21)
        idx = np.clip(np.digitize(d, bins) - 1, 0, 19)
        med = [np.median(rl[idx == k]) if np.any(idx == k) else np.nan for k in range(20)]
        ax[2, j].plot(0.5 * (bins[1:] + bins[:-1]), med, "o-", color="darkgreen", ms=3, lw=1.2,
                      zorder=4, label="median of Rl_hat per stroke bin")
        ax[2, j].plot(*_sorted(d, b["Rl"] / 1e9), color="k", lw=2.0, ls="--", zorder=5,
                      label="true Rl (plant)")
        ax[0, j].set_ylim(lo * 0.85e12, hi * 1.15e12)
        rs = b["Rs"]
        ax[1, j].set_ylim(rs.min() * 0.8e-6, rs.max() * 1.35e-6)
        ax[2, j].set_yscale("log")
        ax[2, j].set_ylim(1e-1, 1e6)
        ax[0, j].set_title(f"f_e = {fe:g} Hz (stage 1 Hz, 5 mm)")
        ax[2, j].set_xlabel("true stroke d [mm]")
    ax[0, 0].set_ylabel("C, C_hat [pF]")
    ax[1, 0].set_ylabel("Rs, Rs_hat [MOhm]")
    ax[2, 0].set_ylabel("Rl, Rl_hat [GOhm] (log)")
    for r in range(3):
        ax[r, 0].legend(fontsize=7, loc="upper left")
    for a in ax.ravel():
        a.grid(True, lw=0.3)
    fig.suptitle("Fig. 9: estimates against the true stroke on the sensing bench, models 1-5, per sensing "
                 "frequency (true curves grey, and dashed black on top)")
    _save(fig, out, "fig09_models_by_fe.png", "Fig. 9: C, Rs, Rl against the stroke, models 1-5, per f_e", figs)


def fig10(out, benches, figs):
    """Fig. 10: model 2's C and Rs against the stroke at the three stage frequencies (1 kHz)."""
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.6))
    b0 = benches[(1.0, 1000.0)]
    ax[0].plot(*_sorted(b0["d"] * 1e3, b0["C"] * 1e12), label="true C (plant)", **TRUE)
    for fm in BENCH_MECHANICAL:
        b = benches[(fm, 1000.0)]
        ax[0].plot(b["d"] * 1e3, b["models"][2]["C_hat"] * 1e12, color=FM_COLORS[fm], lw=0.7, zorder=2,
                   label=f"C_hat, stage {fm:g} Hz")
        ax[1].plot(b["d"] * 1e3, b["Rs"] / 1e6, color=FM_COLORS[fm], lw=2.5, alpha=0.35, zorder=1,
                   label=f"true Rs, {fm:g} Hz")
        ax[1].plot(b["d"] * 1e3, b["models"][2]["Rs_hat"] / 1e6, color=FM_COLORS[fm], lw=0.5, zorder=2,
                   label=f"Rs_hat, {fm:g} Hz")
    rs = b0["Rs"]
    ax[1].set_ylim(rs.min() * 0.85e-6, rs.max() * 1.15e-6)
    ax[0].set_ylabel("capacitance [pF]")
    ax[1].set_ylabel("series resistance [MOhm]")
    for a in ax:
        a.set_xlabel("true stroke d [mm]")
        a.grid(True, lw=0.3)
        a.legend(fontsize=7)
    fig.suptitle("Fig. 10: RC model (20) at f_e = 1 kHz for the three mechanical frequencies")
    _save(fig, out, "fig10_rc_by_fm.png", "Fig. 10: C and Rs against the stroke at 0.5, 1, 2 Hz (model 2, 1 kHz)", figs)


def fig15(out, benches, figs):
    """Fig. 15: pure-capacitor estimates (backward, forward Euler) per f_e beside model 2."""
    plt = _plt()
    fig, ax = plt.subplots(1, 3, figsize=(16, 4.6))
    for k, m in enumerate((4, 3, 2)):
        b0 = benches[(1.0, 1000.0)]
        ax[k].plot(*_sorted(b0["d"] * 1e3, b0["C"] * 1e12), label="true C (plant)", **TRUE)
        for fe in BENCH_SENSING:
            b = benches[(1.0, fe)]
            ax[k].plot(b["d"] * 1e3, b["models"][m]["C_hat"] * 1e12, color=FE_COLORS[fe], lw=0.6,
                       zorder=2, label=f"f_e = {fe:g} Hz")
        top = 2.2 if m == 3 else 1.6
        ax[k].set_ylim(0.8e12 * b0["C"].min(), top * 1e12 * b0["C"].max())
        peak = max(np.nanmax(benches[(1.0, fe)]["models"][m]["C_hat"]) for fe in BENCH_SENSING)
        if peak > top * b0["C"].max():
            ax[k].text(0.02, 0.55, f"axis clipped: C_hat spikes up to {peak * 1e9:.0f} nF\n"
                       "(its C = T_s / theta with theta passing near 0)",
                       transform=ax[k].transAxes, fontsize=7)
        ax[k].set_title(MODEL_STYLE[m][1], fontsize=10)
        ax[k].set_xlabel("true stroke d [mm]")
        ax[k].set_ylabel("C_hat [pF]")
        ax[k].grid(True, lw=0.3)
        ax[k].legend(fontsize=7)
    fig.suptitle("Fig. 15: pure capacitor, backward Euler (left) against forward Euler (23) and the RC model (20)")
    _save(fig, out, "fig15_pure_capacitor.png", "Fig. 15: pure-capacitor estimates (backward / forward Euler) per f_e", figs)


def fig16(out, benches, clean, figs):
    """Fig. 16: C_raw and C_hat over 10 ms and their spectra (1 kHz and 600 Hz)."""
    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(13, 7.5))
    for j, fe in enumerate((1000.0, 600.0)):
        for src, ls, tag in ((benches[(1.0, fe)], "-", "with noise"),):
            f16 = src["fig16"]
            t = (f16["t"] - f16["t"][0]) * 1e3
            ax[0, j].plot(t, f16["raw"] * 1e12, color="0.45", lw=1.8, label="C_raw (before the comb)")
            ax[0, j].plot(t, f16["hat"] * 1e12, color="tab:red", lw=1.0, label="C_hat (after the comb)")
        fc = clean[fe]["fig16"]
        ax[1, j].semilogy(fc["f"], fc["S_raw"] * 1e12, color="0.45", lw=1.2, label="C_raw, noise-free")
        ax[1, j].semilogy(fc["f"], np.maximum(fc["S_hat"] * 1e12, 1e-12), color="tab:red", lw=0.8,
                          label="C_hat, noise-free")
        for k in range(1, int(10000 / fe) + 1):
            ax[1, j].axvline(k * fe, color="tab:blue", lw=0.4, ls=":")
        ax[0, j].set_title(f"f_e = {fe:g} Hz" + (" (M = 33.3, fractional-tap comb)" if fe == 600 else " (M = 20)"))
        ax[0, j].set_xlabel("time [ms] (10 ms in mid-run, stage 1 Hz)")
        ax[0, j].set_ylabel("capacitance [pF]")
        ax[1, j].set_xlabel("frequency [Hz] (dotted: multiples of f_e)")
        ax[1, j].set_ylabel("amplitude spectrum [pF]")
        ax[1, j].set_ylim(1e-9, 10)
        for a in ax[:, j]:
            a.grid(True, lw=0.3)
            a.legend(fontsize=7)
    fig.suptitle("Fig. 16: the capacitance estimate before and after the comb filter (model 2)")
    _save(fig, out, "fig16_comb.png", "Fig. 16: C before and after the comb, time and spectrum (1 kHz and 600 Hz)", figs)


def fig_runs(out, vals, figs):
    """Fig. 11-14: voltage, measured and self-sensed stroke, error of each default run."""
    plt = _plt()
    names = {"Calibration": ("fig11_calibration.png", "Fig. 11: calibration run (0.5 Hz sine)"),
             "Sine0p5Hz": ("fig11_sine_validation.png", "Fig. 11: 0.5 Hz sine, validation"),
             "SquareWave": ("fig12_square.png", "Fig. 12: increasing square wave"),
             "Sweep0to2Hz": ("fig13_sweep_2Hz.png", "Fig. 13: sinesweep 0-2 Hz"),
             "Sweep0to10Hz": ("fig14_sweep_10Hz.png", "Fig. 14: sinesweep 0-10 Hz")}
    tr = vals["default"]["traces"]
    for run, (fname, cap) in names.items():
        if run not in tr:
            continue
        x = tr[run]
        fig, ax = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
        ax[0].plot(x["t"], x["v"] / 1e3, lw=0.4)
        ax[0].set_ylabel("v_meas [kV]")
        ax[1].plot(x["t"], x["d"] * 1e3, label="measured d (plant)", **TRUE)
        ax[1].plot(x["t"], x["d_hat"] * 1e3, color="tab:red", lw=0.6, zorder=2, label="self-sensed d_hat")
        ax[1].set_ylabel("stroke [mm]")
        ax[1].legend(fontsize=8)
        if run != "Calibration":
            keep = x["t"] >= 0.05
            err = 100 * (x["d_hat"] - x["d"])[keep] / np.ptp(x["d"][keep])
            ax[2].plot(x["t"][keep], err, lw=0.4, color="tab:purple")
            row = vals["default"]["rows"][run]
            p = EXPERIMENTS[run].paper_errors
            ax[2].set_title(f"simulation: mean {row['mean']:.2f} / RMS {row['rms']:.2f} / peak "
                            f"{abs(row['peak']):.2f} %; paper {p[0]:.2f} / {p[1]:.2f} / {p[2]:.2f} %", fontsize=9)
            ax[2].set_ylabel("error [% of stroke]")
        else:
            ax[2].plot(x["t"], x["i"] * 1e6, lw=0.3, color="tab:orange")
            ax[2].set_ylabel("i_meas [uA]")
        ax[2].set_xlabel("time [s]")
        for a in ax:
            a.grid(True, lw=0.3)
        fig.suptitle(cap)
        _save(fig, out, fname, cap, figs)


def fig3(out, vals, figs):
    """Fig. 3: static C(d) of a quasi-static voltage sweep, with C_hat of the calibration run."""
    from ..core.plant.plant import DEAPlantCore, quasi_static_sweep
    from ..core.plant import membrane
    plt = _plt()
    core = DEAPlantCore()
    p, k = core.params, core.constants
    vs = np.arange(0.0, 2501.0, 10.0)
    up = np.array(quasi_static_sweep(p, vs))
    down = np.array(quasi_static_sweep(p, vs[::-1], up[-1]))[::-1]
    C = lambda d: np.array([membrane.capacitance(x, k["c0"], k["w"]) for x in d])  # noqa: E731
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.6))
    dd = np.linspace(0, 6e-3, 200)
    ax[0].plot(dd * 1e3, C(dd) * 1e12, color="0.6", lw=1, ls="--", label="C(d) = C0 (1 + d^2/w^2)")
    ax[0].plot(up * 1e3, C(up) * 1e12, "o", ms=3, color="tab:blue", label="static equilibria, voltage up")
    ax[0].plot(down * 1e3, C(down) * 1e12, "s", ms=2.5, mfc="none", color="tab:red", label="static equilibria, voltage down")
    f3 = vals["default"].get("fig3_run")
    if f3 is not None:
        ax[0].plot(f3["d"] * 1e3, f3["C_hat"] * 1e12, ".", ms=1, alpha=0.3, color="tab:green",
                   label="C_hat during the calibration run", zorder=3)
    ax[0].set_xlabel("stroke d [mm]")
    ax[0].set_ylabel("capacitance [pF]")
    ax[0].legend(fontsize=7)
    ax[1].plot(vs / 1e3, up * 1e3, color="tab:blue", label="voltage up")
    ax[1].plot(vs / 1e3, down * 1e3, color="tab:red", label="voltage down")
    ax[1].set_xlabel("DC voltage [kV]")
    ax[1].set_ylabel("static stroke [mm]")
    ax[1].legend(fontsize=8)
    for a in ax:
        a.grid(True, lw=0.3)
    fig.suptitle("Fig. 3: static capacitance against the stroke (quasi-static voltage sweep) and the NBS hysteresis")
    _save(fig, out, "fig03_static_C.png", "Fig. 3: static C(d) sweep and C_hat of the calibration run", figs)


def fig_amplitude(out, vals, report, figs):
    """Stroke peak-to-peak per voltage cycle against the sweeps' frequency (also into ``report``)."""
    plt = _plt()
    tr = vals["default"]["traces"]
    fig, ax = plt.subplots(figsize=(8, 4.4))
    lo, hi = report["calibration"]["default"]["range_mm"]
    ax.axhline(hi - lo, color="0.5", lw=1, ls="--", label=f"calibration run stroke range {hi - lo:.2f} mm")
    amp = {}
    for run, f1, col in (("Sweep0to10Hz", 10.0, "tab:red"), ("Sweep0to2Hz", 2.0, "tab:blue")):
        if run in tr:
            f, a = sweep_amplitude(tr[run], 0.0, f1, 20.0)
            amp[run] = (f, a)
            ax.plot(f, a * 1e3, "o-", ms=2.5, lw=0.8, color=col, label=f"{EXPERIMENTS[run].title} (per cycle)")
    ax.set_xlabel("voltage frequency [Hz]")
    ax.set_ylabel("stroke peak-to-peak [mm]")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Stroke amplitude against frequency over the sweeps (300 V - 2.3 kV)")
    _save(fig, out, "stroke_amplitude.png", "Stroke amplitude against the frequency of the 0-10 Hz and 0-2 Hz sweeps", figs)
    report["stroke_amplitude"] = {k: {"f_Hz": f, "pp_mm": a * 1e3} for k, (f, a) in amp.items()}


def fig_nonideal(out, report, figs):
    """Table IV RMS and peak/RMS of every configuration beside the paper's."""
    plt = _plt()
    rows = report["table_IV"]
    keys = list(rows)
    fig, ax = plt.subplots(1, 2, figsize=(13, 4.6))
    w = 0.8 / (len(keys) + 1)
    x = np.arange(len(VALIDATION))
    paper = report["paper_IV"]
    ax[0].bar(x, [paper[n][1] for n in VALIDATION], w, color="k", label="paper")
    ax[1].bar(x, [paper[n][2] / paper[n][1] for n in VALIDATION], w, color="k", label="paper")
    for j, key in enumerate(keys):
        ax[0].bar(x + (j + 1) * w, [rows[key][n]["rms"] for n in VALIDATION], w, label=key)
        ax[1].bar(x + (j + 1) * w, [rows[key][n]["peak_over_rms"] or 0 for n in VALIDATION], w, label=key)
    for a, lab in zip(ax, ("RMS error [% of stroke]", "peak / RMS [-]")):
        a.set_xticks(x + 0.4 - w / 2)
        a.set_xticklabels([n for n in VALIDATION], fontsize=8)
        a.set_ylabel(lab)
        a.grid(True, lw=0.3, axis="y")
    ax[1].legend(fontsize=7, ncol=2)
    fig.suptitle("Table IV: the non-idealities against the paper (noise-like errors have peak/RMS 4-5, slow systematic ones 1-2)")
    _save(fig, out, "table_iv_nonideal.png", "Table IV RMS and peak/RMS per configuration (non-idealities)", figs)


def all_figures(out, benches, clean, vals, report):
    """Every figure of the report into ``out``; returns [(file name, caption)]."""
    figs = []
    fig9(out, benches, figs)
    fig10(out, benches, figs)
    fig15(out, benches, figs)
    fig16(out, benches, clean, figs)
    fig_runs(out, vals, figs)
    fig3(out, vals, figs)
    fig_amplitude(out, vals, report, figs)
    fig_nonideal(out, report, figs)
    return figs


def sweep_amplitude(r, f0, f1, duration, cycles=1):
    """Stroke peak-to-peak per voltage cycle of a linear sweep against its frequency."""
    t, d = r["t"], r["d"]
    k = 0.5 * (f1 - f0) / duration
    phase = t * (f0 + k * np.minimum(t, duration)) + f1 * np.maximum(t - duration, 0)
    n = np.floor(phase / cycles).astype(int)
    fr, amp = [], []
    for c in range(1, n.max()):
        sel = n == c
        if sel.sum() < 3:
            continue
        tm = t[sel].mean()
        fr.append(f0 + 2 * k * min(tm, duration))
        amp.append(float(d[sel].max() - d[sel].min()))
    return np.array(fr), np.array(amp)


# ------------------------------------------------------------------------------ the command
