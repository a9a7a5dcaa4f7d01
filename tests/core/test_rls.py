"""RLS (12)-(13): against batch least squares, wind-up behaviour, robust form."""
import math

import numpy as np
import pytest

from deasense.core.errors import ParameterError
from deasense.core.estimator.rls import FORM_BOUNDED, FORM_PLAIN
from references.rls import RLS


def _data(n, N, seed):
    rng = np.random.default_rng(seed)
    phi = rng.normal(size=(N, n)) * np.array([10.0, 3.0, 30.0][:n])
    theta = np.array([1.6, -1.2, 0.4][:n])
    y = phi @ theta + rng.normal(scale=0.5, size=N)
    return phi, y


@pytest.mark.parametrize("form", [FORM_PLAIN, FORM_BOUNDED])
@pytest.mark.parametrize("n", [1, 2, 3])
def test_mu_one_large_p0_equals_batch_least_squares(n, form):
    phi, y = _data(n, 400, seed=n)
    p0 = 1e6
    r = RLS(n, mu=1.0, theta0=[0.0] * n, p0=p0, form=form, p_max=p0)
    for k in range(len(y)):
        r.update(y[k], *phi[k])
    # exact identity: RLS with mu = 1 is the ridge solution (Phi'Phi + I/p0)^-1 Phi'y
    ridge = np.linalg.solve(phi.T @ phi + np.eye(n) / p0, phi.T @ y)
    np.testing.assert_allclose(r.theta, ridge, rtol=2e-10)   # measured <= 9e-11 (n = 3)
    # and with p0 large the ridge is negligible: batch least squares (lstsq), to ~1/(p0 |phi|^2)
    ref, *_ = np.linalg.lstsq(phi, y, rcond=None)
    np.testing.assert_allclose(r.theta, ref, rtol=2e-9)
    # P is the inverse information matrix (entrywise, relative to its largest entry)
    Pref = np.linalg.inv(phi.T @ phi + np.eye(n) / p0)
    np.testing.assert_allclose(np.array(r.P), Pref, rtol=0, atol=2e-9 * np.abs(Pref).max())   # measured 8e-10


def test_forgetting_weights_like_weighted_least_squares():
    n, N, mu = 2, 60, 0.7
    phi, y = _data(n, N, seed=7)
    r = RLS(n, mu=mu, p0=1e12, p_max=1e12)
    for k in range(N):
        r.update(y[k], *phi[k])
    w = np.sqrt(mu ** np.arange(N - 1, -1, -1))
    ref, *_ = np.linalg.lstsq(phi * w[:, None], y * w, rcond=None)
    np.testing.assert_allclose(r.theta, ref, rtol=1e-8)


def test_exact_data_converges_to_true_theta():
    theta = (1.6, -1.2)
    r = RLS(2, mu=0.7)
    for k in range(50):
        p1, p2 = 10 * math.cos(0.3 * k), 10 * math.cos(0.3 * (k - 1))
        r.update(theta[0] * p1 + theta[1] * p2, p1, p2)
    assert r.theta == pytest.approx(theta, rel=1e-9)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_plain_winds_up_robust_stays_bounded_without_excitation(n):
    mu, p0 = 0.7, 1e4
    plain = RLS(n, mu=mu, p0=p0, form=FORM_PLAIN)
    robust = RLS(n, mu=mu, p0=p0, form=FORM_BOUNDED, p_max=p0)
    zeros = [0.0] * n
    tr_prev = plain.trace()
    for k in range(1000):
        plain.update(0.0, *zeros)
        robust.update(0.0, *zeros)
        tr = plain.trace()
        assert tr == pytest.approx(tr_prev / mu, rel=1e-14)     # grows by exactly 1/mu
        tr_prev = tr
    assert plain.trace() > p0 * n * 1e150
    for k in range(9000):                                     # 10^4 samples in all
        plain.update(0.0, *zeros)
        robust.update(0.0, *zeros)
        assert robust.trace() <= n * p0 * (1 + 1e-15)
    # the plain form overflowed (several times): every overflow was discarded and counted
    assert plain.n_reset >= 4
    assert all(math.isfinite(x) for row in plain.P for x in row)
    assert robust.n_reset == 0
    # excitation comes back: the robust form converges to the truth at once
    theta = (1.6, -1.2, 4e-5)[:n]
    for k in range(30):
        phi = [10 * math.cos((0.3 + 0.2 * j) * k + j) for j in range(n)]
        robust.update(sum(a * b for a, b in zip(theta, phi)), *phi)
    assert robust.theta == pytest.approx(theta, rel=1e-6, abs=1e-9)


def test_bounded_equals_plain_under_persistent_excitation():
    phi, y = _data(3, 2000, seed=3)
    a = RLS(3, mu=0.7, form=FORM_PLAIN)
    b = RLS(3, mu=0.7, form=FORM_BOUNDED)
    for k in range(50, len(y)):        # after the start (P0 = p_max) the bound is inactive
        a.update(y[k], *phi[k])
        b.update(y[k], *phi[k])
    assert a.theta == b.theta and a.P == b.P


def test_state_roundtrip():
    phi, y = _data(2, 100, seed=5)
    r = RLS(2)
    for k in range(50):
        r.update(y[k], *phi[k])
    s = r.get_state()
    out1 = [r.update(y[k], *phi[k]) for k in range(50, 100)]
    r.set_state(s)
    out2 = [r.update(y[k], *phi[k]) for k in range(50, 100)]
    assert out1 == out2


@pytest.mark.parametrize("kw, name", [({"n": 4}, "n"), ({"mu": 0.0}, "mu"), ({"mu": 1.1}, "mu"),
                                      ({"p0": -1.0}, "p0"), ({"form": 7}, "rls_form")])
def test_bad_arguments(kw, name):
    args = {"n": 2, **kw}
    with pytest.raises(ParameterError, match=name):
        RLS(**args)
