"""Tracking figures of a closed-loop run: how well the true stroke follows the reference.

The error is ``d_ref - plant.d``, the true stroke against the reference, whatever stroke the
controller acts on (the self-sensed ``estimator.d_hat`` or ``plant.d``); percentages are of
the reference's span over the whole run.  Only samples from ``t_from`` on count (the first
0.5 s hold the estimator's convergence, the engagement and the first move).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: samples before this time [s] (from the start of the run) are left out
TRACKING_FROM = 0.5


@dataclass(frozen=True)
class Tracking:
    span: float        # reference span [m]
    rms: float         # RMS of d_ref - d [m]
    peak: float        # largest |d_ref - d| [m]
    sensing_rms: float  # RMS of d_hat - d [m] over the same samples (the self-sensing error)

    @property
    def rms_pct(self) -> float:
        return 100.0 * self.rms / self.span

    @property
    def peak_pct(self) -> float:
        return 100.0 * self.peak / self.span

    def __str__(self) -> str:
        return (f"tracking error d_ref - d: RMS {self.rms * 1e6:.1f} um ({self.rms_pct:.2f} %), "
                f"peak {self.peak * 1e6:.1f} um ({self.peak_pct:.2f} %) of the "
                f"{self.span * 1e3:.2f} mm reference span; self-sensing error d_hat - d RMS "
                f"{self.sensing_rms * 1e6:.1f} um")


def is_closed_loop(result) -> bool:
    """True when ``result`` comes from a system with a position controller and a plant."""
    return "controller.d_ref" in result and "plant.d" in result


def tracking_figures(result, t_from: float = TRACKING_FROM) -> Tracking:
    """RMS and peak of d - d_ref after ``t_from`` [s], in m and in % of the reference span."""
    ref = np.asarray(result["controller.d_ref"])
    d = np.asarray(result["plant.d"])
    keep = result.time >= result.time[0] + t_from
    if not keep.any():
        raise ValueError(f"the run ends before {t_from} s: no tracking figures")
    e = (ref - d)[keep]
    span = float(np.ptp(ref))
    if span <= 0.0:
        span = float("nan")
    sens = (np.asarray(result["estimator.d_hat"]) - d)[keep] if "estimator.d_hat" in result \
        else np.full(e.shape, np.nan)
    return Tracking(span, float(np.sqrt(np.mean(e ** 2))), float(np.max(np.abs(e))),
                    float(np.sqrt(np.mean(sens ** 2))))
