"""The viscoelastic-aware map (visco_tau, visco_k; deasense.core.estimator.viscoelastic_map):
d_hat from the static capacitance of a C that relaxes with the film.  Checked against a
continuous-time forward model (an exact first-order relaxation of a smooth snap-through),
inside the estimator, for the excitation hold, its state and its refusals."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from deasense.core.errors import ParameterError
from deasense.core.estimator import SelfSensingEstimatorCore as Core
from deasense.core.estimator.calibration import polynomial
from deasense.core.estimator.viscoelastic_map import viscoelastic_map, warm_samples

TS = 50e-6
K, TAU = -0.04, 0.05
MAP = dict(c_ref=1.2e-10, calib_a0=3.3e-3, calib_a1=5.6e-3, calib_a2=-4.3e-3, calib_a3=3.0e-3,
           calib_map=0)
P = dict(MAP, visco_k=K, visco_tau=TAU, T_s=TS, C_init=1e-10, drift_track=0)


def _static(t):
    """C_s: 102 pF at rest, a 30 ms smooth snap to 180 pF at 0.3 s, back at 1.2 s."""
    up = np.clip((t - 0.3) / 0.03, 0.0, 1.0)
    down = np.clip((t - 1.2) / 0.03, 0.0, 1.0)
    s = lambda x: 3 * x ** 2 - 2 * x ** 3      # noqa: E731
    return 1.02e-10 + 0.78e-10 * (s(up) - s(down))


def _measured(t, cs, k=K, tau=TAU):
    """C = C_s + k (C_s - LP(C_s)), tau LP' = C_s - LP, the low-pass integrated exactly for C_s
    linear between samples (at rest before the first sample)."""
    a = math.exp(-TS / tau)
    r = tau / TS * (1.0 - a)
    lp = np.empty_like(cs)
    lp[0] = cs[0]
    for j in range(1, cs.size):
        lp[j] = a * lp[j - 1] + (1.0 - r) * cs[j] + (r - a) * cs[j - 1]
    return cs + k * (cs - lp)


def _wrapped(seq, params=P, excited=None):
    """The map around a stand-in kernel that sets C_hat from ``seq``; returns (d_hat, core)."""
    core = SimpleNamespace(C_hat=params["C_init"], d_hat=0.0, excited=1.0)
    it = iter(seq)
    ex = iter(excited) if excited is not None else None

    def kstep(t, h, v, i):          # like a kernel: while held, C_hat and d_hat stand
        c = next(it)
        core.excited = next(ex) if ex is not None else 1.0
        if core.excited:
            core.C_hat = c
            core.d_hat = polynomial(c, *(params[k] for k in (
                "c_ref", "calib_a0", "calib_a1", "calib_a2", "calib_a3")))
    step, get, put = viscoelastic_map(core, params, (kstep, lambda: {}, lambda st: None))
    out = []
    for j in range(len(seq)):
        step(j * TS, TS, 0.0, 0.0)
        out.append(core.d_hat)
    return np.array(out), (step, get, put, core)


def test_the_map_reads_the_static_capacitance_of_a_relaxing_c():
    t = np.arange(40000) * TS
    cs = _static(t)
    c = _measured(t, cs)
    d_static = polynomial(cs, *(MAP[k] for k in ("c_ref", "calib_a0", "calib_a1", "calib_a2",
                                                 "calib_a3")))
    d_plain = polynomial(c, *(MAP[k] for k in ("c_ref", "calib_a0", "calib_a1", "calib_a2",
                                               "calib_a3")))
    d_hat, _ = _wrapped(list(c))
    after = t > 0.05
    stroke = np.ptp(d_static)
    plain = np.max(np.abs(d_plain - d_static)[after]) / stroke
    ours = np.max(np.abs(d_hat - d_static)[after]) / stroke
    assert plain > 0.02                # the relaxation read as stroke: 4.5 % in the snaps
    assert ours < 1e-3 * plain         # the explicit inverse's residue, 1.8e-5 of the stroke
    assert np.all(d_hat[:warm_samples(TS)] == d_plain[:warm_samples(TS)])


def test_held_estimates_hold_d_hat_and_the_low_pass():
    t = np.arange(3000) * TS
    c = list(_measured(t, _static(t + 0.28)))
    ex = [1.0] * 1500 + [0.0] * 500 + [1.0] * 1000
    d_hat, (_, get, _, _) = _wrapped(c, excited=ex)
    assert np.all(d_hat[1500:2000] == d_hat[1499])
    # after the hold the recursion continues from where it stood
    ref, _ = _wrapped(c[:1500] + c[2000:])
    assert np.array_equal(d_hat[2000:], ref[1500:])


def test_inside_the_estimator_only_d_hat_changes():
    rng = np.random.default_rng(5)
    n = 3000
    k = np.arange(n)
    v = 600.0 + 100.0 * np.sin(2 * np.pi * 1000.0 * TS * k)
    i = 1e-5 * np.cos(2 * np.pi * 1000.0 * TS * k) + 1e-8 * rng.standard_normal(n)
    base = Core(**MAP).process(v, i, t0=0.0)
    ours = Core(**MAP, visco_k=K, visco_tau=TAU).process(v, i, t0=0.0)
    for name in ("C_hat", "C_raw", "Rs_hat", "residual"):
        assert ours[name] == base[name]
    assert ours["d_hat"] != base["d_hat"]


def test_state_round_trip_and_refusals():
    n = 2000
    k = np.arange(n)
    v = 600.0 + 100.0 * np.sin(2 * np.pi * 1000.0 * TS * k)
    i = 1e-5 * np.cos(2 * np.pi * 1000.0 * TS * k) * (1.0 + 0.3 * (k > 900))
    p = dict(MAP, visco_k=K, visco_tau=TAU)
    whole = Core(**p).process(v, i, t0=0.0, outputs=("d_hat",))["d_hat"]
    a = Core(**p)
    a.process(v[:1100], i[:1100], t0=0.0, outputs=())
    b = Core(**p)
    b.set_state(a.get_state())
    assert b.process(v[1100:], i[1100:], outputs=("d_hat",))["d_hat"] == whole[1100:]
    st = a.get_state()
    st["kernel"]["viscoelastic_map"] = [1e-10, 10 ** 6]
    with pytest.raises(ParameterError, match="viscoelastic_map"):
        a.set_state(st)
    with pytest.raises(ParameterError, match="visco_tau"):
        Core(visco_tau=1e-6)
    assert "viscoelastic_map" not in Core().get_state()["kernel"]
