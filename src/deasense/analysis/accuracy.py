"""Self-sensing error figures of Table IV, computed from co-simulation output only.

Normalisation: every percentage is of the run's stroke range, max d - min d of the plant's
stroke over the evaluated part of the run (after :data:`SETTLE_TIME`).  In a run whose
amplitude changes (the 0-10 Hz sweep moves 3.1 mm overall, including the rise from rest, but
only 0.8 mm at its end) that range is set by the largest motion; :func:`late_error_figures`
refers the error in the last part of the run to the stroke range there instead.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Initial part of each run left out of the error figures: the RLS and the comb filter
#: settle within a few ms, the membrane and the bias springs within tens of ms.
SETTLE_TIME = 0.05


@dataclass(frozen=True)
class Errors:
    mean: float   # %
    rms: float    # %
    peak: float   # %, signed value of the largest |error|
    stroke: float  # m, max d - min d over the evaluated part
    samples: int

    def row(self):
        return (self.mean, self.rms, self.peak)


def self_sensing_error(time, d, d_hat, settle_time=SETTLE_TIME):
    """Error d_hat - d in % of the run's stroke range (max d - min d), after ``settle_time``."""
    time, d, d_hat = (np.asarray(x, dtype=float) for x in (time, d, d_hat))
    keep = time >= time[0] + settle_time
    if not keep.any():
        raise ValueError(f"the run ({time[-1] - time[0]:g} s) is shorter than the {settle_time:g} s "
                         "settling time excluded from the error figures")
    d, d_hat = d[keep], d_hat[keep]
    stroke = float(d.max() - d.min())
    if not stroke > 0:
        raise ValueError("the stroke does not move over the run: no stroke range to refer the error to")
    return 100.0 * (d_hat - d) / stroke, stroke, keep


def error_figures(result, settle_time=SETTLE_TIME) -> Errors:
    """Table IV figures of a run: mean, RMS and peak of d_hat - d after ``settle_time`` [s],
    in % of the stroke range max d - min d over the same span (and in m).

    Parameters
    ----------
    result : deasense.cosim.results.Result
        a run that recorded ``plant.d`` and ``estimator.d_hat``.
    settle_time : float
        [s] start-up span left out (the estimator's initial transient).
    """
    err, stroke, _ = self_sensing_error(result.time, result["plant.d"], result["estimator.d_hat"],
                                        settle_time)
    if not np.all(np.isfinite(err)):
        raise ValueError("non-finite self-sensing error")
    k = int(np.argmax(np.abs(err)))
    return Errors(float(err.mean()), float(np.sqrt(np.mean(err ** 2))), float(err[k]), stroke, err.size)


def sweep_figures(result) -> dict:
    """The metrics of one sweep point (:func:`deasense.cosim.sweep.run_sweep`'s ``metrics``):
    Table IV's mean, RMS and peak (``peak`` its magnitude, ``peak_signed`` with its sign) in %
    of the stroke range, the range in mm, and the samples behind them.  Pass
    ``settle_time=SETTLE_TIME`` with it: these figures leave the settling time out."""
    e = error_figures(result)
    return {"mean": e.mean, "rms": e.rms, "peak": abs(e.peak), "peak_signed": e.peak,
            "stroke_mm": e.stroke * 1e3, "samples": e.samples}


#: Below this stroke range a percentage of it says little: the CLI prints the absolute
#: error and a note instead of percentages.
SMALL_STROKE = 0.5e-3

#: The "last part" of a run in :func:`late_error_figures`: its last quarter.
LATE_FRACTION = 0.25


def late_error_figures(result, fraction=LATE_FRACTION, settle_time=SETTLE_TIME) -> Errors:
    """Error figures over the last ``fraction`` of the run's duration, in % of the stroke range
    within that window (``stroke`` is that range).  The window starts at
    ``t1 - fraction (t1 - t0)`` but never inside the settling time."""
    t = np.asarray(result.time, dtype=float)
    start = max(t[-1] - fraction * (t[-1] - t[0]), t[0] + settle_time)
    return error_figures(result, settle_time=start - t[0])


TABLE_TITLE = (f"Table IV, self-sensing errors d_hat - d in % of each run's stroke range (max d - min d "
               f"after the {SETTLE_TIME * 1e3:.0f} ms settling time; this simulation | the paper)")
_LATE = f"last {LATE_FRACTION * 100:.0f} %"
LATE_NOTE = (f"{_LATE}: the last {LATE_FRACTION * 100:.0f} % of each run's duration: the stroke range "
             "there and the peak error in % of that range (not in the paper)")


def format_table(rows, paper=None, late=None) -> str:
    """Table IV text: rows is [(experiment title, Errors)], paper {title: (mean, rms, peak)},
    late {title: Errors} (:func:`late_error_figures`) adds the last-part columns."""
    head = f"{'Experiment':<46}{'Mean [%]':>10}{'RMS [%]':>10}{'Peak [%]':>10}"
    if paper:
        head += f"   {'paper: mean / RMS / peak [%]':>30}"
    width = len(head)
    if late:
        head += f"  | {_LATE + ': range [mm]':>21}{'peak [%]':>10}"
    lines = [head, "-" * len(head)]
    for title, e in rows:
        line = f"{title:<46}{e.mean:>10.2f}{e.rms:>10.2f}{abs(e.peak):>10.2f}"
        if paper and paper.get(title):
            m, r, p = paper[title]
            line += f"   {m:>10.2f} / {r:.2f} / {p:.2f}"
        if late and title in late:
            le = late[title]
            line = f"{line:<{width}}  | {le.stroke * 1e3:>21.2f}{abs(le.peak):>10.2f}"
        lines.append(line)
    return "\n".join(lines)
