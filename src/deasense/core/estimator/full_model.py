"""The RLS kernel of the full model 1 (7): the DEA as C with series R_s and leakage R_l.

Regression (:mod:`.models`): y_k = v_k - v_{k-1}, phi_k = [v_{k-1}, R0 i_k, R0 i_{k-1}] after
the prefilter F(z) (24)-(26), theta_1 shifted by -1; extraction (14):
T_s / C = (1 + theta_1) theta_2 + theta_3, R_s = R0 theta_2, R_l = R0 (T_s / C) / -theta_1
(capped at 1e15 Ohm).

Standard library only: this module runs inside the estimator FMU (the structure it shares
with the other kernels: :mod:`.kernel_common`).
"""
from __future__ import annotations

from .excitation import monitor_events
from .kernel_common import constants, floats, refuse
from .models import R_SCALE, RL_MAX
from .post_filter import post_filter


def full_model_kernel(core, p: dict, M: int, t0: float) -> tuple:
    """Model 1 (7): y = dv, phi = [v_{k-1}, R0 i_k, R0 i_{k-1}], theta_1 shifted by -1.

    Returns ``(step, get, put, time)`` as :func:`.rc_series.rc_series_kernel`.
    """
    c = constants(p, M)
    lo, hi, Ts, b, imu = c["lo"], c["hi"], c["Ts"], c["b"], c["imu"]
    bounded, p0, lim = c["bounded"], c["p0"], 3.0 * c["p_max"]
    kC, den_min = c["kC"], c["den_min"]
    tol2, rt2 = c["tol2"], c["rt2"]
    R0 = R_SCALE
    C0 = p["C_init"]

    tn = float(t0)
    primed = 0
    fv = fi = 0.0
    t1, t2, t3 = c["theta"]
    P11 = P22 = P33 = p0
    P12 = P13 = P23 = 0.0
    C = C0
    post, rest, post_get, post_check, post_put = post_filter(core, c, M, C0)
    n_reset = 0

    def state():
        return (t1, t2, t3, P11, P12, P13, P22, P23, P33, C)

    def restore(back):
        nonlocal t1, t2, t3, P11, P12, P13, P22, P23, P33, C
        t1, t2, t3, P11, P12, P13, P22, P23, P33, C = back

    event, mon_get, mon_check, mon_put, jq = monitor_events(core, c, p, M, state, restore, rest)
    jp = 0
    ee = 0.0
    il = 0.0
    ex = 1

    def step(t, h, v, i):
        nonlocal tn, primed, fv, fi, t1, t2, t3, P11, P12, P13, P22, P23, P33, C
        nonlocal n_reset, jp, ee, il, ex, jq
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
        p2 = fi + b * (i * R0 - fi)
        p1 = fv
        p3 = fi
        y = fvn - fv
        fv = fvn
        fi = p2
        jp += 1
        if jp == jq or i == il:    # an event of the excitation monitor
            ex, jp, ee, jq = event(t, i, il, jp, ee, p2, ex)
        else:
            ee += p2 * p2
        il = i
        if not ex:
            core.residual = y - (t1 * p1 + t2 * p2 + t3 * p3)
            return
        g1 = P11 * p1 + P12 * p2 + P13 * p3
        g2 = P12 * p1 + P22 * p2 + P23 * p3
        g3 = P13 * p1 + P23 * p2 + P33 * p3
        e = y - (t1 * p1 + t2 * p2 + t3 * p3)
        s = 1.0 / (1.0 + p1 * g1 + p2 * g2 + p3 * g3)
        k = e * s
        n1 = t1 + g1 * k
        n2 = t2 + g2 * k
        n3 = t3 + g3 * k
        q11 = (P11 - g1 * g1 * s) * imu
        q12 = (P12 - g1 * g2 * s) * imu
        q13 = (P13 - g1 * g3 * s) * imu
        q22 = (P22 - g2 * g2 * s) * imu
        q23 = (P23 - g2 * g3 * s) * imu
        q33 = (P33 - g3 * g3 * s) * imu
        if bounded:
            tr = q11 + q22 + q33
            if tr > lim:
                f = lim / tr
                q11 *= f; q12 *= f; q13 *= f; q22 *= f; q23 *= f; q33 *= f
        m2 = q11 * q22 - q12 * q12
        det = q11 * (q22 * q33 - q23 * q23) - q12 * (q12 * q33 - q23 * q13) + q13 * (q12 * q23 - q22 * q13)
        if not (q11 > 0.0 and m2 > 0.0 and det > 0.0):
            q11 = q22 = q33 = p0
            q12 = q13 = q23 = 0.0
            if not bounded:        # plain form: P collapsed (rls.py)
                n_reset += 1
                core.rls_resets = n_reset
        chk = n1 + n2 + n3 + q11 + q22 + q33
        if chk - chk == 0.0:
            t1 = n1; t2 = n2; t3 = n3
            P11 = q11; P12 = q12; P13 = q13; P22 = q22; P23 = q23; P33 = q33
        else:
            P11 = P22 = P33 = p0
            P12 = P13 = P23 = 0.0
            n_reset += 1
            core.rls_resets = n_reset
        # extraction (14): T_s/C = theta1 theta2 + theta3, Rl = (T_s/C)/(1 - theta1)
        den = (1.0 + t1) * t2 + t3
        if den > den_min:
            C = kC / den
        Rl = RL_MAX
        if den > 0.0 and -t1 * RL_MAX > R0 * den:
            Rl = R0 * den / -t1
        post(C)                    # post filter (29)/(28), C_hat, C_raw, d_hat
        core.Rs_hat = R0 * t2
        core.Rl_hat = Rl
        core.residual = e

    def get():
        return {"time": tn, "primed": primed, "fv": fv, "fi": fi, "theta": [t1, t2, t3],
                "P": [P11, P12, P13, P22, P23, P33],
                "C_raw": C, **post_get(), "n_reset": n_reset,
                "excitation": mon_get(jp, ee, il, ex)}

    def put(st):
        nonlocal tn, primed, fv, fi, t1, t2, t3, P11, P12, P13, P22, P23, P33, C
        nonlocal n_reset, jp, ee, il, ex, jq
        th = floats(st["theta"], 3, "theta")
        P = floats(st["P"], 6, "P")
        pst = post_check(st)
        mst = mon_check(st["excitation"], 10)
        tn, primed, fv, fi = float(st["time"]), int(st["primed"]), float(st["fv"]), float(st["fi"])
        t1, t2, t3 = th
        P11, P12, P13, P22, P23, P33 = P
        C = float(st["C_raw"])
        post_put(pst)
        n_reset = int(st["n_reset"])
        jp, ee, il, ex, jq = mon_put(mst)

    return step, get, put, lambda: tn
