"""The drift tracker (``drift_track`` = 1): the capacitance-stroke map re-anchored by the mechanics.

Between the calibration and a run, the map from C to the stroke can drift (a film that warms,
electrodes that condition: the paper device's session drift).  Read through the calibration's
map, a drifted C is a wrong stroke, and v and i alone cannot tell the two apart.  What does not
drift is the membrane's mechanics, and the electrostatic force takes the drifted map's slope
(eq. (1): F_el = v_C^2 / 2 dC/dd).  The tracker models the drift as a gain and an offset of C,

    C_s = (1 + gamma) C_cal + c_ref o,      C_cal = (C_s - c_ref o) / (1 + gamma),

with C_s the static capacitance (:mod:`.viscoelastic_map`) and C_cal what the calibration's
map reads, and fits (gamma, o) so that the stroke d_hat = map(C_cal) and the force it implies
satisfy the lumped mechanics identified on the calibration run,

    m d'' + c d' + R(d) + b_v d (d^2 - LP_v(d^2)) = F_el = v^2 / (2 map'(C_cal)) (1 + gamma),

R a polynomial of (d - drift_d0) / 1 mm, LP_v the film's relaxation (``visco_tau``).  Every
term is low-passed by the same second-order state-variable filter (``drift_fc``, damping
0.7), which gives the derivatives of the filtered stroke without differentiating noise.  The
equation is linearised in (gamma, o) around the calibration's map, so the fit is a linear
least-squares problem with two unknowns, solved recursively without forgetting and with a
ridge ``drift_ridge`` towards no drift.  Only the bottom well enters (C below ``drift_c_well``:
the membrane is stable there, and crosses it in every run before its first snap-through to
the top), from ``drift_start`` after the tracker's first period on.

The estimates are the outputs ``drift_gain`` (gamma) and ``drift_offset`` (c_ref o, in F).

Block rate: the tracker averages C_s and v^2 over one sensing period (M samples: the mean
force of the sensing sine included) and updates once per period; every sample gets the map
of its C_s corrected by the estimate of the last period (the viscoelastic-aware map applies
the correction, reading the estimates from the outputs).  While the excitation monitor holds
the estimates (``excited`` = 0) the tracker stands and ``d_hat`` keeps its last good value.
The mechanics' parameters are identified on the calibration run
(:func:`deasense.analysis.calibration_fit.fit_drift_tracker`).

Per sample: two additions here, the correction in the map; per sensing period about a
hundred products.  Standard library only: this module runs inside the estimator FMU.
"""
from __future__ import annotations

import math

#: damping ratio of the state-variable filter
SVF_ZETA = 0.7
#: the stroke scale of R's polynomial [m]
D_SCALE = 1e-3
#: number of coefficients of R (degree 5)
R_TERMS = 6
#: state-variable filters: the stroke, the equation's rest, the gain's and the offset's
#: stroke and rest terms
N_FILTERS = 6


def svf_coefficients(fc: float, T: float) -> tuple:
    """The exact zero-order-hold discretisation at period T of the state-variable filter
    w^2 / (s^2 + 2 zeta w s + w^2), w = 2 pi fc: (P11, P12, P21, P22, G1, G2) of
    x_{k+1} = P x_k + G u_k with the state x = (output, its derivative)."""
    w = 2.0 * math.pi * fc
    z = SVF_ZETA
    wd = w * math.sqrt(1.0 - z * z)
    e = math.exp(-z * w * T)
    c, s = math.cos(wd * T), math.sin(wd * T)
    p11 = e * (c + z * w / wd * s)
    p12 = e * s / wd
    p21 = -w * w * e * s / wd
    p22 = e * (c - z * w / wd * s)
    return p11, p12, p21, p22, 1.0 - p11, -p21


def drift_tracker(core, p: dict, kernel: tuple, M: int) -> tuple:
    """Wrap a kernel whose innermost map stage is the viscoelastic-aware map (it leaves the
    static capacitance in ``core.C_static`` and maps C_s corrected by ``core.drift_gain`` and
    ``core.drift_offset``, the estimates this stage keeps there)."""
    kstep, kget, kput = kernel
    cref, a0, a1, a2, a3 = p["c_ref"], p["calib_a0"], p["calib_a1"], p["calib_a2"], p["calib_a3"]
    m_, c_ = p["drift_m"], p["drift_c"]
    r = [p[f"drift_r{j}"] for j in range(R_TERMS)]
    rp = [j * r[j] for j in range(1, R_TERMS)]          # dR/d(dn)
    bv, d0, cw, lam = p["drift_bv"], p["drift_d0"], p["drift_c_well"], p["drift_ridge"]
    T = M * p["T_s"]
    av = T / p["visco_tau"]
    p11, p12, p21, p22, g1, g2 = svf_coefficients(p["drift_fc"], T)
    w2 = (2.0 * math.pi * p["drift_fc"]) ** 2
    zw2 = 2.0 * SVF_ZETA * math.sqrt(w2)
    start_blocks = max(0, int(math.ceil(p["drift_start"] / T - 1e-9)))
    inv_m = 1.0 / M
    irc = 1.0 / cref
    # state: the sums of the running period and its samples, the periods seen, the offset o
    # (the gain is core.drift_gain, the offset's output c_ref o), e_v, the filters, the LS sums
    sx = su = o = ev = 0.0
    j = nk = 0
    xs = [0.0] * (2 * N_FILTERS)
    S = [0.0] * 5

    def block(cb, ub):
        nonlocal nk, o, ev
        k = nk
        xx = cb * irc - 1.0
        dh = a0 + xx * (a1 + xx * (a2 + xx * a3))
        d1 = (a1 + xx * (2.0 * a2 + 3.0 * a3 * xx)) * irc      # map'(C)  [m/F]
        d2 = (2.0 * a2 + 6.0 * a3 * xx) * irc * irc            # map''(C)
        if d1 == 0.0:               # a flat map (not calibrated) gives no force: no update
            return
        e = dh * dh
        if k == 0:
            ev = e
        ev = ev + av * (e - ev)
        dn = (dh - d0) / D_SCALE
        R = r[5]
        for j in (4, 3, 2, 1, 0):
            R = R * dn + r[j]
        Rp = rp[4]
        for j in (3, 2, 1, 0):
            Rp = Rp * dn + rp[j]
        Rp /= D_SCALE
        f0 = 0.5 * ub / d1
        q = 0.5 * ub * d2 / (d1 * d1)
        bg, bo = -d1 * cb, -d1 * cref
        u = (dh, R + bv * dh * (e - ev) - f0, bg, Rp * bg - f0 - q * cb, bo, Rp * bo - q * cref)
        x = xs
        out = [0.0] * N_FILTERS
        acc = [0.0] * N_FILTERS
        for f in range(N_FILTERS):
            uf = u[f]
            if k == 0:
                x1, x2 = uf, 0.0
            else:
                x1, x2 = x[2 * f], x[2 * f + 1]
            y1 = p11 * x1 + p12 * x2 + g1 * uf
            y2 = p21 * x1 + p22 * x2 + g2 * uf
            x[2 * f], x[2 * f + 1] = y1, y2
            out[f] = y1
            acc[f] = m_ * (w2 * (uf - y1) - zw2 * y2) + c_ * y2     # m f'' + c f'
        y = acc[0] + out[1]
        pg = acc[2] + out[3]
        po = acc[4] + out[5]
        nk = k + 1
        if cb < cw and k >= start_blocks:
            S[0] += pg * pg
            S[1] += pg * po
            S[2] += po * po
            S[3] += y * pg
            S[4] += y * po
            sgg, sgo, soo = S[0] + lam, S[1], S[2] + lam
            det = sgg * soo - sgo * sgo
            if not det > 0.0:
                return
            core.drift_gain = -(soo * S[3] - sgo * S[4]) / det
            o = -(sgg * S[4] - sgo * S[3]) / det
            core.drift_offset = cref * o

    def step(t, h, v, i):
        nonlocal sx, su, j
        kstep(t, h, v, i)           # raises before any change on a refused sample
        if not core.excited:        # held: d_hat keeps its last good value, the tracker stands
            return
        x = core.C_static
        if x is None:               # the viscoelastic-aware map is still warming up
            return
        sx += x
        su += v * v
        j += 1
        if j == M:
            block(sx * inv_m, su * inv_m)
            sx = su = 0.0
            j = 0

    def get():
        s = kget()
        s["drift_tracker"] = [sx, su, j, nk, core.drift_gain, o, ev, *xs, *S]
        return s

    def put(s):
        nonlocal sx, su, j, nk, o, ev
        vs = [float(y) for y in s["drift_tracker"]]
        n = 7 + 2 * N_FILTERS + 5
        if len(vs) != n or not all(math.isfinite(y) for y in vs) or not 0 <= vs[2] < M \
                or vs[3] < 0:
            raise ValueError(f"drift_tracker state {s['drift_tracker']!r} is not {n} finite "
                             f"numbers with 0 <= samples < {M}")
        kput(s)
        sx, su, j, nk = vs[0], vs[1], int(vs[2]), int(vs[3])
        o, ev = vs[5], vs[6]
        core.drift_gain, core.drift_offset = vs[4], cref * o
        xs[:] = vs[7:7 + 2 * N_FILTERS]
        S[:] = vs[7 + 2 * N_FILTERS:]

    return step, get, put
