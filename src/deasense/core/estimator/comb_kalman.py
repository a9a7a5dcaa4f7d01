"""Post filter 3: the comb (29), then a constant-velocity Kalman filter with lead.

The comb's output still carries the noise of the current channel at low frequencies; a
Kalman filter with a random-acceleration motion model averages it as long as C is at rest
and follows C through a snap-through, and its rate estimate leads the output by the
chain's delay (``kf_lead``).  With ``kf_rest_rate`` > 0 the filter's rate is scheduled by
a motion indicator (the adaptive motion model).

Standard library only: this module runs inside the estimator FMU.
"""
from __future__ import annotations

import math
from math import fsum


class CombKalman:
    """Post filter 3: the comb (29), then a constant-velocity Kalman filter on its
    output y_k with state (c, c_dot) [F, F/s]:

        predict  x = F x,  P = F P F' + Q,  F = [[1, T_s], [0, 1]],
                 Q = q [[T_s^3/3, T_s^2/2], [T_s^2/2, T_s]],  q = kf_rate^3   (random acceleration)
        update   K = P H' / (H P H' + 1),  x += K (y - H x),  P = (I - K H) P,  H = [1, 0]

    (measurement variance 1: P is in units of it, and only q's ratio to it sets the gain),
    and the output C_hat = c + kf_lead c_dot: zero lag for a linearly changing C after the comb's
    own delay (M - 1) T_s / 2 and, with tau_hp, the prefilter's.  The comb runs exactly as in
    post filter 1 (same ring, same exact re-summation once per period).  ``C_raw`` is the
    regression's value as always; ``d_hat`` is the calibration map of C_hat.
    """

    P0 = 1e6   # initial variance of c in units of the measurement variance (c follows y at once)

    def __init__(self, core, c, M, ring, x0):
        if c["kf_rest"] > 0.0:
            self.size = 13
            self._adaptive(core, c, M, ring, x0)
            return
        self.size = 7
        Ts, q, lead = c["Ts"], c["kf_q"], c["kf_lead"]
        q11, q12, q22 = q * Ts ** 3 / 3.0, q * Ts ** 2 / 2.0, q * Ts
        icref = c["icref"]
        a0, a1, a2, a3 = c["calib"]
        phys = c["cmap"] == 1
        sqrt = math.sqrt
        invM = 1.0 / M
        self.rest_state = lambda x: [x, 0.0, self.P0, 0.0, self.P0, 0, fsum(ring)]
        st = self.rest_state(x0)
        xc, xv, P11, P12, P22, j, sc = st
        j = int(j)

        def step(C):
            nonlocal xc, xv, P11, P12, P22, j, sc
            sc += C - ring[j]
            ring[j] = C
            j += 1
            if j == M:
                j = 0
                sc = fsum(ring)
            yk = sc * invM
            # predict
            xc += Ts * xv
            P11 += Ts * (2.0 * P12 + Ts * P22) + q11
            P12 += Ts * P22 + q12
            P22 += q22
            # update
            s = 1.0 / (P11 + 1.0)
            k1 = P11 * s
            k2 = P12 * s
            e = yk - xc
            xc += k1 * e
            xv += k2 * e
            P22 -= k2 * P12
            P12 -= k1 * P12
            P11 -= k1 * P11
            Ch = xc + lead * xv
            x = Ch * icref - 1.0
            if phys:
                x = sqrt(x) if x > 0.0 else 0.0
            core.C_hat = Ch
            core.C_raw = C
            core.d_hat = a0 + x * (a1 + x * (a2 + x * a3))

        def get():
            return [xc, xv, P11, P12, P22, j, sc]

        def comb():
            return sc * invM

        def put(v):
            nonlocal xc, xv, P11, P12, P22, j, sc
            xc, xv, P11, P12, P22 = (float(a) for a in v[:5])
            j = int(v[5])
            sc = float(v[6])

        self.step, self.get, self.put, self.comb = step, get, put, comb

    def _adaptive(self, core, c, M, ring, x0):
        """kf_rest_rate > 0, the adaptive motion model (docs/BEST.md): the rate of the filter above is scheduled
        per sample, r_k = r_rest + (r_fast - r_rest) clip((m_k - m_0) / (kf_motion - m_0), 0, 1),
        q_k = r_k^3 (m_0 = kf_motion_floor: the indicator's noise floor counts as rest), on a
        motion indicator m_k = m_{k-1} + a (|c_dot_f / y_k| - m_{k-1}), a = T_s / kf_motion_tau,
        from a second filter (c_f, c_dot_f) at the fixed rate r_fast = kf_rate on the same comb
        output y_k (its velocity, not the scheduled filter's own, so that the detection does not
        wait for the slow filter).  At rest the output averages over ~1/r_rest (the current
        channel's noise tails were the peaks), in a snap-through it has kf_rate's bandwidth."""
        Ts, lead = c["Ts"], c["kf_lead"]
        rf, rr, am, m0 = c["kf_fast"], c["kf_rest"], c["kf_am"], c["kf_floor"]
        iv0 = 1.0 / (c["kf_v0"] - m0)
        dr = rf - rr
        qf = rf ** 3
        f11, f12, f22 = qf * Ts ** 3 / 3.0, qf * Ts ** 2 / 2.0, qf * Ts
        t3, t2 = Ts ** 3 / 3.0, Ts ** 2 / 2.0
        icref = c["icref"]
        a0, a1, a2, a3 = c["calib"]
        phys = c["cmap"] == 1
        sqrt = math.sqrt
        invM = 1.0 / M
        P0 = self.P0
        self.rest_state = lambda x: [x, 0.0, P0, 0.0, P0, 0, fsum(ring), x, 0.0, P0, 0.0, P0, 0.0]
        xc, xv, P11, P12, P22, j, sc, fc, fv, F11, F12, F22, m = self.rest_state(x0)

        def step(C):
            nonlocal xc, xv, P11, P12, P22, j, sc, fc, fv, F11, F12, F22, m
            sc += C - ring[j]
            ring[j] = C
            j += 1
            if j == M:
                j = 0
                sc = fsum(ring)
            yk = sc * invM
            # the fixed-rate filter (the motion indicator)
            fc += Ts * fv
            F11 += Ts * (2.0 * F12 + Ts * F22) + f11
            F12 += Ts * F22 + f12
            F22 += f22
            s = 1.0 / (F11 + 1.0)
            k1 = F11 * s
            k2 = F12 * s
            e = yk - fc
            fc += k1 * e
            fv += k2 * e
            F22 -= k2 * F12
            F12 -= k1 * F12
            F11 -= k1 * F11
            m += am * ((abs(fv / yk) if yk > 0.0 else 1e300) - m)
            w = (m - m0) * iv0
            r = rf if w >= 1.0 else (rr + dr * w if w > 0.0 else rr)
            q = r * r * r
            # the scheduled filter
            xc += Ts * xv
            P11 += Ts * (2.0 * P12 + Ts * P22) + q * t3
            P12 += Ts * P22 + q * t2
            P22 += q * Ts
            s = 1.0 / (P11 + 1.0)
            k1 = P11 * s
            k2 = P12 * s
            e = yk - xc
            xc += k1 * e
            xv += k2 * e
            P22 -= k2 * P12
            P12 -= k1 * P12
            P11 -= k1 * P11
            Ch = xc + lead * xv
            x = Ch * icref - 1.0
            if phys:
                x = sqrt(x) if x > 0.0 else 0.0
            core.C_hat = Ch
            core.C_raw = C
            core.d_hat = a0 + x * (a1 + x * (a2 + x * a3))

        def get():
            return [xc, xv, P11, P12, P22, j, sc, fc, fv, F11, F12, F22, m]

        def comb():
            return sc * invM

        def put(v):
            nonlocal xc, xv, P11, P12, P22, j, sc, fc, fv, F11, F12, F22, m
            xc, xv, P11, P12, P22 = (float(a) for a in v[:5])
            j = int(v[5])
            sc = float(v[6])
            fc, fv, F11, F12, F22, m = (float(a) for a in v[7:13])

        self.step, self.get, self.put, self.comb = step, get, put, comb
