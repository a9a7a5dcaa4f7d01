"""The RLS kernel of the RC series models: 2 (forward Euler, (20)) and 5 (trapezoidal rule
prewarped at f_e).

Regression (:mod:`.models`): y_k = v_k - v_{k-1}, phi_k = R0 [i_k, i_{k-1}] after the
prefilter F(z) (24)-(26), theta = [theta_1, theta_2] with (20)
C = T_s / (theta_1 + theta_2), R_s = R0 theta_1; model 5: C = 2K / (theta_1 + theta_2),
R_s = R0 (theta_1 - theta_2) / 2 with K the prewarped half step.

Two options ahead of the prefilter, both off in the paper's estimator:

* ``tau_hp`` > 0: a first-order high-pass on v and i that removes the slow actuation
  current and the C-dot v current the constant-C regression (20) misreads as capacitance;
* ``v_clean_tau`` > 0 (with the high-pass): the voltage regressor is the sensing injection
  alone, its phasor at f_e averaged from the demodulated second difference of v, so the
  voltage channel's noise drops out.

Standard library only: this module runs inside the estimator FMU (the structure it shares
with the other kernels: :mod:`.kernel_common`).
"""
from __future__ import annotations

import math

from .excitation import monitor_events
from .kernel_common import constants, floats, refuse
from .models import R_SCALE
from .post_filter import post_filter


def rc_series_kernel(core, p: dict, M: int, t0: float) -> tuple:
    """Models 2 (20) and 5 (prewarped trapezoidal): y = dv, phi = R0 [i_k, i_{k-1}].

    Returns ``(step, get, put, time)``: ``step(t, h, v, i)`` processes one sample and sets
    the core's outputs; ``get()`` / ``put(state)`` the kernel state; ``time()`` where the
    last step ended.
    """
    c = constants(p, M)
    lo, hi, Ts, b, imu = c["lo"], c["hi"], c["Ts"], c["b"], c["imu"]
    bounded, p0, lim = c["bounded"], c["p0"], 2.0 * c["p_max"]
    kC, den_min = c["kC"], c["den_min"]
    tol2, rt2 = c["tol2"], c["rt2"]
    trap = p["model"] == 5
    ah = c["ah"]                   # high-pass (tau_hp): y = ah (y + x - x_last)
    hp = ah > 0.0
    hv = hc = 0.0                  # high-passed v [V], i [A]
    lv = lc = 0.0                  # their last inputs
    # v_clean_tau: the injection's phasor from the demodulated second difference of v
    bmin = c["vclean"]
    clean = bmin > 0.0
    wk = 2.0 * math.pi * p["f_e"] * Ts
    cosT = [math.cos(wk * k) for k in range(M)]
    sinT = [math.sin(wk * k) for k in range(M)]
    g = 1.0 / (1.0 - complex(math.cos(wk), -math.sin(wk))) ** 2
    gr, gi = g.real, g.imag
    ph = 0                         # phase index k mod M of this sample
    Ar = Ai = 0.0                  # averaged phasor of 2 d2v e^{-j w k} [V]
    v1 = v2 = 0.0                  # the last two measured voltages [V]
    ncnt = 0                       # samples averaged so far (cumulative start)
    R0 = R_SCALE
    hR0 = 0.5 * R_SCALE
    C0 = p["C_init"]

    tn = float(t0)
    primed = 0
    fv = fi = 0.0
    t1, t2 = c["theta"]
    P11 = P22 = p0
    P12 = 0.0
    C = C0
    post, rest, post_get, post_check, post_put = post_filter(core, c, M, C0)
    n_reset = 0

    def state():
        return (t1, t2, P11, P12, P22, C)

    def restore(back):
        nonlocal t1, t2, P11, P12, P22, C
        t1, t2, P11, P12, P22, C = back

    event, mon_get, mon_check, mon_put, jq = monitor_events(core, c, p, M, state, restore, rest)
    jp = 0                         # samples of the current sensing period (excitation.py)
    ee = 0.0                       # their current-regressor energy [V^2]
    il = 0.0                       # the last current [A]
    ex = 1                         # RLS updating (1) or estimates held (0)

    def step(t, h, v, i):
        nonlocal tn, primed, fv, fi, t1, t2, P11, P12, P22, C, n_reset
        nonlocal jp, ee, il, ex, jq, hv, hc, lv, lc
        nonlocal ph, Ar, Ai, v1, v2, ncnt
        dt = t - tn
        if not (lo <= h <= hi and dt * dt <= tol2 + rt2 * tn * tn and (v - v + i - i) == 0.0):
            refuse(t, h, v, i, Ts, tn)
        tn = t + h
        if not primed:
            if hp:                 # the high-pass at rest at this sample: output 0
                lv = 0.0 if clean else v
                lc = i
                fv = fi = 0.0
                v1 = v2 = v
                ph = 1
            else:
                fv = v
                fi = i * R0
            il = i
            primed = 1
            return
        # prefilter (24)-(26) on v and i; y' and phi' follow exactly (kernel_common)
        if hp:                     # slow currents removed ahead of the prefilter
            if clean:              # the injection alone, from its averaged phasor
                d2 = v - 2.0 * v1 + v2
                v2 = v1
                v1 = v
                co = cosT[ph]
                si = sinT[ph]
                ncnt += 1
                bb = bmin if ncnt * bmin >= 1.0 else 1.0 / ncnt
                Ar += bb * (2.0 * d2 * co - Ar)
                Ai += bb * (-2.0 * d2 * si - Ai)
                ph += 1
                if ph == M:
                    ph = 0
                vin = (Ar * gr - Ai * gi) * co - (Ar * gi + Ai * gr) * si
                hv = ah * (hv + vin - lv)
                lv = vin
            else:
                hv = ah * (hv + v - lv)
                lv = v
            hc = ah * (hc + i - lc)
            lc = i
            fvn = fv + b * (hv - fv)
            p1 = fi + b * (hc * R0 - fi)
        else:
            fvn = fv + b * (v - fv)
            p1 = fi + b * (i * R0 - fi)
        p2 = fi
        y = fvn - fv
        fv = fvn
        fi = p1
        jp += 1
        if jp == jq or i == il:    # an event of the excitation monitor
            ex, jp, ee, jq = event(t, i, il, jp, ee, p1, ex)
        else:
            ee += p1 * p1
        il = i
        if not ex:                 # held: no update, no wind-up
            core.residual = y - (t1 * p1 + t2 * p2)
            return
        # RLS (12)
        g1 = P11 * p1 + P12 * p2
        g2 = P12 * p1 + P22 * p2
        e = y - (t1 * p1 + t2 * p2)
        s = 1.0 / (1.0 + p1 * g1 + p2 * g2)
        k = e * s
        n1 = t1 + g1 * k
        n2 = t2 + g2 * k
        q11 = (P11 - g1 * g1 * s) * imu
        q12 = (P12 - g1 * g2 * s) * imu
        q22 = (P22 - g2 * g2 * s) * imu
        if bounded:
            tr = q11 + q22
            if tr > lim:
                f = lim / tr
                q11 *= f
                q12 *= f
                q22 *= f
            if not (q11 > 0.0 and q11 * q22 > q12 * q12):
                q11 = q22 = p0
                q12 = 0.0
        elif not (q11 > 0.0 and q11 * q22 > q12 * q12):   # plain form: P collapsed (rls.py)
            q11 = q22 = p0
            q12 = 0.0
            n_reset += 1
            core.rls_resets = n_reset
        chk = n1 + n2 + q11 + q22
        if chk - chk == 0.0:
            t1 = n1
            t2 = n2
            P11 = q11
            P12 = q12
            P22 = q22
        else:                      # non-finite update (wind-up overflow): discard it
            P11 = P22 = p0
            P12 = 0.0
            n_reset += 1
            core.rls_resets = n_reset
        # extraction: (20) C = T_s/(theta1+theta2), Rs = theta1; model 5: 2K/(..), (theta1-theta2)/2
        den = t1 + t2
        if den > den_min:          # otherwise singular: hold C
            C = kC / den
        post(C)                    # post filter (29)/(28), C_hat, C_raw, d_hat
        core.Rs_hat = hR0 * (t1 - t2) if trap else R0 * t1
        core.residual = e

    def get():
        st = {"time": tn, "primed": primed, "fv": fv, "fi": fi, "theta": [t1, t2],
              "P": [P11, P12, P22], "C_raw": C, "n_reset": n_reset, **post_get(),
              "excitation": mon_get(jp, ee, il, ex)}
        if hp:
            st["high_pass"] = [hv, hc, lv, lc]
        if clean:
            st["v_clean"] = [ph, Ar, Ai, v1, v2, ncnt]
        return st

    def put(st):
        nonlocal tn, primed, fv, fi, t1, t2, P11, P12, P22, C, n_reset
        nonlocal jp, ee, il, ex, jq, hv, hc, lv, lc
        nonlocal ph, Ar, Ai, v1, v2, ncnt
        th = floats(st["theta"], 2, "theta")
        cst = floats(st["v_clean"], 6, "v_clean") if clean else None
        hst = floats(st["high_pass"], 4, "high_pass") if hp else None
        P = floats(st["P"], 3, "P")
        pst = post_check(st)
        mst = mon_check(st["excitation"], 6)
        tn, primed, fv, fi = float(st["time"]), int(st["primed"]), float(st["fv"]), float(st["fi"])
        t1, t2 = th
        P11, P12, P22 = P
        if hp:
            hv, hc, lv, lc = hst
        if clean:
            ph, Ar, Ai, v1, v2, ncnt = int(cst[0]) % M, cst[1], cst[2], cst[3], cst[4], int(cst[5])
        C = float(st["C_raw"])
        post_put(pst)
        n_reset = int(st["n_reset"])
        jp, ee, il, ex, jq = mon_put(mst)

    return step, get, put, lambda: tn
