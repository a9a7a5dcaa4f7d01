"""The figure of a parameter sweep (:func:`deasense.cosim.sweep.run_sweep`): peak error over the grid.

Pass :func:`plot_sweep` as ``run_sweep(..., plot=plot_sweep)``; it is also usable on the
rows of a finished sweep (:func:`deasense.cosim.sweep.read_csv`).
"""
from __future__ import annotations

import warnings
from pathlib import Path

from ..files import atomic_path


def _label(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def plot_sweep(grids, rows, path, title=""):
    """Peak error over the sweep: a heat map over the first two grids (the worst point over
    any further grid), a line over a 1-D grid.  Failed points are marked, not hidden."""
    import numpy as np
    from matplotlib.figure import Figure

    peak = np.array([r["peak"] if r["status"] == "ok" else np.nan for r in rows], dtype=float)
    shape = tuple(len(g.values) for g in grids)
    peak = peak.reshape(shape)
    failed = np.array([r["status"] not in ("ok", "pending") for r in rows]).reshape(shape)
    fig = Figure(figsize=(7.5, 5.5) if len(grids) > 1 else (7, 4.2), layout="constrained")
    ax = fig.add_subplot()
    if len(grids) == 1:
        g = grids[0]
        x = np.arange(len(g.values))
        ax.plot(x, peak, "o-", color="tab:red", label="peak |error|")
        rms = np.array([r["rms"] if r["status"] == "ok" else np.nan for r in rows], dtype=float)
        ax.plot(x, rms, "s--", color="tab:blue", label="RMS error")
        for xi in x[failed]:
            ax.axvline(xi, color="tab:gray", ls=":", lw=1)
            ax.text(xi, 0.5, "failed", rotation=90, transform=ax.get_xaxis_transform(),
                    ha="right", va="center", fontsize=8, color="tab:gray")
        ax.set_xticks(x, [_label(v) for v in g.values])
        ax.set_xlabel(g.name)
        ax.set_ylabel("self-sensing error [% of stroke range]")
        ax.set_ylim(bottom=0)
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=8)
    else:
        gx, gy = grids[1], grids[0]  # first grid down the rows, as in the CSV
        extra = tuple(range(2, len(grids)))
        z = peak
        if extra:
            with warnings.catch_warnings():  # a column of failed points: NaN, drawn grey
                warnings.simplefilter("ignore", RuntimeWarning)
                z = np.nanmax(peak, axis=extra)
            failed = failed.any(axis=extra)
        cmap = __import__("matplotlib").colormaps["viridis"].with_extremes(bad="0.85")
        im = ax.imshow(np.ma.masked_invalid(z), cmap=cmap, origin="lower", aspect="auto")
        finite = z[np.isfinite(z)]
        mid = (finite.min() + finite.max()) / 2 if finite.size else 0
        for (iy, ix), v in np.ndenumerate(z):
            if np.isfinite(v):
                # a cell over further grids where some points failed says so
                ax.text(ix, iy, f"{v:.2f}" + ("\n+ failed" if failed[iy, ix] else ""),
                        ha="center", va="center", fontsize=8,
                        color="white" if v < mid else "black")
            elif failed[iy, ix]:
                ax.text(ix, iy, "failed", ha="center", va="center", fontsize=8, color="tab:red")
        ax.set_xticks(range(len(gx.values)), [_label(v) for v in gx.values])
        ax.set_yticks(range(len(gy.values)), [_label(v) for v in gy.values])
        ax.set_xlabel(gx.name)
        ax.set_ylabel(gy.name)
        cb = fig.colorbar(im, ax=ax)
        cb.set_label("peak |d_hat - d| [% of stroke range]")
        if extra:
            title += ("; " if title else "") + "worst over " + ", ".join(grids[i].name for i in extra)
    if title:
        ax.set_title(title, fontsize=9)
    with atomic_path(path) as tmp:          # whole or not at all
        fig.savefig(tmp, dpi=120, format=Path(path).suffix.lstrip(".") or "png")
    return Path(path)
