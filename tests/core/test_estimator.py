"""SelfSensingEstimatorCore: declarations, physics against the RC reference, contract."""
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter, lfilter_zi

from deasense.core.errors import ParameterError, StepError
from deasense.core.estimator.estimator import SelfSensingEstimatorCore as Core
from deasense.core.estimator.models import C_MAX, R_SCALE, capacitance_gain, theta_of
from rc_reference import C0, RL, RS, rc_samples

TS = 50e-6
INTERFACE_PARAMS = {"model": 2, "mu": 0.7, "tau_f": 250e-6, "f_e": 1000.0, "T_s": 50e-6,
                    "post_filter": 1, "c_ref": None, "calib_a0": None, "calib_a1": None,
                    "calib_a2": None, "calib_a3": None}
INTERFACE_OUTPUTS = {"C_hat": "F", "C_raw": "F", "Rs_hat": "Ohm", "Rl_hat": "Ohm", "d_hat": "m"}


def test_declarations_follow_interface():
    params = {p.name: p for p in Core.PARAMETERS}
    for name, default in INTERFACE_PARAMS.items():
        assert name in params
        if default is not None:
            assert params[name].default == default
    assert params["model"].integer and params["post_filter"].integer
    assert params["T_s"].unit == "s" and params["f_e"].unit == "Hz" and params["c_ref"].unit == "F"
    assert all(params[f"calib_a{k}"].unit == "m" for k in range(4))
    assert all(p.description for p in Core.PARAMETERS)
    outs = {s.name: s.unit for s in Core.OUTPUTS}
    for name, unit in INTERFACE_OUTPUTS.items():
        assert outs[name] == unit
    assert [s.name for s in Core.INPUTS] == ["v", "i"] and [s.unit for s in Core.INPUTS] == ["V", "A"]
    core = Core()
    for s in Core.OUTPUTS:
        assert math.isfinite(getattr(core, s.name))


def _run(model, f_e=1000.0, n=2000, **kw):
    t, v, i, C = rc_samples(f_e=f_e, n=n, **({"dC": kw.pop("dC")} if "dC" in kw else {}))
    core = Core(model=model, f_e=f_e, **kw)
    return core.process(v, i), C


def _equivalent_series(f_e):
    """Series (C, Rs) equivalent at f_e of Rs + (C || Rl): what an exact RC-series fit must find."""
    w = 2 * math.pi * f_e
    Z = RS + 1 / (1j * w * C0 + 1 / RL)
    return -1 / (w * Z.imag), Z.real


def _bias(r, n):
    C = np.mean(r["C_hat"][n // 2:]) / C0 - 1
    Rs = np.mean(r["Rs_hat"][n // 2:]) / RS - 1
    return C, Rs


# measured noise-free steady-state biases (relative to C0 = 0.12 nF, Rs = 1.6 MOhm), defaults
MEASURED = {  # (f_e, model): (C bias, Rs bias)
    (1000.0, 1): (-8.1966e-3, 1.3129e-1), (1000.0, 2): (-8.2375e-3, 1.3140e-1),
    (1000.0, 3): (6.5346, None), (1000.0, 4): (-1.8205e-2, None),
    (1000.0, 5): (7.02e-7, 1.0994e-4),
    (200.0, 1): (-2.8734e-4, 1.3025e-1), (200.0, 2): (-3.2849e-4, 1.3300e-1),
    (200.0, 3): (2.8581e-1, None), (200.0, 4): (1.0819e-1, None),
    (200.0, 5): (5.15e-7, 2.7485e-3),
}


@pytest.mark.parametrize("f_e, n", [(1000.0, 2000), (200.0, 4000)])
@pytest.mark.parametrize("model", [1, 2, 3, 4, 5])
def test_steady_state_bias_per_model(model, f_e, n):
    r, _ = _run(model, f_e, n, Rl_init=1e12)
    cb, rb = _bias(r, n)
    mc, mr = MEASURED[(f_e, model)]
    # the comb leaves no ripple at all on the steady state (harmonics of f_e only)
    assert np.ptp(r["C_hat"][n // 2:]) < 1e-11 * C0 * (1e3 if model == 3 else 1)
    if model in (3, 4):
        assert cb == pytest.approx(mc, rel=1e-3)
        assert r["Rs_hat"][-1] == 0.0 and r["Rl_hat"][-1] == 0.0
        return
    assert cb == pytest.approx(mc, abs=2e-7 if model == 5 else 1e-6)
    assert rb == pytest.approx(mr, rel=1e-4)
    Ceq, Rseq = _equivalent_series(f_e)
    w = 2 * math.pi * f_e
    K = math.tan(w * TS / 2) / w
    if model == 5:   # independent reference: exact series equivalent at f_e
        assert np.mean(r["C_hat"][n // 2:]) / Ceq - 1 == pytest.approx(0.0, abs=1e-6)   # measured 7e-7
        assert np.mean(r["Rs_hat"][n // 2:]) / Rseq - 1 == pytest.approx(0.0, abs=1e-12)
    if model == 2:   # the same theta read with (20): C (T/2)/K and Rs + K/C
        assert np.mean(r["C_hat"][n // 2:]) / (Ceq * TS / 2 / K) - 1 == pytest.approx(0.0, abs=1e-6)
        assert np.mean(r["Rs_hat"][n // 2:]) / (Rseq + K / Ceq) - 1 == pytest.approx(0.0, abs=5e-7)
    if model == 1:   # noise-free data: even the leakage is found
        assert np.mean(r["Rl_hat"][n // 2:]) / RL - 1 == pytest.approx(-2.1e-5, abs=2e-6)
    else:
        assert r["Rl_hat"][-1] == 0.0


def test_trapezoid_removes_forward_euler_bias_tenfold():
    for f_e, n in ((1000.0, 2000), (200.0, 4000)):
        c2, r2 = _bias(_run(2, f_e, n)[0], n)
        c5, r5 = _bias(_run(5, f_e, n)[0], n)
        assert abs(c2) > 10 * abs(c5) and abs(r2) > 10 * abs(r5)
    c2, r2 = _bias(_run(2)[0], 2000)
    assert c2 < -8e-3 and r2 > 0.13          # visible at M = 20


def test_pure_capacitor_bias_depends_on_sensing_frequency():
    for model in (3, 4):
        hi = _bias(_run(model, 1000.0, 2000)[0], 2000)[0]
        lo = _bias(_run(model, 200.0, 4000)[0], 4000)[0]
        assert abs(hi - lo) > 0.1            # measured 6.2 (model 3), 0.126 (model 4)
    # the RC-series capacitance barely moves with f_e (paper, Sec. IV.A): < 1e-6 for model 5
    c5 = [_bias(_run(5, f, n)[0], n)[0] for f, n in ((1000.0, 2000), (200.0, 4000))]
    assert abs(c5[0] - c5[1]) < 1e-6


# measured tracking error of C_hat for C = C0 (1 + 0.125 sin(2 pi 10 Hz t)) (25 % peak to peak),
# relative to C(t - 14 T_s) (comb delay 9.5 + prefilter ~5 samples), samples 1000..4000
TRACKING = {1: (8.189e-3, 8.43e-3), 2: (8.200e-3, 8.39e-3), 4: (2.444e-2, 3.49e-2), 5: (8.24e-5, 1.73e-4)}


@pytest.mark.parametrize("model", [1, 2, 3, 4, 5])
def test_tracking_varying_capacitance(model):
    r, C = _run(model, n=4000, dC=0.125)
    ch = np.array(r["C_hat"])
    err = ch[1000:] / C[1000 - 14:4000 - 14] - 1
    rms, peak = np.sqrt(np.mean(err ** 2)), np.max(np.abs(err))
    if model == 3:
        assert rms > 1.0                      # (23) is useless here: f_e ~ f_p (measured 8.2)
        return
    mrms, mpeak = TRACKING[model]
    assert rms == pytest.approx(mrms, rel=0.01)
    assert peak < mpeak * 1.01
    # without the delay the error is dominated by the 0.7 ms lag (12.5 % * 2 pi 10 Hz * 0.7 ms)
    e0 = ch[1000:] / C[1000:4000] - 1
    assert np.sqrt(np.mean(e0 ** 2)) > 3.5e-3


def _numpy_pipeline(model, v, i, tau_f=250e-6, mu=0.7, p0=1e4, f_e=1000.0, post=1, rho=0.95,
                    C_init=1e-10, Rs_init=1e6, Rl_init=1e10):
    """The estimator recomputed with numpy/scipy: lfilter prefilter, exponentially weighted LS
    (the closed form of RLS with forgetting), extraction, convolution comb / lfilter notch."""
    v = np.asarray(v, float)
    i = np.asarray(i, float) * R_SCALE
    a = math.exp(-TS / tau_f) if tau_f > 0 else 0.0
    b, aa = [1 - a], [1, -a]
    fv = lfilter(b, aa, v, zi=lfilter_zi(b, aa) * v[0])[0]
    fi = lfilter(b, aa, i, zi=lfilter_zi(b, aa) * i[0])[0]
    y = fv[1:] - fv[:-1]
    cols = {1: [fv[:-1], fi[1:], fi[:-1]], 2: [fi[1:], fi[:-1]], 5: [fi[1:], fi[:-1]],
            3: [fi[:-1]], 4: [fi[1:]]}[model]
    phi = np.stack(cols, axis=1)
    N, n = phi.shape
    th0 = np.array(theta_of(model, C_init, Rs_init, Rl_init, TS, f_e))
    A = lfilter([1], [1, -mu], phi[:, :, None] * phi[:, None, :], axis=0)
    B = lfilter([1], [1, -mu], phi * y[:, None], axis=0)
    prior = mu ** np.arange(N) / p0
    A += prior[:, None, None] * np.eye(n)
    B += prior[:, None] * th0
    theta = np.linalg.solve(A, B[:, :, None])[:, :, 0]
    if model == 1:
        den = (1 + theta[:, 0]) * theta[:, 1] + theta[:, 2]
    elif model in (2, 5):
        den = theta[:, 0] + theta[:, 1]
    else:
        den = theta[:, 0]
    kC = capacitance_gain(model, TS, f_e)
    ok = den > kC / C_MAX                     # singular extraction: hold the previous value
    last = np.maximum.accumulate(np.where(ok, np.arange(N), -1))
    C = np.where(last >= 0, kC / den[np.maximum(last, 0)], C_init)
    M = round(1 / (TS * f_e))
    if post == 1:
        Ch = np.convolve(np.concatenate([np.full(M - 1, C_init), C]), np.ones(M) / M, mode="valid")
    elif post == 2:
        c = math.cos(2 * math.pi / M)
        b0 = (1 - 2 * rho * c + rho ** 2) / (2 - 2 * c)
        nb, na = [b0, -2 * c * b0, b0], [1, -2 * rho * c, rho ** 2]
        Ch = lfilter(nb, na, C, zi=lfilter_zi(nb, na) * C_init)[0]
    else:
        Ch = C
    return C, Ch, theta


@pytest.mark.parametrize("model, post, form, tau_f", [
    (1, 1, 1, 250e-6), (2, 1, 1, 250e-6), (3, 1, 1, 250e-6), (4, 2, 1, 250e-6), (5, 0, 0, 0.0),
    (2, 2, 0, 250e-6), (5, 1, 1, 1e-3)])
def test_kernel_equals_independent_numpy_pipeline(model, post, form, tau_f):
    t, v, i, C = rc_samples(f_e=1000.0, n=4000, dC=0.125)
    v, i = v[:1500], i[:1500]
    core = Core(model=model, post_filter=post, rls_form=form, tau_f=tau_f)
    r = core.process(v, i)
    C_ref, Ch_ref, _ = _numpy_pipeline(model, v, i, tau_f=tau_f, post=post)
    cr = np.array(r["C_raw"][1:])
    ch = np.array(r["C_hat"][1:])
    k0 = 100     # after the prior's weight mu^k / p0 (and the bounded form's start clip) has gone
    tol = 1e-6 if model == 3 else 1e-9    # (23) has near-singular samples (phi through zero)
    np.testing.assert_allclose(cr[k0:], C_ref[k0:], rtol=tol)
    if post != 2:   # the notch is IIR: it remembers the start-up, compare the comb/none only
        np.testing.assert_allclose(ch[k0 + 20:], Ch_ref[k0 + 20:], rtol=tol)


def test_notch_post_filter_tracks_dc_and_removes_fe():
    r, _ = _run(5, n=2000, post_filter=2)
    ch = np.array(r["C_hat"][1000:])
    assert np.mean(ch) / C0 - 1 == pytest.approx(0.0, abs=2e-5)
    assert np.ptp(ch) / C0 < 0.2 * np.ptp(r["C_raw"][1000:]) / C0   # f_e content removed; 2 f_e passes


@pytest.mark.parametrize("monitor", [True, False])
@pytest.mark.parametrize("form", [0, 1])
def test_no_excitation_stays_finite(form, monitor):
    """0.5 s of v = 300 V, i = 0, then the injection: both forms recover, with the excitation
    monitor (held, P untouched) and without it (the paper's estimator updating every sample)."""
    kw = {} if monitor else {"excite_snr": 0.0, "clip_run": 0, "excite_drop": 0.0}
    core = Core(rls_form=form, post_filter=1, **kw)
    for k in range(10000):
        core.step(k * TS, TS, 300.0, 0.0)
    for s in Core.OUTPUTS:
        assert math.isfinite(getattr(core, s.name))
    st = core.get_state()["kernel"]
    assert all(math.isfinite(x) for x in st["P"])
    if monitor:
        # held from the first sensing period on: the RLS never saw the gap
        assert core.excited == 0.0 and st["P"] == [1e4, 0.0, 1e4] and core.rls_resets == 0
        assert core.C_hat == 1e-10
        assert any("excitation lost" in m[1] for m in core.drain_messages())
    elif form == 1:
        assert core.rls_resets == 0 and st["P"][0] + st["P"][2] <= 2e4 * (1 + 1e-12)
    else:
        assert core.rls_resets >= 4          # plain (12) overflowed every ~2000 samples, caught
    # excitation again
    t, v, i, C = rc_samples(f_e=1000.0, n=2000)
    r = core.process(v, i)
    bias = np.mean(r["C_hat"][-500:]) / C0 - 1
    assert bias == pytest.approx(-8.2375e-3, abs=1e-6)
    # within 0.5 % of the converged value after 33 (no monitor) / 41 (monitor: one period to
    # judge the return) samples, measured; 60 here
    assert np.all(np.abs(np.array(r["C_hat"][60:]) / C0 - 1 + 8.2375e-3) < 5e-3)
    assert core.excited == 1.0
    if not monitor and form == 0:
        # the wound-up P (~1e32) meets phi' P phi ~ 1e34: P - g g'/s cancels to 0 or below;
        # the plain form's positive-definiteness reset (rls.py) starts it afresh
        assert core.rls_resets >= 5


@pytest.mark.parametrize("model, post", [(1, 1), (2, 1), (3, 2), (4, 0), (5, 2)])
def test_state_save_restore_is_exact(model, post):
    t, v, i, C = rc_samples(f_e=1000.0, n=4000, dC=0.125)
    core = Core(model=model, post_filter=post)
    core.process(v[:333], i[:333])
    s = json.loads(json.dumps(core.get_state()))
    a = core.process(v[333:600], i[333:600])
    other = Core(model=model, post_filter=post)
    other.set_state(s)
    b = other.process(v[333:600], i[333:600])
    core.set_state(s)
    c = core.process(v[333:600], i[333:600])
    assert a == b == c
    with pytest.raises(ParameterError):
        Core(model=2 if model != 2 else 5).set_state(s)


@pytest.mark.parametrize("kw, name", [
    ({"mu": 0.0}, "mu"), ({"mu": 1.5}, "mu"), ({"model": 6}, "model"), ({"model": 2.5}, "model"),
    ({"f_e": 1234.0}, "f_e"), ({"T_s": -1.0}, "T_s"), ({"post_filter": 4}, "post_filter"),
    ({"tau_f": -1e-6}, "tau_f"), ({"c_ref": 0.0}, "c_ref"), ({"notch_rho": 1.0}, "notch_rho"),
    ({"f_e": 20000.0}, "f_e"), ({"typo": 1.0}, "typo"), ({"rls_form": 2}, "rls_form")])
def test_bad_parameters(kw, name):
    with pytest.raises(ParameterError, match=name):
        Core(**kw)


@pytest.mark.parametrize("args", [(0.0, 40e-6, 300.0, 1e-5), (0.0, 0.0, 300.0, 1e-5),
                                  (0.0, math.nan, 300.0, 1e-5), (0.0, TS, math.nan, 1e-5),
                                  (0.0, TS, 300.0, math.inf), (math.inf, TS, 300.0, 1e-5)])
def test_refused_step_leaves_state_untouched(args):
    t, v, i, C = rc_samples(f_e=1000.0, n=2000)
    core = Core()
    core.process(v[:100], i[:100])
    before = core.get_state()
    with pytest.raises(StepError):
        core.step(*args)
    assert core.get_state() == before
    core.step(100 * TS, TS * (1 + 1e-7), v[100], i[100])   # within tolerance: accepted


def test_process_equals_step_loop_and_class_call():
    t, v, i, C = rc_samples(f_e=1000.0, n=2000)
    a = Core(model=5)
    r = a.process(v[:200], i[:200])
    b = Core(model=5)
    for k in range(200):
        Core.step(b, k * TS, TS, float(v[k]), float(i[k]))
    assert b.C_hat == r["C_hat"][-1] and b.Rs_hat == r["Rs_hat"][-1]


def test_calibration_polynomial_applied_to_c_hat():
    r, _ = _run(5, n=400, c_ref=1.1e-10, calib_a0=1e-3, calib_a1=2e-2, calib_a3=-1e-2)
    x = np.array(r["C_hat"]) / 1.1e-10 - 1
    np.testing.assert_allclose(r["d_hat"], 1e-3 + 2e-2 * x - 1e-2 * x ** 3, rtol=1e-12, atol=1e-18)


def test_runtime_modules_import_without_numpy():
    src = Path(__file__).resolve().parents[2] / "src"
    code = ("import sys; sys.modules['numpy'] = None; sys.modules['scipy'] = None\n"
            "import deasense.core.estimator.estimator, deasense.core.estimator.rls, deasense.core.estimator.models, deasense.core.estimator.filters, "
            "deasense.core.estimator.calibration\n"
            "c = deasense.core.estimator.estimator.SelfSensingEstimatorCore(model=1, post_filter=2)\n"
            "[c.step(k * 50e-6, 50e-6, 300.0 + k % 7, 1e-6 * (k % 5)) for k in range(50)]\n"
            "assert 'numpy' not in {m for m in sys.modules if sys.modules[m] is not None}\n"
            "print(c.C_hat)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={"PYTHONPATH": str(src)})
    assert out.returncode == 0, out.stderr


def test_capacitance_noise_grows_with_rs_c():
    """Model (20) takes C from theta_1 + theta_2 = T_s / C, a small difference of two
    parameters of size Rs: with the Table I estimator and the default measurement noise
    (0.2 uA, 0.3 V white) the relative C_hat noise grows with Rs C.  This is why the plant's
    Rs is mostly the series resistor (docs/ARCHITECTURE.md, "Self-sensing accuracy").
    Measured: 0.18 % RMS at C 0.09 nF / Rs 1.19 MOhm (107 us), 0.44 % at 0.18 nF / 2.29 MOhm
    (412 us).  Exact steady-state RC currents, so the spread is noise only."""
    Ts, n = 50e-6, 40000
    t = np.arange(n) * Ts
    w = 2 * math.pi * 1000.0

    def noise(c, rs):
        v = 1500.0 + 100.0 * np.sin(w * t)
        i = np.imag(100.0 * np.exp(1j * w * t) / (rs + 1 / (1j * w * c)))
        rng = np.random.default_rng(0)
        core = Core()
        core.initialize(0.0)
        out = core.process(v + 0.3 * rng.standard_normal(n), i + 0.2e-6 * rng.standard_normal(n),
                           outputs=["C_hat"])
        return float(np.std(np.asarray(out["C_hat"])[2000:]) / c)
    low, high = noise(0.09e-9, 1.19e6), noise(0.18e-9, 2.29e6)
    assert 0.0015 < low < 0.0021 and 0.0038 < high < 0.0050, (low, high)
    assert high > 2.0 * low
