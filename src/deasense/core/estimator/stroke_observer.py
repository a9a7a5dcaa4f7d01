"""The stroke observer (``observer`` = 1): the membrane's mechanics predicts the stroke, the
self-sensing chain corrects it.

The chain's d_hat is a measurement of the stroke with the noise of one sensing period of the
100 V injection (the Cramer-Rao bound: 13-15 um, 0.4 % of the stroke) and, in the
snap-throughs, the error of a motion model that knows nothing of the motion.  But the force
that drives the membrane is known: the measured voltage across the capacitance and the map's
slope give the electrostatic force of eq. (1), F_el = v_C^2 / 2 dC/dd, and the membrane's
lumped mechanics, identified on the calibration run,

    m d'' + c d' + R(d) + b_v d (d^2 - e_v) = F_el,      e_v' = (d^2 - e_v) / obs_tau_v,

(R a polynomial of (d - obs_d0) / 1 mm, the restoring force of the film and the bias springs;
e_v the film's viscoelastic strain) says where the stroke goes.  The observer is an extended
Kalman filter of the state (d, d') on that model, run at the sensing rate: once per sensing
period (M samples) it integrates the model over the period in :data:`SUBSTEPS` steps with the
period's mean v_C^2 (v_C = v - Rs_hat i, the chain's series resistance; the mean includes the
sensing sine's share of the force), carries the covariance through the model's Jacobian, and
corrects the prediction by the chain's d_hat at the period's end, which it treats as white
noise of the variance ``obs_noise``^2.  Between two corrections d_hat is the model's motion
since the last one, d + tau d' + tau^2 d'' / 2.  The model's error is a random acceleration of
the spectral density obs_rate^3 obs_noise^2: the smaller ``obs_rate``, the more the model is
trusted.  At rest the model's equilibrium averages the chain's noise for as long as the
voltage holds; in a snap-through the model carries the motion that the chain's filters lag or
smooth.

The state starts ``obs_start`` after the first sample (the chain's own start-up) from the
chain's d_hat at rest, and starts again the same way after the excitation monitor held the
estimates (``excited`` = 0, while which d_hat keeps its last good value) or if the model's
prediction leaves the finite numbers.  The map's slope is taken at the observer's stroke: for
the physics map with a2 = a3 = 0 (the cone) in closed form, otherwise through the map's
argument, tracked by one Newton step per integration step.

The mechanics' parameters are identified on the calibration run, against the laser's stroke
(:func:`deasense.analysis.calibration_fit.fit_stroke_observer`).  Per sample: the sum of v_C^2
and the extrapolation, a dozen operations; per sensing period about a hundred and fifty.
Standard library only: this module runs inside the estimator FMU.
"""
from __future__ import annotations

import math

#: the stroke scale of R's polynomial [m]
D_SCALE = 1e-3
#: number of coefficients of R (degree 7)
R_TERMS = 8
#: the initial uncertainty of the stroke's velocity when the observer starts [m/s]
V0 = 0.01
#: newton iterations for the map's argument when the observer starts
START_NEWTON = 8
#: integration steps of the model per sensing period
SUBSTEPS = 2


def stroke_observer(core, p: dict, kernel: tuple, M: int) -> tuple:
    """Wrap a kernel that leaves the chain's stroke in ``core.d_hat`` (and its series
    resistance in ``core.Rs_hat``): d_hat becomes the observer's stroke."""
    kstep, kget, kput = kernel
    h = M * p["T_s"] / SUBSTEPS             # the model's integration step
    T_s = p["T_s"]
    cref, a0, a1, a2, a3 = p["c_ref"], p["calib_a0"], p["calib_a1"], p["calib_a2"], p["calib_a3"]
    physics = p["calib_map"] == 1
    cone = physics and a2 == 0.0 and a3 == 0.0
    im = 1.0 / p["obs_m"]
    cm = p["obs_c"] * im                    # c / m
    bm = p["obs_bv"] * im                   # b_v / m
    r0, r1, r2, r3, r4, r5, r6, r7 = (p[f"obs_r{j}"] * im for j in range(R_TERMS))  # R / m
    d0 = p["obs_d0"]
    ids = 1.0 / D_SCALE
    av = h / p["obs_tau_v"]
    rn = p["obs_noise"] ** 2
    q = p["obs_rate"] ** 3 * rn
    q11, q12, q22 = q * h ** 3 / 3.0, q * h * h / 2.0, q * h
    hh2 = 0.5 * h * h
    g2 = p["obs_gate"] ** 2 if p["obs_gate"] > 0.0 else math.inf
    fu = 1.0 - h * cm                       # d(u_next)/du
    start = max(1, int(math.ceil(p["obs_start"] / T_s - 1e-9)))
    k_cone = cref / (a1 * a1) * im          # the cone: F_el / m = v_C^2 k_cone (d - a0)
    inv_m = 1.0 / M
    hT2 = 0.5 * T_s * T_s
    aT2 = T_s * T_s
    # the state: samples since the (re)start (up to ``start``), samples and sum of v_C^2 of the
    # running period, d, d', d'' (for the samples between updates), e_v, the map's argument,
    # P, the output between updates and its next increment
    n = j = 0
    sv = d = u = acc = ev = x = out = inc = 0.0
    P11 = P12 = P22 = 0.0

    def restart_at(y):
        nonlocal j, sv, d, u, acc, ev, x, P11, P12, P22
        j, sv = 0, 0.0
        d, u, acc, ev = y, 0.0, 0.0, y * y
        P11, P12, P22 = rn, 0.0, V0 * V0
        if not cone:
            x = (y - a0) / a1
            for _ in range(START_NEWTON):
                mp = a1 + x * (2.0 * a2 + 3.0 * a3 * x)
                if not mp > 0.0:
                    break
                x += (y - (a0 + x * (a1 + x * (a2 + x * a3)))) / mp

    def period(v2, y):
        """One sensing period: the model over SUBSTEPS steps with the period's mean v_C^2,
        the covariance through its Jacobian, then the correction by the chain's stroke y."""
        nonlocal d, u, acc, ev, x, P11, P12, P22
        for _ in range(SUBSTEPS):
            # the electrostatic force over m and its slope in d
            if cone:
                fe = v2 * k_cone * (d - a0)
                fed = v2 * k_cone
            else:
                mp = a1 + x * (2.0 * a2 + 3.0 * a3 * x)
                if mp > 0.0:
                    x += (d - (a0 + x * (a1 + x * (a2 + x * a3)))) / mp
                    mp = a1 + x * (2.0 * a2 + 3.0 * a3 * x)
                if mp > 0.0:
                    hv = 0.5 * v2 * im / mp
                    cx, cxx = (2.0 * cref * x, 2.0 * cref) if physics else (cref, 0.0)
                    fe = hv * cx
                    fed = hv * (cxx - cx * (2.0 * a2 + 6.0 * a3 * x) / mp) / mp
                else:               # a map that does not rise here gives no force
                    fe = fed = 0.0
            dn = (d - d0) * ids
            R = r0 + dn * (r1 + dn * (r2 + dn * (r3 + dn * (r4 + dn * (r5 + dn * (r6 + dn * r7))))))
            Rp = (r1 + dn * (2.0 * r2 + dn * (3.0 * r3 + dn * (4.0 * r4 + dn * (
                5.0 * r5 + dn * (6.0 * r6 + dn * 7.0 * r7)))))) * ids
            e = d * d
            acc = fe - cm * u - R - bm * d * (e - ev)
            ad = h * (fed - Rp - bm * (3.0 * e - ev))      # h d(acc)/dd
            ev += av * (e - ev)
            d += h * u + hh2 * acc
            u += h * acc
            A = P11 + h * P12
            B = P12 + h * P22
            C = ad * P11 + fu * P12
            D = ad * P12 + fu * P22
            P11 = A + h * B + q11
            P12 = C + h * D + q12
            P22 = ad * C + fu * D + q22
        den = P11 + rn
        if not den > 0.0:           # a covariance that lost its sign (or the numbers)
            restart_at(y)
            return
        err = y - d
        s = 1.0 / den
        lam = err * err * s
        if lam > g2:                # an innovation the covariance cannot explain: the model
            lam /= g2               # is off (a snap it predicts late or early); the covariance
            P11 *= lam              # grows to match it, and the chain takes over at once
            P12 *= lam
            P22 *= lam
            s = 1.0 / (P11 + rn)
        k1, k2 = P11 * s, P12 * s
        d += k1 * err
        u += k2 * err
        P22 -= k2 * P12
        P12 -= k1 * P12
        P11 -= k1 * P11
        if d - d != 0.0 or u - u != 0.0 or not P11 > 0.0:
            restart_at(y)           # the model left the numbers: start again at the chain's

    def step(t, h_, v, i):
        nonlocal n, j, sv, out, inc
        kstep(t, h_, v, i)          # raises before any change on a refused sample
        if not core.excited:        # held: d_hat keeps its last good value; start again after
            n = 0
            return
        if n < start:
            n += 1
            if n == start:
                restart_at(core.d_hat)
                out, inc = d, 0.0
            return
        vc = v - core.Rs_hat * i
        sv += vc * vc
        j += 1
        if j == M:
            period(sv * inv_m, core.d_hat)
            j, sv = 0, 0.0
            # between two corrections: d + tau d' + tau^2 d'' / 2 by its differences
            out, inc = d, T_s * u + hT2 * acc
            core.d_hat = d
        else:
            out += inc
            inc += aT2 * acc
            core.d_hat = out

    def get():
        s = kget()
        s["stroke_observer"] = [n, j, sv, d, u, acc, ev, x, P11, P12, P22, out, inc]
        return s

    def put(s):
        nonlocal n, j, sv, d, u, acc, ev, x, P11, P12, P22, out, inc
        vs = [float(y) for y in s["stroke_observer"]]
        if len(vs) != 13 or not all(math.isfinite(y) for y in vs) or not 0 <= vs[0] <= start \
                or vs[0] != int(vs[0]) or not 0 <= vs[1] < M or vs[1] != int(vs[1]):
            raise ValueError(f"stroke_observer state {s['stroke_observer']!r} is not 13 finite "
                             f"numbers with whole counts of samples first (since the start, at "
                             f"most {start}; in the period, below {M})")
        kput(s)
        n, j = int(vs[0]), int(vs[1])
        sv, d, u, acc, ev, x, P11, P12, P22, out, inc = vs[2:]

    return step, get, put
