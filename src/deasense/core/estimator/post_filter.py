"""Post filter of the capacitance (Sec. III.C) and the calibration map, as the kernels run it.

``post_filter`` = 1: the comb (29) over M = 1/(T_s f_e) samples; 2: the notch (28) at f_e
with unit DC gain; 3: the comb, then the constant-velocity Kalman filter of
:mod:`.comb_kalman`; 0: none.  Then the calibration map (:mod:`.calibration`) -> ``d_hat``.
For a non-integer M (``comb_fractional`` = 1) :func:`fractional_comb` follows the kernel
instead.

Standard library only: this module runs inside the estimator FMU.
"""
from __future__ import annotations

import math
from math import fsum

from .calibration import FUNCTIONS as CALIBRATION_MAPS
from .comb_kalman import CombKalman
from .filters import FractionalComb
from .kernel_common import floats


def notch_rest(notch: tuple, x0: float) -> tuple:
    """The notch (28) state (s1, s2) of a constant input x0 (its output then x0)."""
    b0, b1, b2, a1, a2 = notch
    s2 = (b2 - a2) * x0
    return (b1 - a1) * x0 + s2, s2


def post_filter(core, c: dict, M: int, x0: float):
    """The tail every kernel shares: post filter of C_raw -> C_hat (comb (29), M taps, with an
    exact re-summation once per period so the running sum cannot drift; notch (28); or none),
    then the calibration map -> d_hat.  Arithmetic as the reference comb and notch of the
    tests and :func:`.calibration.polynomial` (bit-identical) / :func:`.calibration.physics_map`
    (to rounding: the tail multiplies by 1/c_ref); post filter 3 is :class:`.CombKalman`.

    Returns ``post(C)`` (one call per sample, it sets ``C_raw``, ``C_hat`` and ``d_hat`` on
    the core), ``rest(x)`` (the filter at rest at x, after a hold), and the filter's part of
    the kernel state: ``get()``, ``check(state)`` (validates, changes nothing) and
    ``put(checked)``.
    """
    pf, icref = c["pf"], c["icref"]
    nb0, nb1, nb2, na1, na2 = notch = c["notch"]
    a0, a1, a2, a3 = c["calib"]
    invM = 1.0 / M
    ring = [x0] * M
    j = 0
    sc = fsum(ring)
    s1, s2 = notch_rest(notch, x0)

    phys = c["cmap"] == 1          # the physics map: s = sqrt(max(x, 0)) in place of x
    sqrt = math.sqrt
    if pf == 1:
        def post(C):
            nonlocal j, sc
            sc += C - ring[j]
            ring[j] = C
            j += 1
            if j == M:             # exact re-summation once per period: no drift
                j = 0
                sc = fsum(ring)
            Ch = sc * invM
            x = Ch * icref - 1.0
            if phys:
                x = sqrt(x) if x > 0.0 else 0.0
            core.C_hat = Ch
            core.C_raw = C
            core.d_hat = a0 + x * (a1 + x * (a2 + x * a3))
    elif pf == 2:
        def post(C):
            nonlocal s1, s2
            Ch = nb0 * C + s1
            s1 = nb1 * C - na1 * Ch + s2
            s2 = nb2 * C - na2 * Ch
            x = Ch * icref - 1.0
            if phys:
                x = sqrt(x) if x > 0.0 else 0.0
            core.C_hat = Ch
            core.C_raw = C
            core.d_hat = a0 + x * (a1 + x * (a2 + x * a3))
    else:
        def post(C):
            x = C * icref - 1.0
            if phys:
                x = sqrt(x) if x > 0.0 else 0.0
            core.C_hat = C
            core.C_raw = C
            core.d_hat = a0 + x * (a1 + x * (a2 + x * a3))
    kal = None
    if pf == 3:
        kal = CombKalman(core, c, M, ring, x0)
        post = kal.step
        core.comb_output = kal.comb    # read once per period (charge fusion's cf_comb_lag)

    def rest(x):
        nonlocal j, sc, s1, s2
        ring[:] = [x] * M
        j = 0
        sc = fsum(ring)
        s1, s2 = notch_rest(notch, x)
        if pf == 3:
            kal.put(kal.rest_state(x))

    def get():
        st = {"ring": list(ring), "j": j, "comb_sum": sc, "notch": [s1, s2]}
        if pf == 3:
            st["kalman"] = kal.get()
        return st

    def check(st):
        return (floats(st["ring"], M, "ring"), int(st["j"]), float(st["comb_sum"]),
                floats(st["notch"], 2, "notch"),
                floats(st["kalman"], kal.size, "kalman") if pf == 3 else None)

    def put(checked):
        nonlocal j, sc, s1, s2
        rg, j, sc, (s1, s2), kalst = checked
        ring[:] = rg               # post() holds a reference to this very list
        if pf == 3:
            kal.put(kalst)

    return post, rest, get, check, put


def fractional_comb(core, p: dict, kernel: tuple, m: float) -> tuple:
    """The kernel (run without post filter) followed by a :class:`.filters.FractionalComb` of
    length m on C_raw -> C_hat, d_hat: the comb (29) for a non-integer M = 1/(T_s f_e)
    (``comb_fractional`` = 1; 600 Hz sensing at 20 kHz)."""
    kstep, kget, kput = kernel
    use = p["post_filter"] == 1
    fc = FractionalComb(m, p["C_init"])
    cref, a0, a1, a2, a3 = p["c_ref"], p["calib_a0"], p["calib_a1"], p["calib_a2"], p["calib_a3"]
    dmap = CALIBRATION_MAPS[p["calib_map"]]
    first = [1]

    def step(t, h, v, i):
        kstep(t, h, v, i)          # raises before any change on a refused sample
        if first[0]:               # the kernel's priming sample leaves the outputs alone
            first[0] = 0
            return
        if use:
            ch = fc.step(core.C_raw)
            core.C_hat = ch
            core.d_hat = dmap(ch, cref, a0, a1, a2, a3)

    def get():
        st = kget()
        st["fractional_comb"] = dict(fc.get_state(), first=first[0])
        return st

    def put(st):
        fst = st["fractional_comb"]
        kput(st)
        fc.set_state(fst)
        first[0] = int(fst["first"])

    return step, get, put
