"""Charge fusion (``charge_fusion`` = 1, in the best configuration): C from the charge the measured current
carries, anchored by the RLS estimate.

The RLS of Sec. III reads C from the sensing injection alone: about 60 V of the 100 V sine
across C, while the actuation puts up to 2.4 kV on it.  The whole current carries C, though.
With the RC model of the plant (eq. (3), Fig. 2) and the film's leakage ``Rl C = tau_l``
(constant: the film is a resistor and a capacitor of the same geometry)::

    i = dq/dt + q / tau_l,        v = Rs i + q / C,     so     C = q / (v - Rs i)

at every instant, whatever C does in between: no regression window, no delay.  The charge q
comes from integrating the measured current (trapezoidal rule, with the leakage), so it is
known up to an offset b (the unknown start charge, the integrated current noise, a wrong
tau_l); the RLS output (the anchor, ``C_a``) measures that offset once per sensing period:
``b_meas = q - C_a u``.  A two-state Kalman filter tracks [b, g] (g the error of 1/tau_l: the
offset grows by ``g q T`` over a period T) with

* process noise: the current channel's own noise, ``i_noise T_s`` of charge per sample
  (a random walk), and ``cf_leak_noise`` on g;
* measurement noise: ``u^2 (cf_anchor_noise^2 + (cf_motion dC/dt)^2)``: the anchor is a
  capacitance, so its error is an error u C_a in charge; during motion its lag and shape
  error grow with the rate, so the snap-throughs hardly move b.

The output blends the charge path with the anchor by voltage, without dividing by a small u::

    C_hat = notch( [u (q - b) + u0^2 C_a] / (u^2 + u0^2) ),     u = v - Rs_a i

(``cf_u0``): at a few hundred volts the charge path's relative noise (integrated current
noise over q = C u) is larger than the RLS's, at kilovolts it is far smaller.  ``Rs_a`` is
the RLS's own Rs estimate averaged over ``cf_rs_tau``; model 5 (the prewarped trapezoidal
regression) is required because it is the exact discrete model of a sine-driven RC, so its
C and Rs are unbiased at f_e (model 2's are biased by -0.8 % and +13 %: the anchor's scale
would disagree with the charge path's, and a wrong Rs puts a ripple at f_e into u).  The
ripple an Rs error still leaves is at f_e: a notch at f_e (pole radius ``cf_notch``) takes it
out at about T_s of low-frequency delay.

What measures b (``cf_comb_lag``): by default the post filter's output C_hat, the anchor of the
blend.  That output is smoothed by the Kalman filter of post filter 3, so its error is
correlated over several periods (the filter above counts each period as a fresh measurement)
and in motion it is a lag and an overshoot that vary with the acceleration.  With
``cf_comb_lag`` > 0 b is measured against the comb output ahead of that Kalman filter instead:
one sensing period of the RLS, its noise white from one period to the next (an efficient
single-window estimate, ERROR_BUDGET.md section 4) and its error in motion a delay, the comb's,
prefilter's and RLS's 0.8 ms.  The charge and the voltage it is compared with are those of
``cf_comb_lag`` earlier (a snapshot D samples before the period's end, D < M), and the offset
is carried forward by the leakage over those D samples, ``b = a^D (q_s - C_comb u_s)``
(C_comb: the post filter's ``comb_output()``, read at the period's end).

Until the anchor has been excited for ``WARM_PERIODS`` sensing periods, b is set from it
directly (the RLS is still converging from C_init); while the excitation monitor holds the
anchor (``excited`` = 0) b is not updated and the charge path carries on.

Standard library only: this module runs inside the Estimator FMU.
"""
from __future__ import annotations

import math

from .calibration import FUNCTIONS as CALIBRATION_MAPS
from .filters import notch_coefficients

#: sensing periods of excited anchor before b is filtered instead of set (RLS convergence)
WARM_PERIODS = 20


def charge_fusion(core, p, kernel, M):
    """Wrap a kernel (step, get, put): its C_hat becomes the anchor of the charge fusion."""
    kstep, kget, kput = kernel
    Ts = p["T_s"]
    h2 = 0.5 * Ts
    a = 1.0 - Ts / p["cf_tau_l"]          # leakage over one sample (Ts << tau_l)
    aM = a ** M
    MT = M * Ts
    u02 = p["cf_u0"] ** 2
    R = p["cf_anchor_noise"] ** 2
    gam = p["cf_motion"]
    Qb = M * (p["i_noise"] * Ts) ** 2      # integrated current noise over one period
    Qg = p["cf_leak_noise"] ** 2
    ars = min(1.0, Ts / p["cf_rs_tau"]) if p["cf_rs_tau"] > 0.0 else 1.0
    nb0, nb1, nb2, na1, na2 = notch_coefficients(M, p["cf_notch"])
    cref, a0, a1, a2, a3 = p["c_ref"], p["calib_a0"], p["calib_a1"], p["calib_a2"], p["calib_a3"]
    dmap = CALIBRATION_MAPS[p["calib_map"]]
    g0var = (0.5 / p["cf_tau_l"]) ** 2     # prior of g: half the assumed leakage rate
    lag = round(p["cf_comb_lag"] / Ts)     # 0: b against C_hat now; else the comb, lag earlier
    jsnap = M - lag                        # where in the period the charge is kept for it
    aD = a ** lag
    comb = core.comb_output if lag else None
    # the state lives in closure cells, as in the kernels (cheaper than attributes)
    q = ip = b = g = P11 = P12 = cdot = n1 = n2 = qs = us = 0.0
    P22 = g0var
    rs = p["Rs_init"]
    cprev = p["C_init"]
    j = warm = 0
    first = 1

    def step(t, h, v, i):
        nonlocal q, ip, b, g, P11, P12, P22, rs, j, warm, cprev, cdot, n1, n2, first, qs, us
        kstep(t, h, v, i)                  # raises before any change on a refused sample
        ca = core.C_hat
        if first:                          # the kernel's priming sample: start the integral
            first = 0
            ip = i
            rs = core.Rs_hat if core.Rs_hat > 0.0 else rs
            q = ca * (v - rs * i)
            b = 0.0
            n1 = (nb1 - na1) * ca + (nb2 - na2) * ca
            n2 = (nb2 - na2) * ca
            return
        rs += ars * (core.Rs_hat - rs)
        q = a * q + (i + ip) * h2
        ip = i
        u = v - rs * i
        j += 1
        if j == jsnap:
            qs = q
            us = u
        if j == M:
            j = 0
            hq = q * MT
            b = aM * b + hq * g
            P11 = aM * aM * P11 + 2.0 * aM * hq * P12 + hq * hq * P22 + Qb
            P12 = aM * P12 + hq * P22
            P22 += Qg
            if core.excited:
                if lag:
                    bm = aD * (qs - comb() * us)
                    um = us
                else:
                    bm = q - ca * u
                    um = u
                if warm < WARM_PERIODS:
                    warm += 1
                    b = bm
                    P11 = um * um * R + Qb
                    P12 = 0.0
                else:
                    S = P11 + um * um * (R + (gam * cdot) ** 2)
                    k1 = P11 / S
                    k2 = P12 / S
                    e = bm - b
                    b += k1 * e
                    g += k2 * e
                    P22 -= k2 * P12
                    P12 -= k1 * P12
                    P11 -= k1 * P11
        x = (u * (q - b) + u02 * ca) / (u * u + u02) if warm >= WARM_PERIODS else ca
        y = nb0 * x + n1                   # notch at f_e, direct form II transposed
        n1 = nb1 * x - na1 * y + n2
        n2 = nb2 * x - na2 * y
        if j == 0:
            cdot = (y - cprev) / MT
            cprev = y
        core.C_hat = y
        core.d_hat = dmap(y, cref, a0, a1, a2, a3)

    names = ("q", "ip", "b", "g", "P11", "P12", "P22", "rs", "j", "warm", "cprev", "cdot",
             "n1", "n2", "first", "qs", "us")

    def get():
        st = kget()
        st["charge_fusion"] = dict(zip(names, (q, ip, b, g, P11, P12, P22, rs, j, warm, cprev,
                                               cdot, n1, n2, first, qs, us)))
        return st

    def put(st):
        nonlocal q, ip, b, g, P11, P12, P22, rs, j, warm, cprev, cdot, n1, n2, first, qs, us
        cs = st["charge_fusion"]
        missing = [n for n in names if n not in cs]
        if missing:
            raise ValueError(f"charge_fusion state lacks {', '.join(missing)}")
        vals = [float(cs[n]) for n in names]
        if not all(math.isfinite(x) for x in vals):
            raise ValueError("charge_fusion state is not finite")
        jj, ww, ff = int(vals[8]), int(vals[9]), int(vals[14])
        if not (0 <= jj < M and ww >= 0 and ff in (0, 1)):
            raise ValueError(f"charge_fusion counters out of range: j={jj}, warm={ww}, first={ff}")
        kput(st)
        q, ip, b, g, P11, P12, P22, rs = vals[:8]
        j, warm = jj, min(ww, WARM_PERIODS)
        cprev, cdot, n1, n2 = vals[10:14]
        first = ff
        qs, us = vals[15:17]

    return step, get, put
