"""The best configuration's estimator options tau_hp (high-pass ahead of the prefilter) and post_filter 3
(comb + constant-velocity Kalman filter with lead), against independent numpy/scipy
references; refusals and state."""
import math

import numpy as np
import pytest
from scipy.signal import lfilter

from deasense.core.errors import ParameterError
from deasense.core.estimator import SelfSensingEstimatorCore as Core

QUIET = dict(excite_snr=0.0, excite_drop=0.0, clip_run=0)   # the monitor judges the raw current


def _rc(n=6000, Ts=50e-6, seed=3):
    """Sampled series RC under a slow bias ramp + 100 V at 1 kHz, C rising 30 %, with noise
    (the estimator is compared with references on the same samples)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * Ts
    C = 1.1e-10 * (1 + 0.3 * t / t[-1])
    w = 2 * np.pi * 1000
    v = 300 + 2000 * t / t[-1] + 100 * np.sin(w * t) + 0.3 * rng.standard_normal(n)
    i = C * 100 * w * np.cos(w * t) + 2000 / t[-1] * C + 0.2e-6 * rng.standard_normal(n)
    return v, i


def test_high_pass_equals_the_estimator_on_high_passed_signals():
    """tau_hp: the same as the paper's estimator fed with v and i through scipy's first-order
    high-pass y_k = a (y_{k-1} + x_k - x_{k-1}), a = exp(-T_s / tau_hp), at rest at sample 0."""
    v, i = _rc()
    tau = 1.0 / (2 * math.pi * 100.0)
    a = math.exp(-50e-6 / tau)
    ours = Core(tau_hp=tau, **QUIET).process(v, i, t0=0.0, outputs=("C_hat", "C_raw", "Rs_hat"))
    hv = lfilter([a, -a], [1.0, -a], v - v[0])
    hi = lfilter([a, -a], [1.0, -a], i - i[0])
    ref = Core(**QUIET).process(hv, hi, t0=0.0, outputs=("C_hat", "C_raw", "Rs_hat"))
    for name in ("C_hat", "C_raw", "Rs_hat"):
        assert np.allclose(ours[name][100:], ref[name][100:], rtol=1e-9, atol=0.0), name


def _kalman_reference(y, Ts, q, lead, x0, P0=1e6):
    """Textbook constant-velocity Kalman filter (numpy matrices) on the measurements y."""
    F = np.array([[1.0, Ts], [0.0, 1.0]])
    Q = q * np.array([[Ts ** 3 / 3, Ts ** 2 / 2], [Ts ** 2 / 2, Ts]])
    H = np.array([[1.0, 0.0]])
    x = np.array([x0, 0.0])
    P = np.eye(2) * P0
    out = []
    for yk in y:
        x = F @ x
        P = F @ P @ F.T + Q
        S = H @ P @ H.T + 1.0
        K = P @ H.T / S
        x = x + (K * (yk - H @ x)).ravel()
        P = (np.eye(2) - K @ H) @ P
        out.append(x[0] + lead * x[1])
    return np.array(out)


@pytest.mark.parametrize("kw", [dict(), dict(tau_hp=1.6e-3), dict(calib_map=1, c_ref=9e-11, calib_a1=5e-3)])
def test_comb_kalman_equals_a_numpy_kalman_filter_on_the_comb_output(kw):
    v, i = _rc(4000)
    rate, lead = 241.0, 0.6e-3
    q = rate ** 3
    comb = Core(post_filter=1, **kw).process(v, i, t0=0.0, outputs=("C_hat",))["C_hat"]
    ours = Core(post_filter=3, kf_rate=rate, kf_lead=lead, **kw).process(v, i, t0=0.0,
                                                                 outputs=("C_hat", "C_raw", "d_hat"))
    # the first sample only primes the estimator (outputs unchanged), then one KF step per sample
    ref = _kalman_reference(comb[1:], 50e-6, q, lead, Core().params["C_init"])
    assert np.allclose(ours["C_hat"][1:], ref, rtol=1e-9, atol=0.0)
    plain = Core(post_filter=1, **kw).process(v, i, t0=0.0, outputs=("C_raw",))["C_raw"]
    assert ours["C_raw"] == plain


def test_kalman_with_lead_has_no_lag_on_a_ramp():
    """The reason for the lead: a comb output that lags a ramp by (M - 1) T_s / 2 comes out of the
    filter on the ramp itself (steady state), while the comb alone lags."""
    Ts, M = 50e-6, 20
    k = np.arange(8000)
    ramp = 1e-10 * (1 + 2.0 * k * Ts)             # C rising 200 %/s
    comb_out = 1e-10 * (1 + 2.0 * (k - (M - 1) / 2) * Ts)
    out = _kalman_reference(comb_out, Ts, 1.4e7, (M - 1) / 2 * Ts, comb_out[0])
    assert abs(out[-1] / ramp[-1] - 1) < 1e-9
    assert abs(comb_out[-1] / ramp[-1] - 1) > 1e-4


@pytest.mark.parametrize("kw,name", [
    (dict(tau_hp=1e-3, model=1), "tau_hp"), (dict(tau_hp=1e-3, model=3), "tau_hp"),
    (dict(tau_hp=1e-3, model=4), "tau_hp"), (dict(tau_hp=-1e-3), "tau_hp"),
    (dict(post_filter=3, f_e=600.0, comb_fractional=1), "post_filter"),
    (dict(post_filter=3, kf_rate=0.0), "kf_rate"), (dict(post_filter=3, kf_lead=-1e-4), "kf_lead"),
    (dict(kf_lead=float("nan")), "kf_lead")])
def test_refusals(kw, name):
    with pytest.raises(ParameterError, match=name):
        Core(**kw)


def test_model_5_takes_the_high_pass():
    v, i = _rc(2000)
    out = Core(model=5, tau_hp=1.6e-3, post_filter=3).process(v, i, t0=0.0, outputs=("C_hat",))
    assert all(math.isfinite(c) for c in out["C_hat"])


@pytest.mark.parametrize("kw", [dict(tau_hp=1.6e-3, post_filter=3, calib_map=1, c_ref=9e-11),
                                dict(post_filter=3), dict(tau_hp=1.6e-3)])
def test_state_round_trip(kw):
    import json
    v, i = _rc(3000)
    e = Core(**kw)
    e.process(v[:1111], i[:1111], t0=0.0)
    st = json.loads(json.dumps(e.get_state()))
    first = e.process(v[1111:], i[1111:])
    e.set_state(st)
    again = e.process(v[1111:], i[1111:])
    assert first == again
    fresh = Core(**kw)
    fresh.set_state(st)
    assert fresh.process(v[1111:], i[1111:]) == first


def test_a_state_without_the_new_parts_is_refused():
    v, i = _rc(500)
    e = Core(tau_hp=1.6e-3, post_filter=3)
    e.process(v, i, t0=0.0)
    st = e.get_state()
    for key in ("high_pass", "kalman"):
        bad = json_copy(st)
        del bad["kernel"][key]
        with pytest.raises(ParameterError, match="malformed"):
            Core(tau_hp=1.6e-3, post_filter=3).set_state(bad)


def json_copy(x):
    import json
    return json.loads(json.dumps(x))


def _clean_reference(v, tau, fe=1000.0, Ts=50e-6):
    """The cleaned injection, written out with numpy complex arithmetic: the second difference
    of v times 2 e^{-j w k}, averaged cumulatively then exponentially (weight max(1/n, T_s/tau)),
    divided by the second difference's response (1 - e^{-j w})^2, taken at e^{+j w k}."""
    w = 2 * np.pi * fe * Ts
    out = np.zeros(len(v))
    A = 0j
    for k in range(1, len(v)):
        d2 = v[k] - 2 * v[k - 1] + v[k - 2 if k >= 2 else 0]
        A += max(1.0 / k, Ts / tau) * (2 * d2 * np.exp(-1j * w * k) - A)
        out[k] = (A / (1 - np.exp(-1j * w)) ** 2 * np.exp(1j * w * k)).real
    return out


def test_clean_voltage_equals_the_estimator_on_the_reference_injection():
    """v_clean_tau: the same as the high-passed estimator fed with the reference's cleaned
    injection instead of the measured voltage (and the measured current)."""
    v, i = _rc(3000)
    tau_hp, tau = 1.6e-3, 5e-3
    a = math.exp(-50e-6 / tau_hp)
    ours = Core(tau_hp=tau_hp, v_clean_tau=tau, **QUIET).process(v, i, t0=0.0, outputs=("C_hat", "Rs_hat"))
    vin = _clean_reference(v, tau)
    hv = lfilter([a, -a], [1.0, -a], vin)
    hi = lfilter([a, -a], [1.0, -a], i - i[0])
    ref = Core(**QUIET).process(hv, hi, t0=0.0, outputs=("C_hat", "Rs_hat"))
    for name in ("C_hat", "Rs_hat"):
        assert np.allclose(ours[name][200:], ref[name][200:], rtol=1e-7, atol=0.0), name


def test_clean_voltage_removes_the_voltage_noise():
    """A steady injection with voltage noise only: the cleaned regressor leaves a fifth of the
    noise in C_hat that the measured voltage does (measured 0.22x).  The mean moves by 0.5 %:
    the average's ripple at 2 f_e leaves a fixed conjugate part in the injection phasor, a
    constant factor on C that the calibration absorbs like model 2's own."""
    rng = np.random.default_rng(5)
    n, Ts, w = 20000, 50e-6, 2 * np.pi * 1000
    t = np.arange(n) * Ts
    C, Rs = 1.2e-10, 1.2e6
    I = 100 / complex(Rs, -1 / (w * C))
    v = 300 + 100 * np.sin(w * t) + 0.3 * rng.standard_normal(n)
    i = np.abs(I) * np.sin(w * t + np.angle(I))
    kw = dict(tau_hp=1.6e-3, **QUIET)
    raw = np.array(Core(**kw).process(v, i, t0=0.0, outputs=("C_hat",))["C_hat"][5000:])
    clean = np.array(Core(v_clean_tau=10e-3, **kw).process(v, i, t0=0.0, outputs=("C_hat",))["C_hat"][5000:])
    assert clean.std() < 0.3 * raw.std()
    assert abs(clean.mean() / raw.mean() - 1) < 1e-2


@pytest.mark.parametrize("kw,name", [(dict(v_clean_tau=1e-2), "v_clean_tau"),
                                     (dict(v_clean_tau=1e-2, tau_hp=1e-3, f_e=600.0, comb_fractional=1),
                                      "v_clean_tau"),
                                     (dict(v_clean_tau=-1.0, tau_hp=1e-3), "v_clean_tau")])
def test_clean_refusals(kw, name):
    with pytest.raises(ParameterError, match=name):
        Core(**kw)


def _round_trip(kw, v, i, split):
    """The state after ``split`` samples, through JSON, continues exactly as the original;
    returns that state."""
    import json
    e = Core(**kw)
    e.process(v[:split], i[:split], t0=0.0)
    st = json.loads(json.dumps(e.get_state()))
    first = e.process(v[split:], i[split:])
    fresh = Core(**kw)
    fresh.set_state(st)
    assert fresh.process(v[split:], i[split:]) == first
    return st


def test_clean_state_round_trip():
    v, i = _rc(3000)
    _round_trip(dict(tau_hp=1.6e-3, v_clean_tau=1e-2, post_filter=3), v, i, 1234)


def _adaptive_reference(y, Ts, rate, rest, v0, tau, lead, x0, P0=1e6, floor=0.0):
    """kf_rest_rate > 0: a fixed-rate textbook filter gives the motion indicator |c_dot / y|,
    averaged by scipy's first-order filter; it schedules a second textbook filter's rate
    (linear from the indicator's floor to v0)."""
    F = np.array([[1.0, Ts], [0.0, 1.0]])
    G = np.array([[Ts ** 3 / 3, Ts ** 2 / 2], [Ts ** 2 / 2, Ts]])
    H = np.array([[1.0, 0.0]])

    def run(rates):
        x, P, out, vel = np.array([x0, 0.0]), np.eye(2) * P0, [], []
        for yk, r in zip(y, rates):
            x = F @ x
            P = F @ P @ F.T + r ** 3 * G
            K = P @ H.T / (H @ P @ H.T + 1.0)
            x = x + (K * (yk - H @ x)).ravel()
            P = (np.eye(2) - K @ H) @ P
            out.append(x[0] + lead * x[1])
            vel.append(x[1])
        return np.array(out), np.array(vel)

    _, vel = run(np.full(len(y), rate))
    a = Ts / tau
    m = lfilter([a], [1.0, a - 1.0], np.abs(vel / y))
    return run(rest + (rate - rest) * np.clip((m - floor) / (v0 - floor), 0.0, 1.0))[0]


def _rc_steps(n=8000, Ts=50e-6, seed=5):
    """The series RC of _rc with C at rest, then a fast 30 % rise (a snap-through), then rest."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * Ts
    C = 1.1e-10 * (1 + 0.3 * np.clip((t - 0.15) / 0.03, 0.0, 1.0))
    w = 2 * np.pi * 1000
    q = C * (300 + 100 * np.sin(w * t))
    v = 300 + 100 * np.sin(w * t) + 0.3 * rng.standard_normal(n)
    i = np.gradient(q, Ts) + 0.2e-6 * rng.standard_normal(n)
    return v, i, C


@pytest.mark.parametrize("kw,rest,v0,floor", [
    (dict(), 40.0, 3.0, 0.0),
    (dict(tau_hp=1.6e-3, calib_map=1, c_ref=9e-11, calib_a1=5e-3), 40.0, 3.0, 0.0),
    (dict(tau_hp=1.6e-3), 5.0, 5.0, 0.8)])
def test_adaptive_kalman_equals_a_numpy_reference_on_the_comb_output(kw, rest, v0, floor):
    v, i, _ = _rc_steps()
    rate, tau, lead = 241.0, 5e-3, 0.8e-3
    comb = Core(post_filter=1, **kw).process(v, i, t0=0.0, outputs=("C_hat",))["C_hat"]
    ours = Core(post_filter=3, kf_rate=rate, kf_lead=lead, kf_rest_rate=rest, kf_motion=v0,
                kf_motion_tau=tau, kf_motion_floor=floor, **kw).process(
                    v, i, t0=0.0, outputs=("C_hat", "C_raw"))
    ref = _adaptive_reference(np.array(comb[1:]), 50e-6, rate, rest, v0, tau, lead,
                              Core().params["C_init"], floor=floor)
    assert np.allclose(ours["C_hat"][1:], ref, rtol=1e-9, atol=0.0)
    assert ours["C_raw"] == Core(post_filter=1, **kw).process(v, i, t0=0.0, outputs=("C_raw",))["C_raw"]


def test_adaptive_kalman_smooths_at_rest_and_pays_at_the_onset():
    """What it is for, and its price: half the noise of the fixed rate while C is at rest; at
    the onset of a fast 30 % rise the indicator needs a few ms to reach kf_rate, so the
    excess error in the rise (over the model's constant bias, the same for both) is larger
    (measured 1.98 % against 1.07 % of C): bounded here at 2.5x."""
    v, i, C = _rc_steps(12000)
    fixed = np.array(Core(post_filter=3, kf_lead=0.8e-3).process(v, i, t0=0.0, outputs=("C_hat",))["C_hat"])
    adapt = np.array(Core(post_filter=3, kf_lead=0.8e-3, kf_rest_rate=40.0).process(
        v, i, t0=0.0, outputs=("C_hat",))["C_hat"])
    C = np.concatenate([[C[0]], C[:-1]])            # the output after sample k is row k + 1
    k = lambda t: int(round(t / 50e-6))
    ef, ea = fixed / C - 1, adapt / C - 1
    bias = np.median(ef[k(0.08):k(0.15)])
    assert abs(np.median(ea[k(0.08):k(0.15)]) - bias) < 2e-4
    for part in (slice(k(0.08), k(0.15)), slice(k(0.45), None)):
        assert np.std(ea[part]) < 0.6 * np.std(ef[part])
    snap = slice(k(0.15), k(0.21))
    assert np.max(np.abs(ea[snap] - bias)) < 2.5 * np.max(np.abs(ef[snap] - bias))


@pytest.mark.parametrize("seed", [5, 6])
def test_the_motion_floor_lets_the_rest_rate_act(seed):
    """kf_motion_floor: the measurement noise alone keeps the motion indicator near 0.5 1/s,
    which without a floor holds the rate well above kf_rest_rate at rest (kf_rest_rate 5 with
    kf_motion 5: rest noise only 0.45-0.7x kf_rest_rate 40's).  With the floor at 0.8 1/s the
    rate is kf_rest_rate at rest: noise 0.2-0.4x kf_rest_rate 40's (measured, seeds 5-7), and
    0.4-0.7x the same rate without the floor.  The price is the onset of motion: the indicator
    must first climb past the floor (the error in a fast 30 % rise, over the constant bias:
    measured 4.2-4.4 % of C against 1.9 %; in the best configuration the charge path carries the
    fast motion above a few hundred volts)."""
    v, i, C = _rc_steps(12000, seed=seed)
    C = np.concatenate([[C[0]], C[:-1]])            # the output after sample k is row k + 1
    k = lambda t: int(round(t / 50e-6))
    rests = (slice(k(0.08), k(0.15)), slice(k(0.45), None))

    def run(**kw):
        c = np.array(Core(post_filter=3, kf_lead=0.8e-3, **kw).process(
            v, i, t0=0.0, outputs=("C_hat",))["C_hat"])
        e = c / C - 1
        bias = np.median(e[rests[0]])
        return [np.std(e[r]) for r in rests], np.max(np.abs(e[k(0.15):k(0.21)] - bias))

    r40, snap40 = run(kf_rest_rate=40.0)
    r5, _ = run(kf_rest_rate=5.0, kf_motion=5.0)
    floor, snap = run(kf_rest_rate=5.0, kf_motion=5.0, kf_motion_floor=0.8)
    for a, b, c in zip(floor, r5, r40):
        assert a < 0.5 * c and a < 0.8 * b, (floor, r5, r40)
    assert snap < 2.6 * snap40 and snap < 0.05, (snap, snap40)


@pytest.mark.parametrize("kw,name", [
    (dict(kf_rest_rate=40.0), "kf_rest_rate"), (dict(kf_rest_rate=40.0, post_filter=1), "kf_rest_rate"),
    (dict(post_filter=3, kf_rest_rate=300.0), "kf_rest_rate"),
    (dict(post_filter=3, kf_rest_rate=-1.0), "kf_rest_rate"),
    (dict(post_filter=3, kf_rest_rate=40.0, kf_motion=0.0), "kf_motion"),
    (dict(post_filter=3, kf_rest_rate=40.0, kf_motion_tau=1e-5), "kf_motion_tau"),
    (dict(post_filter=3, kf_rest_rate=40.0, kf_motion_floor=3.0), "kf_motion_floor"),
    (dict(post_filter=3, kf_rest_rate=40.0, kf_motion_floor=-0.1), "kf_motion_floor"),
    (dict(post_filter=3, kf_rest_rate=float("nan")), "kf_rest_rate")])
def test_adaptive_refusals(kw, name):
    with pytest.raises(ParameterError, match=name):
        Core(**kw)


def test_adaptive_state_round_trip_and_off_is_bit_identical():
    v, i, _ = _rc_steps(5000)
    st = _round_trip(dict(tau_hp=1.6e-3, post_filter=3, kf_rest_rate=40.0, calib_map=1,
                          c_ref=9e-11), v, i, 3111)
    with pytest.raises(ParameterError, match="kalman"):
        Core(tau_hp=1.6e-3, post_filter=3, calib_map=1, c_ref=9e-11).set_state(st)
    off = Core(post_filter=3, kf_rest_rate=0.0).process(v, i, t0=0.0)
    assert off == Core(post_filter=3).process(v, i, t0=0.0)
