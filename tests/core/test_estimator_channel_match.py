"""Channel matching (v_match_tau, deasense.core.estimator.channel_match): the voltage
samples low-passed like a lagging current channel.  Checked against scipy (the filter),
against the analytic bias a lagging current gives a series RC at the sensing frequency, and
for its state and refusals."""
import math

import numpy as np
import pytest
from scipy.signal import cont2discrete, freqz, lfilter, lfilter_zi

from deasense.core.errors import ParameterError, StepError
from deasense.core.estimator import SelfSensingEstimatorCore as Core

TS = 50e-6
TAU = 5e-6                       # the current channel of the lag device (amplifier i_lag_tau)
RS = 1.3e6
C = 1.2e-10
W = 2 * math.pi * 1000.0
#: model 5 (exact for a sine-driven RC at f_e), the comb, a long memory: a noise-free
#: constant RC is then estimated to rounding
PAR = dict(model=5, mu=0.99, post_filter=1)


def _discrete_lag():
    """The first-order low-pass tau x_f' = x - x_f, discretised by scipy for a first-order
    hold: (b, a)."""
    num, den, _ = cont2discrete(([1.0], [TAU, 1.0]), TS, method="foh")
    return np.ravel(num), np.ravel(den)


def _lag(x):
    """That low-pass on the samples x, started at rest at the first sample."""
    b, a = _discrete_lag()
    return lfilter(b, a, x, zi=lfilter_zi(b, a) * x[0])[0]


def _rc(n=4000):
    """A series RC at steady state under 1 kV + 100 V at 1 kHz: i = Im(A e^{jwt} / Z)."""
    t = np.arange(n) * TS
    Z = RS + 1.0 / (1j * W * C)
    v = 1000.0 + 100.0 * np.sin(W * t)
    i = np.imag(100.0 * np.exp(1j * W * t) / Z)
    return t, v, i


def _run(params, v, i):
    out = Core(**params).process(v, i, t0=0.0, outputs=("C_hat", "Rs_hat"))
    return np.array(out["C_hat"]), np.array(out["Rs_hat"])


def test_the_matched_voltage_is_the_lag_scipy_discretises():
    rng = np.random.default_rng(3)
    v = 500.0 + np.cumsum(rng.standard_normal(3000))
    core = Core(v_match_tau=TAU)
    core.process(v, np.full(v.size, 1e-6) + 1e-9 * rng.standard_normal(v.size), t0=0.0,
                 outputs=())
    vm, vlast, first = core.get_state()["kernel"]["channel_match"]
    assert vm == pytest.approx(_lag(v)[-1], rel=1e-12)
    assert (vlast, first) == (v[-1], 0)


def test_a_lagging_current_biases_the_rc_as_analysed_and_matching_removes_it():
    t, v, i = _rc()
    il = _lag(i)
    late = t > 0.1
    C0, R0 = _run(PAR, v, i)
    Cl, Rl = _run(PAR, v, il)
    Cm, Rm = _run(dict(PAR, v_match_tau=TAU), v, il)
    # the reference: without the lag model 5 is exact
    assert np.max(np.abs(C0[late] / C - 1)) < 1e-6
    # the sampled current is i through the discrete lag H at f_e, so model 5 (exact at f_e)
    # identifies Z / H: Rs' = Re, C' = -1 / (w Im); about Rs + tau / C and C / (1 - w^2 tau Rs C)
    _, H = freqz(*_discrete_lag(), worN=[W * TS])
    Zl = (RS + 1.0 / (1j * W * C)) / H[0]
    dC = -1.0 / (W * Zl.imag) / C - 1.0                  # +2.7 %
    dR = Zl.real - RS                                    # +46 kOhm (tau / C = 42 kOhm)
    assert dC == pytest.approx(1.0 / (1.0 - W * W * TAU * RS * C) - 1.0, rel=0.2)
    assert dR == pytest.approx(TAU / C, rel=0.2)
    assert np.median(Cl[late] / C - 1) == pytest.approx(dC, rel=1e-3)
    assert np.median(Rl[late] - RS) == pytest.approx(dR, rel=1e-3)
    # matched, both channels went through the same filter: the RC is back to rounding
    assert np.max(np.abs(Cm[late] / C - 1)) < 1e-6
    assert np.max(np.abs(Rm[late] - RS)) < 1e-3 * dR


def test_state_round_trip_continues_bit_for_bit():
    t, v, i = _rc(1200)
    il = _lag(i)
    p = dict(PAR, v_match_tau=TAU)
    whole = Core(**p).process(v, il, t0=0.0, outputs=("C_hat",))["C_hat"]
    a = Core(**p)
    a.process(v[:700], il[:700], t0=0.0, outputs=())
    b = Core(**p)
    b.set_state(a.get_state())
    rest = b.process(v[700:], il[700:], outputs=("C_hat",))["C_hat"]
    assert rest == whole[700:]


def test_a_refused_sample_changes_nothing():
    t, v, i = _rc(600)
    p = dict(PAR, v_match_tau=TAU)
    ref = Core(**p).process(v, i, t0=0.0, outputs=("C_hat",))["C_hat"]
    core = Core(**p)
    core.process(v[:300], i[:300], t0=0.0, outputs=())
    with pytest.raises(StepError, match="v"):
        core.step(300 * TS, TS, float("nan"), float(i[300]))
    assert core.process(v[300:], i[300:], outputs=("C_hat",))["C_hat"] == ref[300:]


def test_malformed_state_is_refused_and_default_has_no_such_state():
    core = Core(v_match_tau=TAU)
    st = core.get_state()
    st["kernel"]["channel_match"] = [1.0, float("inf"), 0]
    with pytest.raises(ParameterError, match="channel_match"):
        core.set_state(st)
    assert "channel_match" not in Core().get_state()["kernel"]
    with pytest.raises(ParameterError, match="v_match_tau"):
        Core(v_match_tau=-1e-6)
