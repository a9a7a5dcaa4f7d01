"""Capacitance-to-stroke calibration (Sec. III.C, IV.B): the paper's third-order polynomial,
or the physics map of the cone (the best configuration's, docs/BEST.md).

``calib_map`` = 0, the paper's polynomial in the relative deviation x::

    x = C_hat / c_ref - 1,   d_hat = a0 + a1 x + a2 x^2 + a3 x^3   [m]

Writing the polynomial in x rather than in C itself keeps the basis well conditioned:
C ~ 1e-10 F would make the columns of [1, C, C^2, C^3] span 30 decades, x is O(0.1).

``calib_map`` = 1, the physics map: the plant's cone has C(d) = C0 (1 + d^2 / w^2), so
d = w sqrt(C/C0 - 1).  With ``c_ref`` the (fitted) flat-membrane capacitance::

    s = sqrt(max(C_hat / c_ref - 1, 0)),   d_hat = a0 + a1 s + a2 s^2 + a3 s^3   [m]

(a1 = w and a0 = a2 = a3 = 0 for the ideal cone; the fit on the calibration run also absorbs
the estimator's constant C factor into c_ref and a stroke offset into a0.)  A cubic in C
cannot follow the square root's steep start near the flat membrane: over the 2.3-5.6 mm
calibration stroke its residual is 0.6 %, the physics map's is set by the filter delay only.

The evaluation is standard library only (it runs inside the FMU); the least-squares fits are
offline (:mod:`deasense.analysis.calibration_fit`).
"""
from __future__ import annotations

import math

#: calib_map choices (the estimator's parameter of that name).
MAPS = {0: "cubic polynomial in x = C_hat/c_ref - 1 (paper)",
        1: "physics map of the cone: polynomial in s = sqrt(max(C_hat/c_ref - 1, 0))"}


def polynomial(C_hat: float, c_ref: float, a0: float, a1: float, a2: float, a3: float) -> float:
    """d_hat [m] for one capacitance estimate C_hat [F] (Horner form, ``calib_map`` 0)."""
    x = C_hat / c_ref - 1.0
    return a0 + x * (a1 + x * (a2 + x * a3))


def physics_map(C_hat: float, c_ref: float, a0: float, a1: float, a2: float, a3: float) -> float:
    """d_hat [m] for one capacitance estimate C_hat [F] by the cone's map (``calib_map`` 1)."""
    x = C_hat / c_ref - 1.0
    s = math.sqrt(x) if x > 0.0 else 0.0
    return a0 + s * (a1 + s * (a2 + s * a3))


#: calib_map -> the function evaluating that map
FUNCTIONS = {0: polynomial, 1: physics_map}


def stroke(C_hat: float, c_ref: float, a0: float, a1: float, a2: float, a3: float,
           calib_map: int = 0) -> float:
    """d_hat [m] by the map ``calib_map`` selects (0 polynomial, 1 physics map)."""
    return FUNCTIONS[calib_map](C_hat, c_ref, a0, a1, a2, a3)
