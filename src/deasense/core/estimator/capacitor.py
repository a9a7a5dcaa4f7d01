"""The RLS kernel of the pure-capacitor models: 3 (forward Euler, (23)) and 4 (backward Euler).

Regression (:mod:`.models`): y_k = v_k - v_{k-1}, phi_k = R0 i_{k-1} (model 3) or R0 i_k
(model 4) after the prefilter F(z) (24)-(26); one parameter theta = T_s / (R0 C), so
C = T_s / (R0 theta) (23).  R_s and R_l are not estimated (their outputs are 0).

Standard library only: this module runs inside the estimator FMU (the structure it shares
with the other kernels: :mod:`.kernel_common`).
"""
from __future__ import annotations

from .excitation import monitor_events
from .kernel_common import constants, floats, refuse
from .models import R_SCALE
from .post_filter import post_filter


def capacitor_kernel(core, p: dict, M: int, t0: float) -> tuple:
    """Models 3 (23) and 4 (backward Euler): y = dv, phi = R0 i_{k-1} (3) or R0 i_k (4).

    Returns ``(step, get, put, time)`` as :func:`.rc_series.rc_series_kernel`.
    """
    c = constants(p, M)
    lo, hi, Ts, b, imu = c["lo"], c["hi"], c["Ts"], c["b"], c["imu"]
    bounded, p0, lim = c["bounded"], c["p0"], c["p_max"]
    kC, den_min = c["kC"], c["den_min"]
    tol2, rt2 = c["tol2"], c["rt2"]
    backward = p["model"] == 4
    R0 = R_SCALE
    C0 = p["C_init"]

    tn = float(t0)
    primed = 0
    fv = fi = 0.0
    (t1,) = c["theta"]
    P11 = p0
    C = C0
    post, rest, post_get, post_check, post_put = post_filter(core, c, M, C0)
    n_reset = 0

    def state():
        return (t1, P11, C)

    def restore(back):
        nonlocal t1, P11, C
        t1, P11, C = back

    event, mon_get, mon_check, mon_put, jq = monitor_events(core, c, p, M, state, restore, rest)
    jp = 0
    ee = 0.0
    il = 0.0
    ex = 1

    def step(t, h, v, i):
        nonlocal tn, primed, fv, fi, t1, P11, C, n_reset, jp, ee, il, ex, jq
        dt = t - tn
        if not (lo <= h <= hi and dt * dt <= tol2 + rt2 * tn * tn and (v - v + i - i) == 0.0):
            refuse(t, h, v, i, Ts, tn)
        tn = t + h
        if not primed:
            fv = v
            fi = i * R0
            il = i
            primed = 1
            return
        fvn = fv + b * (v - fv)
        fin = fi + b * (i * R0 - fi)
        p1 = fin if backward else fi
        y = fvn - fv
        fv = fvn
        fi = fin
        jp += 1
        if jp == jq or i == il:    # an event of the excitation monitor
            ex, jp, ee, jq = event(t, i, il, jp, ee, fin, ex)
        else:
            ee += fin * fin
        il = i
        if not ex:
            core.residual = y - t1 * p1
            return
        g1 = P11 * p1
        e = y - t1 * p1
        s = 1.0 / (1.0 + p1 * g1)
        n1 = t1 + g1 * e * s
        q11 = (P11 - g1 * g1 * s) * imu
        if bounded:
            if q11 > lim:
                q11 = lim
            if not q11 > 0.0:
                q11 = p0
        elif not q11 > 0.0:
            q11 = p0
            n_reset += 1
            core.rls_resets = n_reset
        chk = n1 + q11
        if chk - chk == 0.0:
            t1 = n1
            P11 = q11
        else:
            P11 = p0
            n_reset += 1
            core.rls_resets = n_reset
        if t1 > den_min:           # (23): C = T_s / theta
            C = kC / t1
        post(C)                    # post filter (29)/(28), C_hat, C_raw, d_hat
        core.residual = e

    def get():
        return {"time": tn, "primed": primed, "fv": fv, "fi": fi, "theta": [t1], "P": [P11],
                "C_raw": C, **post_get(), "n_reset": n_reset,
                "excitation": mon_get(jp, ee, il, ex)}

    def put(st):
        nonlocal tn, primed, fv, fi, t1, P11, C, n_reset, jp, ee, il, ex, jq
        th = floats(st["theta"], 1, "theta")
        P = floats(st["P"], 1, "P")
        pst = post_check(st)
        mst = mon_check(st["excitation"], 3)
        tn, primed, fv, fi = float(st["time"]), int(st["primed"]), float(st["fv"]), float(st["fi"])
        (t1,) = th
        (P11,) = P
        C = float(st["C_raw"])
        post_put(pst)
        n_reset = int(st["n_reset"])
        jp, ee, il, ex, jq = mon_put(mst)

    return step, get, put, lambda: tn
