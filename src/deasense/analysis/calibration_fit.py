"""Offline least-squares fit of the calibration polynomial (Sec. IV.B), numpy only.

The polynomial itself, evaluated inside the estimator FMU, is
:func:`deasense.core.estimator.calibration.polynomial`.
"""
from __future__ import annotations

import numpy as np

from ..core.errors import ParameterError


def fit_calibration(C_hat, d, c_ref: float | None = None) -> dict:
    """Least-squares fit of the polynomial to recorded (C_hat [F], d [m]) samples.

    ``c_ref`` defaults to the median of C_hat: it centres x on the data (so the
    Vandermonde columns are nearly orthogonal) and, unlike the mean, is not
    pulled by start-up transients or outliers.  Returns a dict with keys
    ``c_ref``, ``calib_a0`` .. ``calib_a3``, ready to pass as estimator
    parameters (``SelfSensingEstimatorCore(**fit, ...)``), plus nothing else.
    Needs at least 4 samples with distinct C_hat.
    """
    C = np.asarray(C_hat, dtype=float).ravel()
    dd = np.asarray(d, dtype=float).ravel()
    if C.shape != dd.shape:
        raise ParameterError(f"C_hat has {C.size} samples but d has {dd.size}")
    ok = np.isfinite(C) & np.isfinite(dd)
    C, dd = C[ok], dd[ok]
    if C.size < 4 or np.unique(C).size < 4:
        raise ParameterError("the calibration fit needs at least 4 distinct finite C_hat samples")
    if c_ref is None:
        c_ref = float(np.median(C))
    if not c_ref > 0.0:
        raise ParameterError(f"c_ref = {c_ref!r} F must be positive")
    x = C / c_ref - 1.0
    A = np.vander(x, 4, increasing=True)
    coef, *_ = np.linalg.lstsq(A, dd, rcond=None)
    return {"c_ref": float(c_ref), "calib_a0": float(coef[0]), "calib_a1": float(coef[1]),
            "calib_a2": float(coef[2]), "calib_a3": float(coef[3])}


def fit_physics_map(C_hat, d, order: int = 1) -> dict:
    """Least-squares fit of the physics map (``calib_map`` = 1) to recorded
    (C_hat [F], d [m]) samples: d = a0 + a1 s (+ a2 s^2 + a3 s^3 up to ``order``) with
    s = sqrt(max(C_hat/c_ref - 1, 0)).

    The plant's cone is d = w sqrt(C/C0 - 1); ``c_ref`` plays C0 and is fitted together
    with the coefficients, so the map absorbs a constant factor on C_hat (model 2's
    forward-Euler bias, model 5's 2K/T_s) and a stroke offset.  ``c_ref`` is found by a
    bounded one-dimensional search below the smallest C_hat (every sample then has s > 0),
    the coefficients by linear least squares for each candidate.  Returns the estimator
    parameters ``calib_map`` (1), ``c_ref``, ``calib_a0`` .. ``calib_a3`` (the unused
    higher ones 0.0).
    """
    from scipy.optimize import minimize_scalar
    C = np.asarray(C_hat, dtype=float).ravel()
    dd = np.asarray(d, dtype=float).ravel()
    if C.shape != dd.shape:
        raise ParameterError(f"C_hat has {C.size} samples but d has {dd.size}")
    if order not in (1, 2, 3):
        raise ParameterError(f"order = {order!r}: the physics map is fitted with 1 to 3 powers of s")
    ok = np.isfinite(C) & np.isfinite(dd)
    C, dd = C[ok], dd[ok]
    if C.size < order + 2 or np.unique(C).size < order + 2 or not np.all(C > 0.0):
        raise ParameterError(f"the physics-map fit needs at least {order + 2} distinct positive "
                             "finite C_hat samples")
    cmin = float(C.min())

    def solve(c0):
        s = np.sqrt(np.maximum(C / c0 - 1.0, 0.0))
        A = np.vander(s, order + 1, increasing=True)
        coef, *_ = np.linalg.lstsq(A, dd, rcond=None)
        return coef, float(np.sum((A @ coef - dd) ** 2))

    # log-spaced search between a tenth of the smallest C_hat and just below it
    res = minimize_scalar(lambda u: solve(cmin * np.exp(u))[1], bounds=(np.log(0.1), np.log(0.9999)),
                          method="bounded", options={"xatol": 1e-10})
    c0 = float(cmin * np.exp(res.x))
    coef, _ = solve(c0)
    coef = list(map(float, coef)) + [0.0] * (3 - order)
    return {"calib_map": 1, "c_ref": c0, "calib_a0": coef[0], "calib_a1": coef[1],
            "calib_a2": coef[2], "calib_a3": coef[3]}


def calibration_map(fit: dict):
    """A numpy function C_hat -> d_hat of a fit (either map) of this module."""
    c = fit["c_ref"]
    a = [fit[f"calib_a{k}"] for k in range(4)]
    phys = fit.get("calib_map", 0) == 1

    def f(C_hat):
        x = np.asarray(C_hat, dtype=float) / c - 1.0
        if phys:
            x = np.sqrt(np.maximum(x, 0.0))
        return a[0] + x * (a[1] + x * (a[2] + x * a[3]))
    return f
