"""Figures like Fig. 11-14 of the paper (voltage, current, stroke measured vs estimated, error)
and of the calibration (Fig. 3).

Every function builds a :class:`matplotlib.figure.Figure` on its own canvas and never touches
pyplot or the backend, so calling it from a notebook or a GUI program leaves the user's
matplotlib state alone.  ``run_figure`` / ``calibration_figure`` return the figure; ``plot_run``
/ ``plot_calibration`` save it and return the path.
"""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ..files import atomic_path
from .accuracy import LATE_FRACTION, SETTLE_TIME, late_error_figures, self_sensing_error

#: Colours and widths: the measured stroke is a thick black line under a thin coloured
#: estimate, so that both stay visible where they agree.
TRUE_STYLE = dict(color="black", lw=2.4, solid_capstyle="butt")
ESTIMATE_STYLE = dict(color="tab:red", lw=0.9)
DPI = 110


def _save(fig: Figure, path):
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=DPI, format="png")
    return path


def _sensing_period_samples(result) -> int:
    """Samples per sensing period (the comb length M = 1/(h f_e)), at the result's row spacing."""
    t = np.asarray(result.time)
    h = float(np.median(np.diff(t[:100]))) if t.size > 1 else 0.0
    f_e = (result.meta.get("parameters", {}).get("estimator", {}).get("f_e")
           or result.meta.get("parameters", {}).get("amplifier", {}).get("sense_freq") or 1000.0)
    if not h > 0:
        return 1
    return max(int(round(1.0 / (h * float(f_e)))), 1)


def moving_average(x, m: int) -> np.ndarray:
    """Centred moving average over ``m`` samples.

    Over one sensing period it removes the injection, which sums to zero over a period
    (the same idea as the estimator's comb filter), and leaves the actuation part.
    """
    x = np.asarray(x, dtype=float)
    if m <= 1 or x.size < 2:
        return x.copy()
    m = min(m, x.size)
    c = np.concatenate(([0.0], np.cumsum(x)))
    # always a whole period: near the ends the window is shifted inwards, not shortened
    # (a partial period would let the injection through)
    lo = np.clip(np.arange(x.size) - m // 2, 0, x.size - m)
    return (c[lo + m] - c[lo]) / m


def envelope(t, x, bins: int = 1500, min_chunk: int = 1):
    """(t, min, max) of ``x`` in at most ``bins`` consecutive chunks of at least ``min_chunk``
    samples: a band that a 400k-sample line would draw as a solid block anyway."""
    t, x = np.asarray(t), np.asarray(x)
    n = x.size
    k = max(n // bins, min_chunk, 1)
    m = (n // k) * k
    if m == 0:
        return t, x, x
    tc = t[:m].reshape(-1, k)[:, k // 2]
    xs = x[:m].reshape(-1, k)
    return tc, xs.min(axis=1), xs.max(axis=1)


def _limits(*arrays, margin=0.08):
    lo = min(float(np.min(a)) for a in arrays)
    hi = max(float(np.max(a)) for a in arrays)
    pad = margin * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.05
    return lo - pad, hi + pad


def _mark_settling(ax, t0, settle_time, label=True):
    ax.axvspan(t0, t0 + settle_time, color="0.55", alpha=0.3, lw=0)
    if label:
        ax.annotate(f"first {settle_time * 1e3:.0f} ms: settling,\nnot evaluated",
                    xy=(t0 + settle_time, 0.5), xycoords=("data", "axes fraction"),
                    xytext=(12, 0), textcoords="offset points", fontsize=7.5, color="0.3",
                    va="center", ha="left", arrowprops=dict(arrowstyle="->", color="0.45", lw=0.8),
                    bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="0.7", alpha=0.9))


def run_figure(result, title: str = "", settle_time: float = SETTLE_TIME) -> Figure:
    """Voltage, current, stroke (measured and self-sensed) and error over time, as Fig. 11-14,
    and below them two close-ups: the raw measurements over three sensing periods and the
    stroke around the largest error.

    Voltage and current show their actuation part, the mean over one sensing period (the
    injection sums to zero over it); the raw voltage is the faint band around it.  The raw
    current, whose 1 kHz injection is some 100 times the actuation current, is in the close-up.
    The stroke panel is scaled on the data after the settling time, so the estimator's start-up
    transient cannot set it.  A run shorter than the settling time, or without stroke, gets
    the figure with a note in place of the error.
    """
    t = np.asarray(result.time, dtype=float)
    t0 = t[0]
    d, d_hat = result["plant.d"] * 1e3, result["estimator.d_hat"] * 1e3
    m = _sensing_period_samples(result)
    settled = t >= t0 + settle_time
    if not settled.any():
        settled = np.ones_like(t, dtype=bool)
    fig = Figure(figsize=(9.5, 12.5))
    gs = fig.add_gridspec(5, 2, height_ratios=[1, 1, 1.3, 1.1, 1.05], hspace=0.32,
                          wspace=0.42)
    ax = [fig.add_subplot(gs[0, :])]
    ax += [fig.add_subplot(gs[k, :], sharex=ax[0]) for k in (1, 2, 3)]
    zoom_raw, zoom_stroke = fig.add_subplot(gs[4, 0]), fig.add_subplot(gs[4, 1])
    legend = dict(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=2, fontsize=7.5,
                  frameon=False, borderaxespad=0.1)

    v = i = None
    if "amplifier.v_meas" in result:
        v = result["amplifier.v_meas"] / 1e3
        tb, lo, hi = envelope(t, v, min_chunk=m)
        ax[0].fill_between(tb, lo, hi, color="tab:blue", alpha=0.2, lw=0,
                           label="raw v_meas (with the sensing injection)")
        ax[0].plot(t, moving_average(v, m), color="tab:blue", lw=1.1,
                   label=f"actuation part (mean over one sensing period, {m} samples)")
        ax[0].legend(**legend)
    ax[0].set_ylabel("voltage [kV]")
    if "amplifier.i_meas" in result:
        i = result["amplifier.i_meas"] * 1e6
        i_act = moving_average(i, m)
        ax[1].plot(t, i_act, color="tab:orange", lw=1.0,
                   label="actuation current (mean over one sensing period; raw: close-up below)")
        ax[1].set_ylim(*_limits(i_act[settled], margin=0.15))
        ax[1].legend(**legend)
    ax[1].set_ylabel("current [uA]")

    ax[2].plot(t, d, label="measured d (plant)", **TRUE_STYLE)
    ax[2].plot(t, d_hat, label="self-sensed d_hat", **ESTIMATE_STYLE)
    lim = _limits(d[settled], d_hat[settled])
    ax[2].set_ylim(*lim)
    if np.any((d_hat[~settled] < lim[0]) | (d_hat[~settled] > lim[1])):
        ax[2].text(0.005, 0.985, f"d_hat leaves the scale during the first {settle_time * 1e3:.0f} ms "
                   "(estimator start-up)", transform=ax[2].transAxes, fontsize=7.5, color="tab:red",
                   va="top")
    ax[2].set_ylabel("stroke [mm]")
    ax[2].legend(**legend)

    err_ax = ax[3]
    err_ax.set_ylabel("error [% of stroke range]")
    err_ax.set_xlabel("time [s]")
    worst = None
    try:
        err, stroke, keep = self_sensing_error(t, result["plant.d"], result["estimator.d_hat"],
                                               settle_time)
    except ValueError as exc:
        err_ax.text(0.5, 0.5, f"no error figures: {exc}", transform=err_ax.transAxes, ha="center",
                    va="center", fontsize=8.5, wrap=True)
        err_ax.set_yticks([])
    else:
        err_ax.plot(t[keep], err, lw=0.5, color="tab:purple")
        hi, lo = float(err.max()), float(err.min())
        for val in (hi, lo):
            err_ax.axhline(val, color="tab:gray", lw=1.0)
        worst = int(np.flatnonzero(keep)[np.argmax(np.abs(err))])
        text = (f"error d_hat - d: peaks {lo:+.2f} % / {hi:+.2f} % of the {stroke * 1e3:.2f} mm "
                f"stroke range after {settle_time * 1e3:.0f} ms")
        t_late = t[-1] - LATE_FRACTION * (t[-1] - t0)
        if t_late > t0 + settle_time:
            try:
                late = late_error_figures(result, settle_time=settle_time)
            except ValueError:
                late = None
            if late is not None:
                err_ax.axvspan(t_late, t[-1], color="gold", alpha=0.12, lw=0)
                text += (f";\nlast {LATE_FRACTION * 100:.0f} % of the run (shaded): peak "
                         f"{abs(late.peak):.2f} % of the {late.stroke * 1e3:.2f} mm stroke range there")
        err_ax.set_title(text, fontsize=8.5)
        err_ax.set_ylim(*_limits(err, margin=0.12))
    for k, a in enumerate(ax):
        a.grid(True, lw=0.3)
        _mark_settling(a, t0, settle_time, label=(k == 3))
        if k < 3:
            a.tick_params(labelbottom=False)
    ax[3].set_xlim(t0, t[-1])

    # close-up 1: three sensing periods of the raw measurements in the middle of the run
    w = min(3 * m, t.size)
    a0 = min(max(t.size // 2 - w // 2, 0), t.size - w)
    sl = slice(a0, a0 + w)
    tz = (t[sl] - t[a0]) * 1e3
    if i is not None:
        zoom_raw.plot(tz, i[sl], color="tab:orange", lw=1.0, marker=".", ms=2.5, label="i_meas [uA]")
        zoom_raw.set_ylabel("current [uA]", color="tab:orange", fontsize=8)
    if v is not None:
        twin = zoom_raw.twinx()
        twin.plot(tz, v[sl] * 1e3, color="tab:blue", lw=1.0, label="v_meas")
        twin.set_ylabel("voltage [V]", color="tab:blue", fontsize=8)
        twin.tick_params(labelsize=7.5)
    zoom_raw.set_title(f"raw measurements over 3 sensing periods from t = {t[a0]:.4g} s", fontsize=8.5)
    zoom_raw.set_xlabel("time from there [ms]")
    # close-up 2: the stroke around the largest error (or the end of a run without one)
    c = worst if worst is not None else t.size - 1
    half = max(int(0.01 * t.size), 2 * m, 2)
    first = int(np.argmax(settled))
    b0, b1 = max(c - half, first), min(max(c + half + 1, first + 2 * half), t.size)
    zoom_stroke.plot(t[b0:b1], d[b0:b1], **TRUE_STYLE)
    zoom_stroke.plot(t[b0:b1], d_hat[b0:b1], **ESTIMATE_STYLE)
    if worst is not None:
        zoom_stroke.axvline(t[worst], color="tab:purple", lw=0.8, ls=":")
        zoom_stroke.set_title(f"stroke around the largest error (t = {t[worst]:.4g} s)", fontsize=8.5)
    else:
        zoom_stroke.set_title("stroke at the end of the run", fontsize=8.5)
    zoom_stroke.set_xlabel("time [s]")
    zoom_stroke.set_ylabel("stroke [mm]", fontsize=8)
    for a in (zoom_raw, zoom_stroke):
        a.xaxis.set_major_locator(MaxNLocator(5))
        a.grid(True, lw=0.3)
        a.tick_params(labelsize=7.5)
    fig.suptitle(title)
    fig.subplots_adjust(left=0.09, right=0.92, top=0.95, bottom=0.05)
    return fig


def plot_run(result, path, title="", settle_time=SETTLE_TIME):
    """:func:`run_figure` saved to ``path`` (PNG); returns ``path``."""
    return _save(run_figure(result, title, settle_time), path)


def binned_residual(d, res, bins: int = 30, min_count: int = 20):
    """Residual statistics in bins of the stroke: (centre, mean, p5, p25, p75, p95, count).

    The bin means are the calibration's systematic error as a function of the stroke; the
    percentile bands are the noise around it.
    """
    d, res = np.asarray(d, dtype=float), np.asarray(res, dtype=float)
    edges = np.linspace(d.min(), d.max(), bins + 1)
    idx = np.clip(np.digitize(d, edges) - 1, 0, bins - 1)
    rows = []
    for b in range(bins):
        r = res[idx == b]
        if r.size >= min_count:
            rows.append((0.5 * (edges[b] + edges[b + 1]), r.mean(), *np.percentile(r, [5, 25, 75, 95]),
                         r.size))
    return np.array(rows).reshape(-1, 7)


def calibration_figure(c_hat, d, poly, c_ref, kind: str = "fit", run: str = "") -> Figure:
    """The calibration polynomial against the data, and its residual in bins of the stroke.

    ``kind="fit"``: the polynomial fitted on ``run`` (C_hat against d, the fitted curve);
    ``kind="check"``: a fixed polynomial applied to another run (its d_hat against the
    measured d, with the identity line).  ``poly`` maps C_hat [F] to d [m].
    """
    c_hat, d = np.asarray(c_hat, dtype=float), np.asarray(d, dtype=float)
    res = (poly(c_hat) - d) * 1e6
    fig = Figure(figsize=(11, 4.4))
    ax = fig.subplots(1, 2)
    stats = binned_residual(d * 1e3, res)
    if kind == "fit":
        ax[0].hexbin(d * 1e3, c_hat * 1e12, gridsize=110, mincnt=1, cmap="Blues", bins="log",
                     linewidths=0)
        cs = np.linspace(np.min(c_hat), np.max(c_hat), 200)
        ax[0].plot(poly(cs) * 1e3, cs * 1e12, "-", color="tab:red", lw=1.6,
                   label="fitted d(C_hat), third order")
        ax[0].set_ylabel("C_hat [pF]")
        ax[0].set_title("C_hat samples (density) and the fitted polynomial", fontsize=9)
        band = "tab:blue"
        head = (f"Calibration fit on the {run or 'calibration'} run (uncalibrated estimator): "
                f"d = a0 + a1 x + a2 x^2 + a3 x^3, x = C_hat / c_ref - 1, c_ref = {c_ref * 1e12:.2f} pF")
    else:
        dh = poly(c_hat) * 1e3
        ax[0].hexbin(d * 1e3, dh, gridsize=110, mincnt=1, cmap="Greens", bins="log", linewidths=0)
        lo, hi = d.min() * 1e3, d.max() * 1e3
        ax[0].plot([lo, hi], [lo, hi], "k--", lw=0.8, label="d_hat = d")
        ax[0].set_ylabel("d_hat = polynomial(C_hat) [mm]")
        ax[0].set_title("self-sensed against measured stroke (density)", fontsize=9)
        band = "tab:green"
        head = (f"Calibration check: the shipped polynomial (c_ref = {c_ref * 1e12:.2f} pF) on "
                f"the {run or 'validation run'}, not the run it was fitted on")
    ax[0].set_xlabel("measured stroke d [mm]")
    ax[0].legend(fontsize=8, loc="upper left")
    if stats.size:
        c, mean, p5, p25, p75, p95 = (stats[:, j] for j in range(6))
        ax[1].fill_between(c, p5, p95, color=band, alpha=0.18, lw=0, label="5-95 % of the samples")
        ax[1].fill_between(c, p25, p75, color=band, alpha=0.35, lw=0, label="25-75 %")
        ax[1].plot(c, mean, "-o", color="k", ms=2.5, lw=1.4, label="mean per bin (systematic)")
        sys_rms = float(np.sqrt(np.mean(mean ** 2)))
        ax[1].set_title(f"residual polynomial(C_hat) - d in {len(c)} stroke bins\nsystematic (bin "
                        f"means): RMS {sys_rms:.2f} um, max {np.max(np.abs(mean)):.2f} um; all "
                        f"samples: RMS {np.sqrt(np.mean(res ** 2)):.2f} um", fontsize=8.5)
    ax[1].axhline(0.0, color="0.4", lw=0.8)
    ax[1].set_xlabel("measured stroke d [mm]")
    ax[1].set_ylabel("residual [um]")
    ax[1].legend(fontsize=7.5, loc="best")
    for a in ax:
        a.grid(True, lw=0.3)
    fig.suptitle(head, fontsize=10)
    fig.tight_layout()
    return fig


def plot_calibration(c_hat, d, poly, path, c_ref, kind="fit", run=""):
    """:func:`calibration_figure` saved to ``path`` (PNG); returns ``path``."""
    return _save(calibration_figure(c_hat, d, poly, c_ref, kind, run), path)


def _units():
    """Variable name -> SI unit, from the cores' declarations (``d``, ``plant.d`` -> ``m``)."""
    from ..fmu.table import FMUS
    units = {}
    for spec in FMUS:
        core = spec.load_core()
        for s in (*core.INPUTS, *core.OUTPUTS, *core.PARAMETERS):
            units.setdefault(s.name, s.unit)
            units[f"{spec.component}.{s.name}"] = s.unit
    return units


def signals_figure(time, signals: dict, title: str = "") -> Figure:
    """One panel per signal over time (``deasense plot``: e.g. the CSV of `fmpy simulate`)."""
    units = _units()
    n = max(len(signals), 1)
    fig = Figure(figsize=(9, 1.2 + 1.7 * n))
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    for a, (name, values) in zip(axes, signals.items()):
        a.plot(time, values, lw=0.9)
        unit = units.get(name)
        a.set_ylabel(f"{name} [{unit}]" if unit else name, fontsize=8)
        a.grid(True, lw=0.3)
        a.tick_params(labelsize=7.5)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig
