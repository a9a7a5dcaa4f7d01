"""Prefilter F(z), comb (29), notch (28): measured by feeding signals through them."""
import math
import random

import pytest

from deasense.core.errors import ParameterError
from deasense.core.estimator.filters import comb_length, notch_coefficients
from references.filters import Comb, LowPass, Notch

TS = 50e-6


def test_lowpass_pole_and_unit_dc_gain():
    tau = 250e-6
    f = LowPass(tau, TS)
    ys = [f.step(1.0) for _ in range(400)]
    # step response of the exact discretisation: 1 - a^(k+1), a = exp(-T_s/tau)
    a = math.exp(-TS / tau)
    for k in (0, 1, 5, 50):
        assert ys[k] == pytest.approx(1.0 - a ** (k + 1), rel=1e-13)
    assert ys[-1] == pytest.approx(1.0, rel=1e-15)
    # the continuous step response sampled at k T_s (independent of the formula above)
    assert ys[9] == pytest.approx(1.0 - math.exp(-10 * TS / tau), rel=1e-13)


def test_lowpass_disabled_and_state():
    f = LowPass(0.0, TS, x0=3.0)
    assert [f.step(x) for x in (1.0, -2.0, 5.5)] == [1.0, -2.0, 5.5]
    g = LowPass(1e-3, TS)
    g.step(1.0)
    s = g.get_state()
    a = [g.step(x) for x in (2.0, 3.0)]
    g.set_state(s)
    assert [g.step(x) for x in (2.0, 3.0)] == a


@pytest.mark.parametrize("M", [20, 100, 7])
def test_comb_unit_dc_gain_and_zeros_at_multiples_of_fe(M):
    c = Comb(M, x0=0.0)
    out = [c.step(2.5) for _ in range(3 * M)]
    assert all(abs(y - 2.5) < 1e-15 * 2.5 * M for y in out[M - 1:])
    for h in range(1, M):                        # every multiple of f_e = f_s / M up to f_s
        c = Comb(M)
        for k in range(3 * M):
            y = c.step(math.cos(2 * math.pi * h * k / M + 0.3))
        assert abs(y) < 4e-16 * M, (h, y)          # round-off of an M-term sum
    # and a frequency between the zeros is not removed
    c = Comb(M)
    ys = [c.step(math.cos(2 * math.pi * 0.5 * k / M)) for k in range(4 * M)]
    assert max(abs(y) for y in ys[2 * M:]) > 0.1


@pytest.mark.parametrize("M", [20, 100, 1])
def test_comb_delay_is_half_of_m_minus_one(M):
    c = Comb(M)
    for k in range(3 * M):
        y = c.step(float(k))
    assert y == pytest.approx((3 * M - 1) - (M - 1) / 2, rel=1e-15)


def test_comb_running_sum_does_not_drift():
    rnd = random.Random(1)
    M = 20
    c = Comb(M)
    xs = []
    for k in range(200003):
        x = 1.2e-10 * (1 + 0.1 * rnd.random()) * (1e6 if k % 997 == 0 else 1.0)
        xs.append(x)
        y = c.step(x)
    exact = math.fsum(xs[-M:]) / M
    assert abs(y - exact) <= 4e-16 * M * max(xs[-M:])
    s = c.get_state()
    a = [c.step(x) for x in xs[:50]]
    c.set_state(s)
    assert [c.step(x) for x in xs[:50]] == a


@pytest.mark.parametrize("M, rho", [(20, 0.95), (100, 0.9), (4, 0.5)])
def test_notch_unit_dc_gain_and_zero_at_fe(M, rho):
    n = Notch(M, rho, x0=1.0)
    assert all(n.step(1.0) == pytest.approx(1.0, rel=1e-14) for _ in range(10))   # starts at rest
    n = Notch(M, rho)
    ys = [n.step(1.0) for _ in range(2000)]
    assert ys[-1] == pytest.approx(1.0, rel=1e-12)                                # DC gain 1
    n = Notch(M, rho)
    ys = [n.step(math.sin(2 * math.pi * k / M + 0.2)) for k in range(3000)]
    assert max(abs(y) for y in ys[-M:]) < 50 * rho ** 3000 + 1e-12               # zero at f_e (round-off)
    # b0 from an independent evaluation of |H(e^{j0})| with complex arithmetic
    b0, b1, b2, a1, a2 = notch_coefficients(M, rho)
    z = 1.0
    assert (b0 + b1 / z + b2 / z ** 2) / (1 + a1 / z + a2 / z ** 2) == pytest.approx(1.0, rel=1e-14)
    zf = complex(math.cos(2 * math.pi / M), math.sin(2 * math.pi / M))
    assert abs(b0 + b1 / zf + b2 / zf ** 2) < 1e-14


def test_comb_length_checks():
    assert comb_length(50e-6, 1000.0) == 20
    assert comb_length(50e-6, 200.0) == 100
    with pytest.raises(ParameterError, match="f_e"):
        comb_length(50e-6, 1234.0)
    with pytest.raises(ParameterError, match="Nyquist|half"):
        comb_length(50e-6, 20000.0)
    with pytest.raises(ParameterError, match="rho"):
        Notch(20, 1.0)
    with pytest.raises(ParameterError):
        Comb(0)


# ---------------------------------------------------------------------------- fractional comb

def test_fractional_comb_is_the_documented_fir():
    import numpy as np
    from deasense.core.estimator.filters import FractionalComb
    m = 20000 / 600
    n, half = int(m), 0.5 * (m - int(m))
    taps = np.r_[half, np.ones(n), half] / m
    x = np.random.default_rng(3).normal(size=700) + 5.0
    fc = FractionalComb(m, x0=0.0)
    y = np.array([fc.step(v) for v in x])
    assert np.max(np.abs(y - np.convolve(x, taps)[:700])) < 1e-13
    st = fc.get_state()
    a = [fc.step(v) for v in x[:50]]
    fc.set_state(st)
    assert [fc.step(v) for v in x[:50]] == a


def test_fractional_comb_attenuates_the_harmonics_of_600_hz_by_40_db():
    import math
    from references.filters import fractional_comb_response
    m = 20000 / 600
    att = [20 * math.log10(abs(fractional_comb_response(m, 600 * k, 50e-6))) for k in range(1, 17)]
    assert max(att) < -40.0                 # measured -89.7 dB at 600 Hz .. -40.8 dB at 9.6 kHz
    assert abs(fractional_comb_response(m, 0.0, 50e-6)) == pytest.approx(1.0, abs=1e-15)


def test_estimator_accepts_600_hz_only_with_comb_fractional():
    from deasense.core.errors import ParameterError
    from deasense.core.estimator import SelfSensingEstimatorCore
    with pytest.raises(ParameterError, match="not an integer"):
        SelfSensingEstimatorCore(f_e=600.0)
    est = SelfSensingEstimatorCore(f_e=600.0, comb_fractional=1)
    assert est.M == 33
    with pytest.raises(ParameterError, match="notch"):
        SelfSensingEstimatorCore(f_e=600.0, comb_fractional=1, post_filter=2)
    # integer M: comb_fractional changes nothing
    a, b = SelfSensingEstimatorCore(), SelfSensingEstimatorCore(comb_fractional=1)
    import math
    v = [300 + 100 * math.sin(2 * math.pi * 1000 * k * 50e-6) for k in range(300)]
    i = [1e-5 * math.cos(2 * math.pi * 1000 * k * 50e-6) for k in range(300)]
    assert a.process(v, i)["C_hat"] == b.process(v, i)["C_hat"]
    # state round trip with the fractional comb
    est.process(v[:100], i[:100])
    st = est.get_state()
    x1 = est.process(v[100:], i[100:], t0=100 * 50e-6)["C_hat"]
    est.set_state(st)
    assert est.process(v[100:], i[100:], t0=100 * 50e-6)["C_hat"] == x1
