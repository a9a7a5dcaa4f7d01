"""The filters of Sec. III.C against scipy.signal: responses (lfilter) and group delays.

Independent references: scipy's direct-form filtering of the same transfer functions and
its group_delay, not our own recursion.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

signal = pytest.importorskip("scipy.signal")

from deasense.core.estimator.filters import notch_coefficients  # noqa: E402
from references.filters import Comb, LowPass, Notch  # noqa: E402

TS = 50e-6
RNG = np.random.default_rng(5)
X = RNG.normal(size=4000).cumsum() * 1e-3 + RNG.normal(size=4000)


def _run(f, x):
    return np.array([f.step(float(v)) for v in x])


def test_prefilter_equals_lfilter_and_its_group_delay_is_0p226_ms():
    tau = 250e-6
    lp = LowPass(tau, TS, x0=0.0)
    a = math.exp(-TS / tau)
    ref = signal.lfilter([1 - a], [1, -a], X)
    np.testing.assert_allclose(_run(lp, X), ref, rtol=0, atol=1e-12)
    # group delay of (1 - a) / (1 - a z^-1): a / (1 - a) samples at DC
    w, gd = signal.group_delay(([1 - a], [1, -a]), w=[0.0, 2 * math.pi * 1000.0 * TS])
    assert gd[0] * TS == pytest.approx(a / (1 - a) * TS, rel=1e-9)
    assert gd[0] * TS == pytest.approx(0.2258e-3, abs=0.05e-6)   # not tau_f = 0.25 ms
    # at the 1 kHz sensing line: (a cos w - a^2) / (1 - 2 a cos w + a^2) samples, 0.048 ms
    c = math.cos(2 * math.pi * 1000.0 * TS)
    assert gd[1] == pytest.approx((a * c - a * a) / (1 - 2 * a * c + a * a), rel=1e-9)
    assert gd[1] * TS == pytest.approx(0.0479e-3, abs=0.05e-6)


def test_comb_equals_moving_average_and_delays_by_m_minus_1_over_2():
    M = 20
    comb = Comb(M, x0=0.0)
    ref = signal.lfilter(np.ones(M) / M, [1.0], X)
    np.testing.assert_allclose(_run(comb, X), ref, rtol=0, atol=1e-12)
    w, gd = signal.group_delay((np.ones(M) / M, [1.0]), w=[0.0, 0.3, 1.0])
    np.testing.assert_allclose(gd, (M - 1) / 2, atol=1e-9)  # linear phase: 9.5 samples = 0.475 ms
    # zeros at every harmonic of f_e = f_s / M
    _, h = signal.freqz(np.ones(M) / M, [1.0], worN=2 * np.pi * np.arange(1, M // 2 + 1) / M)
    assert np.max(np.abs(h)) < 1e-14


@pytest.mark.parametrize("rho", [0.0, 0.9, 0.95, 0.99])
def test_notch_equals_lfilter_with_unit_dc_gain_and_a_zero_at_f_e(rho):
    M = 20
    b0, b1, b2, a1, a2 = notch_coefficients(M, rho)
    ref = signal.lfilter([b0, b1, b2], [1.0, a1, a2], X)
    np.testing.assert_allclose(_run(Notch(M, rho, x0=0.0), X), ref, rtol=0, atol=1e-9)
    _, h = signal.freqz([b0, b1, b2], [1.0, a1, a2], worN=[0.0, 2 * np.pi / M])
    assert abs(h[0]) == pytest.approx(1.0, abs=1e-12)
    assert abs(h[1]) < 1e-12
