"""The drift tracker against a lumped membrane integrated by solve_ivp: the mechanics identified
on an undrifted calibration run, then a run whose C-stroke map has drifted by a known gain
and offset (the paper device's form, C = C0 (G s + o) with F_el taking G), tracked sample by
sample by the estimator's own wrapper."""
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from deasense.analysis.calibration_fit import (drift_blocks, fit_calibration, fit_drift_tracker,
                                               state_variable_filter)
from deasense.core.estimator.drift_tracker import drift_tracker
from deasense.core.estimator.viscoelastic_map import viscoelastic_map

TS, M = 50e-6, 20
C0, W2 = 8.4e-11, 25e-6                     # the cone: C = C0 (1 + d^2 / w^2)
MASS, DAMP, K1, K3, DR = 4e-3, 0.6, 20.0, 4e6, 2.3e-3
GAIN, OFFSET = 1.03, -0.045                 # the drift: C = C0 (G s + o)


def _run(v_of_t, duration, gain=1.0):
    """Stroke and static capacitance of the membrane m d'' + c d' + R(d) = G v^2 C0 d / w^2."""
    def rhs(t, y):
        d, vel = y
        x = d - DR
        f_el = gain * v_of_t(t) ** 2 * C0 * d / W2
        return [vel, (f_el - K1 * x - K3 * x ** 3 - DAMP * vel) / MASS]
    t = np.arange(int(round(duration / TS)) + 1) * TS
    d_rest = DR + 0.0
    for _ in range(50):                     # the static rest stroke at v(0)
        x = d_rest - DR
        f = gain * v_of_t(0.0) ** 2 * C0 * d_rest / W2 - K1 * x - K3 * x ** 3
        d_rest += f / (K1 + 3 * K3 * x * x - gain * v_of_t(0.0) ** 2 * C0 / W2)
    sol = solve_ivp(rhs, (0.0, t[-1]), [d_rest, 0.0], t_eval=t, rtol=1e-10, atol=1e-13,
                    method="DOP853", first_step=1e-5, max_step=1e-3)
    d = sol.y[0]
    return t, d, np.array([v_of_t(x) for x in t])


def _calibration():
    # a slow full swing with a faster ripple, as the calibration's snap-throughs excite the
    # inertia and the damping
    t, d, v = _run(lambda t: 300.0 + 650.0 * (1.0 - np.cos(2 * np.pi * 0.5 * t))
                   + 60.0 * np.sin(2 * np.pi * 9.0 * t), 6.0)
    cs = C0 * (1.0 + d ** 2 / W2)
    keep = t >= 0.05
    fit = fit_calibration(cs[keep], d[keep])
    fit.update(visco_k=0.0, visco_tau=0.05)
    return t, d, v, cs, keep, fit


def test_state_variable_filter_is_the_exact_zero_order_hold_discretisation():
    from scipy.linalg import expm
    from deasense.core.estimator.drift_tracker import SVF_ZETA, svf_coefficients
    fc, T = 30.0, 1e-3
    w = 2 * np.pi * fc
    A = np.array([[0.0, 1.0], [-w * w, -2 * SVF_ZETA * w]])
    B = np.array([[0.0], [w * w]])
    E = expm(np.block([[A, B], [np.zeros((1, 3))]]) * T)
    p11, p12, p21, p22, g1, g2 = svf_coefficients(fc, T)
    np.testing.assert_allclose([p11, p12, p21, p22, g1, g2],
                               [E[0, 0], E[0, 1], E[1, 0], E[1, 1], E[0, 2], E[1, 2]],
                               rtol=1e-10, atol=1e-14)
    # its second output is the derivative of the first: a ramp (held per period) passes with
    # its slope, within the hold's ripple of the derivative at the sampling instants
    y, dy, ddy = state_variable_filter(np.arange(2000) * 1e-3, fc, T)
    assert dy[-1] == pytest.approx(1.0, rel=5e-3)
    # and lags by the filter's delay 2 zeta / w, less half a period: the update takes u_k, a
    # period's mean, over the period that ends at k
    assert y[-1] == pytest.approx(1.999 - 2 * SVF_ZETA / w + T / 2, abs=2e-5)


def test_the_calibration_identifies_the_mechanics():
    t, d, v, cs, keep, fit = _calibration()
    p = fit_drift_tracker(cs, v, d, keep, fit, TS, M, first=0)
    # the restoring force over the well, within 1 % of its range
    dd = np.linspace(d[keep].min(), d[keep].min() + 0.4 * np.ptp(d[keep]), 9)
    R = sum(p[f"drift_r{j}"] * ((dd - p["drift_d0"]) / 1e-3) ** j for j in range(6))
    x = dd - DR
    true = K1 * x + K3 * x ** 3
    assert np.max(np.abs(R - true)) < 0.01 * np.ptp(true)
    # the stroke the fit reads is the cubic of C, not the membrane's: the inertia and the
    # damping, small terms at these rates, take part of the cubic's residual (+12-15 %)
    assert p["drift_m"] == pytest.approx(MASS, rel=0.2)
    assert p["drift_c"] == pytest.approx(DAMP, rel=0.2)
    assert cs[keep].min() < p["drift_c_well"] < cs.max() and p["drift_ridge"] > 0.0


def _track(p, fit, cs, v, excited=None):
    """The estimator's own stages: the viscoelastic-aware map (visco_k 0: C_s is the chain's C,
    which the fake kernel gives) inside the drift tracker, as the estimator stacks them."""
    core = SimpleNamespace(C_hat=0.0, d_hat=0.0, excited=1.0, C_static=None, drift_gain=0.0,
                           drift_offset=0.0)
    pars = dict(p, **{k: fit[k] for k in ("c_ref", "calib_a0", "calib_a1", "calib_a2",
                                          "calib_a3")},
                visco_tau=fit["visco_tau"], visco_k=0.0, calib_map=0, drift_track=1,
                C_init=float(cs[0]), T_s=TS, drift_fc=30.0, drift_start=0.01)
    it = iter(range(cs.size))

    def kstep(t, h, vv, i):
        j = next(it)
        core.C_hat = cs[j]
        core.excited = 1.0 if excited is None else excited[j]
    mapped = viscoelastic_map(core, pars, (kstep, dict, lambda st: None))
    step, get, put = drift_tracker(core, pars, mapped, M)
    d_hat = np.empty(cs.size)
    for j in range(cs.size):
        step(j * TS, TS, v[j], 0.0)
        d_hat[j] = core.d_hat
    return d_hat, get


def test_a_drifted_map_is_tracked_from_the_bottom_well():
    t, d, v, cs, keep, fit = _calibration()
    p = fit_drift_tracker(cs, v, d, keep, fit, TS, M, first=0)
    # the run: another waveform (a faster rise, a dwell, a step down), the drifted map
    vr = lambda t: 300.0 + (1300.0 * min(t / 1.5, 1.0) if t < 2.5 else 400.0)   # noqa: E731
    tr, dr, vv = _run(vr, 4.0, gain=GAIN)
    cr = C0 * (GAIN * (1.0 + dr ** 2 / W2) + OFFSET)
    x = cr / fit["c_ref"] - 1.0
    plain = fit["calib_a0"] + x * (fit["calib_a1"] + x * (fit["calib_a2"] + x * fit["calib_a3"]))
    d_hat, get = _track(p, fit, cr, vv)
    late = tr >= 0.2
    err, err0 = np.abs(d_hat - dr)[late], np.abs(plain - dr)[late]
    g, o = get()["drift_tracker"][4:6]
    # linearised in (gamma, o): their second-order terms (gamma^2 ~ 1e-3) remain
    assert g == pytest.approx(GAIN - 1.0, rel=0.1)
    assert o * fit["c_ref"] / C0 == pytest.approx(OFFSET, rel=0.1)
    assert err.max() < 0.1 * err0.max(), (err.max(), err0.max())
    print(f"gamma {g:.5f}, o {o * fit['c_ref'] / C0:.5f}; error {err.max() * 1e6:.2f} um, "
          f"uncorrected {err0.max() * 1e6:.2f} um")


def test_held_samples_leave_the_tracker_standing():
    t, d, v, cs, keep, fit = _calibration()
    p = fit_drift_tracker(cs, v, d, keep, fit, TS, M, first=0)
    n = 40000
    held = np.ones(n)
    held[20000:] = 0.0
    _, get_all = _track(p, fit, cs[:n], v[:n], excited=held)
    _, get_half = _track(p, fit, cs[:20000], v[:20000])
    assert get_all()["drift_tracker"] == get_half()["drift_tracker"]


def test_block_means_are_the_trackers_periods():
    c = np.arange(45.0)
    cb, ub = drift_blocks(c, np.ones(45), M, 3)
    np.testing.assert_array_equal(cb, [np.mean(c[3:23]), np.mean(c[23:43])])
    assert ub.tolist() == [1.0, 1.0]
