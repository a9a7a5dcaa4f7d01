"""The stroke observer against a lumped membrane integrated by solve_ivp: the mechanics (mass,
damping, restoring force, the film's relaxation and its time constant) identified on a
calibration run from the laser's stroke and the measured voltage, then the estimator's own
observer on a run with another waveform, corrected by a noisy stroke in place of the chain's."""
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from deasense.analysis.calibration_fit import fit_stroke_observer, map_slope
from deasense.core.estimator.stroke_observer import stroke_observer

TS, M = 50e-6, 20
C0, W = 8.4e-11, 5e-3                       # the cone: C = C0 (1 + d^2 / w^2)
MASS, DAMP, K1, K3, DR = 4e-3, 0.6, 20.0, 4e6, 2.3e-3
BV, TAU_V = 3e5, 0.05                       # the film: b_v d (d^2 - e_v), e_v' = (d^2 - e_v) / tau_v
CONE = {"c_ref": C0, "calib_a0": 0.0, "calib_a1": W, "calib_a2": 0.0, "calib_a3": 0.0}


def _run(v_of_t, duration):
    """The stroke of m d'' + c d' + R(d) + b_v d (d^2 - e_v) = v^2 C0 d / w^2 from rest."""
    def rhs(t, y):
        d, vel, ev = y
        x = d - DR
        f = v_of_t(t) ** 2 * C0 * d / W ** 2 - K1 * x - K3 * x ** 3 - BV * d * (d * d - ev)
        return [vel, (f - DAMP * vel) / MASS, (d * d - ev) / TAU_V]
    t = np.arange(int(round(duration / TS)) + 1) * TS
    d_rest = DR
    for _ in range(50):                     # the static rest stroke at v(0)
        x = d_rest - DR
        f = v_of_t(0.0) ** 2 * C0 * d_rest / W ** 2 - K1 * x - K3 * x ** 3
        d_rest += f / (K1 + 3 * K3 * x * x - v_of_t(0.0) ** 2 * C0 / W ** 2)
    sol = solve_ivp(rhs, (0.0, t[-1]), [d_rest, 0.0, d_rest ** 2], t_eval=t, rtol=1e-10,
                    atol=1e-13, method="DOP853", first_step=1e-5, max_step=1e-3)
    return t, sol.y[0], np.array([v_of_t(x) for x in t])


def _calibration():
    # a slow full swing with a faster ripple: the inertia, the damping and the film's
    # relaxation all take part
    t, d, v = _run(lambda t: 300.0 + 650.0 * (1.0 - np.cos(2 * np.pi * 0.5 * t))
                   + 60.0 * np.sin(2 * np.pi * 9.0 * t), 6.0)
    zeros = np.zeros_like(d)
    p = fit_stroke_observer(d, v, zeros, zeros, t >= 0.05, CONE, 1, TS)
    return t, d, v, p


@pytest.fixture(scope="module")
def calibration():
    return _calibration()


def test_the_maps_slope_is_the_inverse_maps():
    cubic = {"c_ref": 1.2e-10, "calib_a0": 3.3e-3, "calib_a1": 5.6e-3, "calib_a2": -4.3e-3,
             "calib_a3": 3.0e-3}
    x = np.linspace(-0.1, 0.5, 7)
    d = cubic["calib_a0"] + x * (cubic["calib_a1"] + x * (cubic["calib_a2"] + x * cubic["calib_a3"]))
    dd = 1e-9
    d_of = lambda xx: cubic["calib_a0"] + xx * (cubic["calib_a1"] + xx * (cubic["calib_a2"] + xx * cubic["calib_a3"]))  # noqa: E731
    numeric = cubic["c_ref"] * 2 * dd / (d_of(x + dd) - d_of(x - dd))
    np.testing.assert_allclose(map_slope(d, cubic, 0), numeric, rtol=1e-6)
    strokes = np.array([2e-3, 4e-3, 5.5e-3])
    np.testing.assert_allclose(map_slope(strokes, CONE, 1), 2 * C0 * strokes / W ** 2, rtol=1e-12)


def test_the_calibration_identifies_the_mechanics(calibration):
    t, d, v, p = calibration
    assert p["obs_m"] == pytest.approx(MASS, rel=0.03)
    assert p["obs_c"] == pytest.approx(DAMP, rel=0.03)
    assert p["obs_bv"] == pytest.approx(BV, rel=0.05)
    assert p["obs_tau_v"] == pytest.approx(TAU_V, rel=0.05)
    dd = np.linspace(d.min(), d.max(), 11)
    R = sum(p[f"obs_r{j}"] * ((dd - p["obs_d0"]) / 1e-3) ** j for j in range(8))
    x = dd - DR
    true = K1 * x + K3 * x ** 3
    assert np.max(np.abs(R - true)) < 0.005 * np.ptp(true)


def _observe(p, d_meas, v, excited=None, rate=15.0, noise=31.6e-6, gate=3.0):
    """The estimator's own observer, its chain replaced by d_meas (the chain's output after the
    sample of the same index, as the co-simulation aligns it)."""
    core = SimpleNamespace(d_hat=0.0, Rs_hat=0.0, excited=1.0)
    pars = dict(p, **CONE, calib_map=1, T_s=TS, obs_rate=rate, obs_noise=noise, obs_start=0.01,
                obs_gate=gate)
    it = iter(range(d_meas.size))

    def kstep(t, h, vv, i):
        j = next(it)
        core.excited = 1.0 if excited is None else excited[j]
        if core.excited:            # the chain holds its d_hat while not excited
            core.d_hat = d_meas[j]
    step, get, put = stroke_observer(core, pars, (kstep, dict, lambda st: None), M)
    out = np.empty(d_meas.size)
    for j in range(d_meas.size):
        step(j * TS, TS, v[j], 0.0)
        out[j] = core.d_hat
    return out, get


def test_the_observer_takes_the_noise_out_of_a_noisy_stroke(calibration):
    p = calibration[3]
    # the run: another waveform (a faster rise, a dwell, a step down and back)
    vr = lambda t: 300.0 + (1300.0 * min(t / 0.8, 1.0) if t < 2.0 else 400.0 + 300.0 * (t > 3.0))  # noqa: E731
    t, d, v = _run(vr, 4.0)
    noise = np.random.default_rng(7).normal(0.0, 30e-6, d.size)
    # the chain's output after sample j estimates the stroke at j + 1
    meas = np.concatenate([d[1:], d[-1:]]) + noise
    out, _ = _observe(p, meas, v)
    truth = np.concatenate([d[1:], d[-1:]])
    late = t >= 0.1
    err = (out - truth)[late]
    rms, peak = np.sqrt(np.mean(err ** 2)), np.max(np.abs(err))
    print(f"observer RMS {rms * 1e6:.2f} um, peak {peak * 1e6:.2f} um against the "
          f"measurement's 30 / {np.max(np.abs(noise[late])) * 1e6:.1f} um")
    assert rms < 0.2 * 30e-6 and peak < 0.2 * np.max(np.abs(noise[late]))


def test_after_a_hold_it_starts_again_from_the_chain(calibration):
    p = calibration[3]
    t, d, v = calibration[:3]
    n = 20000
    held = np.ones(n)
    held[8000:9000] = 0.0
    meas = d[:n] + 1e-5
    out, get = _observe(p, meas, v[:n], excited=held)
    # held: the output stands at its last value (the chain's, which the observer had set)
    assert np.all(out[8000:9000] == out[7999])
    # 10 ms after the hold the observer starts again at the chain's stroke
    assert out[9199] == meas[9199]
    assert out[9200] != meas[9200] and get()["stroke_observer"][0] == 200   # running again


def test_the_gate_bounds_what_a_wrong_model_costs(calibration):
    """A restoring force 0.02 N off (about 5 % of its range here): without the gate the
    observer follows its model a millimetre away from the stroke; with it, the innovations
    the covariance cannot explain hand over to the measurement.  On the right model the gate
    acts only on the rare 3-sigma excursions of the measurement's noise and costs little."""
    p = calibration[3]
    vr = lambda t: 300.0 + (1300.0 * min(t / 0.8, 1.0) if t < 2.0 else 400.0 + 300.0 * (t > 3.0))  # noqa: E731
    t, d, v = _run(vr, 4.0)
    truth = np.concatenate([d[1:], d[-1:]])
    meas = truth + np.random.default_rng(11).normal(0.0, 30e-6, d.size)
    late = t >= 0.1

    def errors(q, gate):
        err = (_observe(q, meas, v, gate=gate)[0] - truth)[late]
        return np.sqrt(np.mean(err ** 2)), np.max(np.abs(err)), err
    wrong = dict(p, obs_r0=p["obs_r0"] + 0.02)
    rms0, peak0, _ = errors(wrong, 0.0)
    rms3, peak3, _ = errors(wrong, 3.0)
    print(f"wrong model: RMS {rms0 * 1e6:.0f} -> {rms3 * 1e6:.0f} um, peak {peak0 * 1e6:.0f} -> "
          f"{peak3 * 1e6:.0f} um")
    assert rms0 > 500e-6 and rms3 < 0.15 * rms0 and peak3 < 250e-6
    right0, right3 = errors(p, 0.0)[0], errors(p, 3.0)[0]
    print(f"right model: RMS {right0 * 1e6:.2f} um without the gate, {right3 * 1e6:.2f} um with it")
    assert right3 < 1.5 * right0 and right3 < 0.1 * 30e-6
