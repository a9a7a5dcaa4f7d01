"""The estimator's inlined kernels against a composition of the readable references.

The kernels (core/estimator/full_model.py, rc_series.py, capacitor.py) inline the
prefilter F(z) (24)-(26), the RLS (12)-(13), the extraction (14) and the comb (29) / notch
(28) in the operation order of the reference classes of tests/references, so the
composition of those classes gives the same numbers bit for bit.  The excitation monitor
is switched off (the references do not hold); the references themselves are checked
against batch least squares (test_rls.py) and scipy (test_filters_scipy.py).
"""
from __future__ import annotations

import pytest

from deasense.core.estimator import SelfSensingEstimatorCore as Core
from deasense.core.estimator.models import R_SCALE, extract, theta_of
from rc_reference import rc_samples
from references.filters import Comb, LowPass, Notch
from references.rls import RLS

TS = 50e-6
NO_MONITOR = {"excite_snr": 0.0, "clip_run": 0, "excite_drop": 0.0}


def _composed(model, v, i, *, mu=0.7, tau_f=250e-6, post=1, form=1, f_e=1000.0, rho=0.95,
              C_init=1e-10, Rs_init=1e6, Rl_init=1e10, p0=1e4):
    """C_raw, C_hat, Rs_hat, Rl_hat per sample from LowPass -> RLS -> extract -> Comb/Notch."""
    M = round(1.0 / (TS * f_e))
    theta0 = theta_of(model, C_init, Rs_init, Rl_init, TS, f_e)
    rls = RLS(len(theta0), mu=mu, theta0=theta0, p0=p0, form=form, p_max=p0)
    fv = LowPass(tau_f, TS, x0=v[0])
    fi = LowPass(tau_f, TS, x0=i[0] * R_SCALE)
    post_filter = {1: Comb(M, x0=C_init), 2: Notch(M, rho, x0=C_init)}.get(post)
    C = C_init
    out = {"C_raw": [C_init], "C_hat": [C_init], "Rs_hat": [], "Rl_hat": []}
    for k in range(1, len(v)):
        v_prev, i_prev = fv.y, fi.y
        fvk, fik = fv.step(v[k]), fi.step(i[k] * R_SCALE)
        phi = {1: (v_prev, fik, i_prev), 2: (fik, i_prev), 5: (fik, i_prev),
               3: (i_prev,), 4: (fik,)}[model]
        rls.update(fvk - v_prev, *phi)
        C, Rs, Rl = extract(model, rls.theta, TS, f_e, C)
        out["C_raw"].append(C)
        out["C_hat"].append(post_filter.step(C) if post_filter else C)
        out["Rs_hat"].append(Rs)
        out["Rl_hat"].append(Rl)
    return out


@pytest.mark.parametrize("model, post, form, tau_f", [
    (1, 1, 1, 250e-6), (1, 2, 0, 250e-6), (2, 1, 1, 250e-6), (2, 2, 0, 0.0), (3, 1, 1, 250e-6),
    (3, 0, 0, 250e-6), (4, 2, 1, 250e-6), (5, 1, 1, 1e-3), (5, 0, 0, 0.0)])
def test_kernel_equals_composed_references_bit_for_bit(model, post, form, tau_f):
    _, v, i, _ = rc_samples(f_e=1000.0, n=3000, dC=0.125)
    v, i = [float(x) for x in v], [float(x) for x in i]
    core = Core(model=model, post_filter=post, rls_form=form, tau_f=tau_f, **NO_MONITOR)
    got = core.process(v, i, t0=0.0)
    ref = _composed(model, v, i, post=post, form=form, tau_f=tau_f)
    assert got["C_raw"] == ref["C_raw"]
    assert got["C_hat"] == ref["C_hat"]
    if model in (1, 2, 5):
        assert got["Rs_hat"][1:] == ref["Rs_hat"]
    if model == 1:
        assert got["Rl_hat"][1:] == ref["Rl_hat"]
