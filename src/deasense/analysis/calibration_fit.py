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


#: the grid of visco_k on which the viscoelastic-aware map's identification starts
VISCO_KS = tuple(round(0.01 * j, 2) for j in range(-12, 13) if j)
#: and of visco_tau [s]
VISCO_TAUS = (0.01, 0.014, 0.02, 0.028, 0.04, 0.057, 0.08, 0.113, 0.16, 0.226, 0.32)


def static_capacitance(C_hat, k: float, tau: float, T_s: float) -> np.ndarray:
    """The static capacitance C_s of the viscoelastic-aware map
    (:mod:`deasense.core.estimator.viscoelastic_map`) for a whole run of C_hat samples, one per
    sampling period T_s from the run's start: the estimator's recursion, vectorised (for the
    first ``WARM_TIME`` C_s = C_hat)."""
    from scipy.signal import lfilter

    from ..core.estimator.viscoelastic_map import warm_samples
    c = np.asarray(C_hat, dtype=float).ravel()
    x = c.copy()
    n0 = min(warm_samples(T_s), c.size)
    if c.size > n0 and k != 0.0:
        # LP_j = (1 - b) LP_{j-1} + b C_hat_j with b = (T_s / tau) / (1 + k), LP = C_hat at n0 - 1
        b = T_s / tau / (1.0 + k)
        lp = lfilter([b], [1.0, b - 1.0], c[n0:], zi=[(1.0 - b) * c[n0 - 1]])[0]
        prev = np.concatenate(([c[n0 - 1]], lp[:-1]))
        x[n0:] = (c[n0:] + k * prev) / (1.0 + k)
    return x


def fit_viscoelastic_map(C_hat, d, keep, T_s: float) -> tuple[float, float]:
    """(visco_k, visco_tau) identified on a calibration run: the pair whose cubic, refitted on
    the static capacitance, leaves the smallest squared residual on the samples ``keep``.

    ``C_hat``, ``d``: the whole run, one sample per T_s from its start (the recursion needs
    the history); a grid (:data:`VISCO_KS` x :data:`VISCO_TAUS`), then a Nelder-Mead search in
    (k, log tau) from its best point, rounded to 1e-4 and 0.1 ms.
    """
    from scipy.optimize import minimize
    C = np.asarray(C_hat, dtype=float).ravel()
    dd = np.asarray(d, dtype=float).ravel()
    if C.shape != dd.shape:
        raise ParameterError(f"C_hat has {C.size} samples but d has {dd.size}")

    def cost(k, tau):
        cs = static_capacitance(C, k, tau, T_s)[keep]
        f = calibration_map(fit_calibration(cs, dd[keep]))
        return float(np.sum((f(cs) - dd[keep]) ** 2))

    _, k0, tau0 = min((cost(k, tau), k, tau) for k in VISCO_KS for tau in VISCO_TAUS)
    lo, hi = min(VISCO_KS), max(VISCO_KS)
    res = minimize(lambda z: cost(float(np.clip(z[0], lo, hi)), float(np.exp(z[1]))),
                   [k0, np.log(tau0)], method="Nelder-Mead",
                   options={"xatol": 1e-4, "fatol": 0.0, "maxiter": 60,
                            "initial_simplex": [[k0, np.log(tau0)], [k0 + 0.005, np.log(tau0)],
                                                [k0, np.log(tau0) + 0.2]]})
    # rounded (1e-4, 0.1 ms: far below what the residual resolves) so that the shipped values
    # do not depend on the last bits of the machine's arithmetic
    k, tau = round(float(np.clip(res.x[0], lo, hi)), 4), round(float(np.exp(res.x[1])), 4)
    return (k, tau) if cost(k, tau) <= cost(k0, tau0) else (k0, tau0)


def fit_map(C_hat, d, keep, calib_map: int = 0, viscoelastic: bool = False,
            T_s: float = 50e-6) -> tuple[dict, np.ndarray]:
    """The calibration of one configuration on its calibration run: the map ``calib_map``
    selects (the cubic, or the physics map), with ``viscoelastic`` of the static capacitance
    and (visco_k, visco_tau) identified first (:func:`fit_viscoelastic_map`).

    ``C_hat``, ``d``: the whole run; ``keep``: the samples fitted.  Returns (the estimator
    parameters, the capacitance the map reads: C_hat, or C_s for the whole run).
    """
    C = np.asarray(C_hat, dtype=float).ravel()
    dd = np.asarray(d, dtype=float).ravel()
    extra = {}
    if viscoelastic:
        k, tau = fit_viscoelastic_map(C, dd, keep, T_s)
        C = static_capacitance(C, k, tau, T_s)
        extra = {"visco_k": k, "visco_tau": tau}
    fit = fit_physics_map(C[keep], dd[keep]) if calib_map == 1 else fit_calibration(C[keep], dd[keep])
    fit.update(extra)
    return fit, C


#: the part of the calibration run's stroke range below which the drift tracker's fit runs
#: (the bottom well: the membrane crosses the lower 40 % before it snaps through)
DRIFT_WELL = 0.4
#: the drift tracker's ridge, in units of the calibration's mean square force
DRIFT_RIDGE = 10.0


def drift_blocks(C_s, v, M: int, first: int) -> tuple[np.ndarray, np.ndarray]:
    """The sensing-period means of C_s and v^2 the drift tracker
    (:mod:`deasense.core.estimator.drift_tracker`) updates with: periods of M samples from
    the sample ``first`` on."""
    c = np.asarray(C_s, dtype=float).ravel()[first:]
    u = np.asarray(v, dtype=float).ravel()[first:] ** 2
    nb = c.size // M
    return c[:nb * M].reshape(nb, M).mean(axis=1), u[:nb * M].reshape(nb, M).mean(axis=1)


def state_variable_filter(u, fc: float, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The drift tracker's state-variable filter run over a block-rate signal: its output, the
    output's derivative and second derivative (the filter starts at rest at u[0])."""
    from ..core.estimator.drift_tracker import SVF_ZETA, svf_coefficients
    p11, p12, p21, p22, g1, g2 = svf_coefficients(fc, T)
    w = 2.0 * np.pi * fc
    x = np.asarray(u, dtype=float)
    y1, y2 = np.empty_like(x), np.empty_like(x)
    a, b = float(x[0]), 0.0
    for k, xk in enumerate(x.tolist()):
        a, b = p11 * a + p12 * b + g1 * xk, p21 * a + p22 * b + g2 * xk
        y1[k], y2[k] = a, b
    return y1, y2, w * w * (x - y1) - 2.0 * SVF_ZETA * w * y2


def fit_drift_tracker(C_s, v, d, keep, fit: dict, T_s: float, M: int, fc: float = 30.0,
                      start: float = 0.01, first: int = 0) -> dict:
    """The drift tracker's mechanics identified on a calibration run.

    ``C_s``: the static capacitance of the whole run (:func:`static_capacitance`), ``v`` the
    measured voltage, ``d`` the measured stroke (only its range on the samples ``keep`` is
    used: it sets the bottom well, the lower :data:`DRIFT_WELL` of the range), ``fit`` the
    cubic and (visco_k, visco_tau) fitted on that run, ``first`` the sample the tracker's
    first sensing period starts at.  The stroke is the estimator's own, the cubic of C_s, so
    that the map's residual is part of the identified mechanics; the least-squares fit of

        LP[m d'' + c d' + R(d) + b_v d (d^2 - LP_v(d^2))] = LP[v^2 / (2 map'(C_s))]

    over the bottom well's periods gives the drift tracker's parameters (without the
    ``estimator.`` prefix), with its ridge (:data:`DRIFT_RIDGE` times the mean square of the
    force's variation) and the well's capacitance.
    """
    from ..core.estimator.drift_tracker import D_SCALE, R_TERMS
    cb, ub = drift_blocks(C_s, v, M, first)
    T = M * T_s
    cref, a1, a2, a3 = fit["c_ref"], fit["calib_a1"], fit["calib_a2"], fit["calib_a3"]
    x = cb / cref - 1.0
    dh = fit["calib_a0"] + x * (a1 + x * (a2 + x * a3))
    d1 = (a1 + x * (2.0 * a2 + 3.0 * a3 * x)) / cref
    dd = np.asarray(d, dtype=float)[keep]
    d_well = dd.min() + DRIFT_WELL * (dd.max() - dd.min())
    order = np.argsort(dh)
    c_well = float(np.interp(d_well, dh[order], cb[order]))
    k0 = int(np.ceil(start / T - 1e-9))
    sel = (np.arange(cb.size) >= k0) & (cb < c_well)
    if sel.sum() < 10 * (R_TERMS + 3):
        raise ValueError(f"the calibration run has {int(sel.sum())} sensing periods in its "
                         f"bottom well (C below {c_well:.4g} F); the drift tracker needs "
                         f"{10 * (R_TERMS + 3)}")
    d0 = float(dh[sel].mean())
    e = dh * dh
    av = T / fit["visco_tau"]
    ev = np.empty_like(e)
    s = e[0]
    for k, ek in enumerate(e.tolist()):
        s += av * (ek - s)
        ev[k] = s
    F = state_variable_filter(0.5 * ub / d1, fc, T)[0]
    _, vel, acc = state_variable_filter(dh, fc, T)
    dn = (dh - d0) / D_SCALE
    cols = [acc, vel] + [state_variable_filter(dn ** j, fc, T)[0] for j in range(R_TERMS)]
    cols.append(state_variable_filter(dh * (e - ev), fc, T)[0])
    theta, *_ = np.linalg.lstsq(np.array(cols).T[sel], F[sel], rcond=None)
    out = {"drift_m": float(theta[0]), "drift_c": float(theta[1])}
    out.update({f"drift_r{j}": float(theta[2 + j]) for j in range(R_TERMS)})
    out.update({"drift_bv": float(theta[-1]), "drift_d0": d0, "drift_c_well": c_well,
                "drift_ridge": float(DRIFT_RIDGE * np.var(F[sel]))})
    return out


#: the corner frequency [Hz] of the state-variable filter through which the stroke
#: observer's mechanics are fitted (every term alike: no signal is differentiated)
OBSERVER_FC = 30.0
#: the span [s] after the settling time that the observer's fit leaves out (the filters' start)
OBSERVER_SKIP = 0.05


def map_slope(d, fit: dict, calib_map: int) -> np.ndarray:
    """dC/dd [F/m] of the calibration map ``fit`` at the strokes ``d``: the map inverted by
    Newton's method, its argument's capacitance differentiated (as the stroke observer does
    sample by sample)."""
    cref, a0, a1, a2, a3 = (fit[k] for k in ("c_ref", "calib_a0", "calib_a1", "calib_a2",
                                             "calib_a3"))
    d = np.asarray(d, dtype=float)
    x = (d - a0) / a1
    for _ in range(50):
        mp = a1 + x * (2.0 * a2 + 3.0 * a3 * x)
        x = x + (d - (a0 + x * (a1 + x * (a2 + x * a3)))) / mp
    mp = a1 + x * (2.0 * a2 + 3.0 * a3 * x)
    if not np.all(mp > 0.0):
        raise ParameterError("the calibration map does not rise with C over the calibration "
                             "run's strokes: the stroke observer cannot take its slope")
    return (2.0 * cref * x if calib_map == 1 else cref) / mp


def fit_stroke_observer(d, v, i, Rs_hat, keep, fit: dict, calib_map: int, T_s: float,
                        fc: float = OBSERVER_FC) -> dict:
    """The stroke observer's mechanics identified on a calibration run's records (row k: the
    outputs after the sample of row k - 1, as the co-simulation records them).

    ``d`` the laser's stroke, ``v``, ``i`` the measured voltage and current, ``Rs_hat`` the
    estimator's series resistance, ``keep`` the samples after the settling time, ``fit`` the
    calibration map (``calib_map``) fitted on the same run.  The force is the one the observer
    computes, F_el = v_C^2 / 2 map_slope(d) with v_C = v - Rs_hat i as the observer sees it,
    and the least-squares fit of

        LP[m d'' + c d' + R(d) + b_v d (d^2 - e_v)] = LP[F_el]

    (LP the state-variable filter at ``fc``, applied to every term) gives m, c, R's eight
    coefficients and b_v; the film's relaxation time is the one of least residual
    (a bounded scalar search).  Returns the observer's parameters, without the
    ``estimator.`` prefix.
    """
    from scipy.optimize import minimize_scalar
    from scipy.signal import lfilter
    from ..core.estimator.stroke_observer import D_SCALE, R_TERMS
    d = np.asarray(d, dtype=float)
    v, i, Rs_hat = (np.asarray(a, dtype=float) for a in (v, i, Rs_hat))
    vc = np.empty_like(d)
    vc[0] = v[0]
    vc[1:] = v[:-1] - Rs_hat[1:] * i[:-1]
    F = state_variable_filter(0.5 * vc * vc * map_slope(d, fit, calib_map), fc, T_s)[0]
    _, vel, acc = state_variable_filter(d, fc, T_s)
    t = np.arange(d.size) * T_s
    sel = np.asarray(keep, dtype=bool) & (t >= t[np.argmax(keep)] + OBSERVER_SKIP)
    if sel.sum() < 100 * (R_TERMS + 3):
        raise ValueError(f"the calibration run has {int(sel.sum())} samples for the stroke "
                         f"observer's fit; it needs {100 * (R_TERMS + 3)}")
    d0 = float(d[sel].mean())
    dn = (d - d0) / D_SCALE
    base = [acc, vel] + [state_variable_filter(dn ** j, fc, T_s)[0] for j in range(R_TERMS)]
    e = d * d

    def solve(tau):
        # e_v as the observer has it: the strain low-passed up to the sample before
        a = T_s / tau
        ev = np.empty_like(e)
        ev[0] = e[0]
        ev[1:] = lfilter([a], [1.0, a - 1.0], e[:-1], zi=[(1.0 - a) * e[0]])[0]
        A = np.array(base + [state_variable_filter(d * (e - ev), fc, T_s)[0]]).T[sel]
        theta, *_ = np.linalg.lstsq(A, F[sel], rcond=None)
        return theta, float(np.sqrt(np.mean((F[sel] - A @ theta) ** 2)))

    best = minimize_scalar(lambda lt: solve(10.0 ** lt)[1], bounds=(np.log10(max(20.0 * T_s, 1e-3)), 1.0),
                           method="bounded", options={"xatol": 1e-3})
    tau = float(10.0 ** best.x)
    theta, _ = solve(tau)
    if not theta[0] > 0.0:
        raise ValueError(f"the stroke observer's fit gives a moving mass of {theta[0]!r} kg: the "
                         f"calibration run does not excite the mechanics")
    out = {"obs_m": float(theta[0]), "obs_c": float(theta[1])}
    out.update({f"obs_r{j}": float(theta[2 + j]) for j in range(R_TERMS)})
    out.update({"obs_bv": float(theta[-1]), "obs_tau_v": tau, "obs_d0": d0})
    return out
