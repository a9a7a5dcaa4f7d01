"""The charge fusion (charge_fusion = 1, deasense.core.estimator.charge) against a
continuous-time reference: a series RC with leakage (Rl C = tau_l) whose C snaps through,
integrated by scipy's solve_ivp; refusals, state, lost excitation."""
import functools
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from deasense.core.errors import ParameterError, StepError
from deasense.core.estimator import SelfSensingEstimatorCore as Core

TS = 50e-6
RS = 1.3e6
TAU_L = 2.479
W = 2 * math.pi * 1000.0
ANCHOR = dict(model=5, tau_hp=1.59e-3, post_filter=3, kf_rate=241.0, kf_lead=0.8e-3,
              kf_rest_rate=40.0)
FUSION = dict(ANCHOR, charge_fusion=1)
#: the offset measured against the comb output 0.8 ms earlier (cf_comb_lag, the best configuration)
LAGGED = dict(FUSION, cf_comb_lag=0.8e-3, cf_anchor_noise=4.5e-13)


def _C(t, t_snap=0.3, dur=30e-3):
    """C rising 50 % in a smooth 30 ms snap (peak dC/dt / C 20 /s, the plant's NBS snap-through
    reaches ~16 /s)."""
    x = np.clip((t - t_snap) / dur, 0.0, 1.0)
    return 1.2e-10 * (1.0 + 0.5 * (3 * x ** 2 - 2 * x ** 3))


def _v(t):
    return 400.0 + 1400.0 * np.minimum(t / 0.1, 1.0) + 100.0 * np.sin(W * t)


@functools.lru_cache(maxsize=None)       # the same references serve several tests (read-only)
def _rc(n=12000, seed=None, i_noise=0.2e-6, v_noise=0.3, vf=_v, Cf=_C):
    """Samples of the RC: dq/dt = (v - q/C)/Rs - q/tau_l (solve_ivp, rtol 1e-11), i = (v - q/C)/Rs."""
    t = np.arange(n) * TS
    f = lambda tt, q: [(vf(tt) - q[0] / Cf(tt)) / RS - q[0] / TAU_L]
    sol = solve_ivp(f, (0.0, t[-1]), [Cf(0.0) * vf(0.0)], t_eval=t, rtol=1e-11, atol=1e-22,
                    method="DOP853", max_step=TS / 4)
    q = sol.y[0]
    v = vf(t)
    i = (v - q / Cf(t)) / RS
    if seed is not None:
        rng = np.random.default_rng(seed)
        v = v + v_noise * rng.standard_normal(n)
        i = i + i_noise * rng.standard_normal(n)
    out = t, v, i, Cf(t)
    for a in out:
        a.setflags(write=False)
    return out


def _run(params, v, i):
    return np.array(Core(**params).process(v, i, t0=0.0, outputs=("C_hat",))["C_hat"])


def _rel(c, C, a, b):
    return np.abs(c[a:b] / C[a:b] - 1.0)


def test_the_charge_path_follows_a_snap_through_without_lag():
    """Noise-free: in the snap (0.3 s .. 0.33 s, C +50 %) the fused C stays within 0.6 % of the
    true C (measured 0.59 %, at the onset, where the anchor's error pulls the offset a little),
    under a quarter of the anchor's (the RLS chain alone: 2.89 %, the onset lag of its adaptive
    Kalman rate); with the offset measured against the comb 0.8 ms earlier (cf_comb_lag), whose
    error in motion is a delay, 0.44 %; at rest at 1.8 kV all are within 0.05 %."""
    t, v, i, C = _rc()
    ours, anchor, lagged = _run(FUSION, v, i), _run(ANCHOR, v, i), _run(LAGGED, v, i)
    snap = slice(int(0.299 / TS), int(0.34 / TS))
    e_ours = _rel(ours, C, snap.start, snap.stop).max()
    e_anchor = _rel(anchor, C, snap.start, snap.stop).max()
    e_lagged = _rel(lagged, C, snap.start, snap.stop).max()
    assert e_ours < 6.5e-3 and e_ours < e_anchor / 4, (e_ours, e_anchor)
    assert e_lagged < 5e-3 and e_lagged < 0.8 * e_ours, (e_lagged, e_ours)
    rest = (int(0.2 / TS), int(0.29 / TS))
    for c in (ours, anchor, lagged):
        assert _rel(c, C, *rest).max() < 5e-4


@pytest.mark.parametrize("fusion,seed,bounds", [
    (FUSION, 7, (0.8, 0.45, 0.6)),
    (LAGGED, 7, (0.9, 0.3, 0.6)), (LAGGED, 8, (0.9, 0.3, 0.6)), (LAGGED, 9, (0.9, 0.3, 0.6))],
    ids=["anchor-7", "comb-7", "comb-8", "comb-9"])
def test_with_noise_the_fused_estimate_is_quieter_at_kilovolts(fusion, seed, bounds):
    """With the amplifier's noise (0.3 V, 0.2 uA) at 1.8 kV the fused C's error RMS is below the
    anchor's, at rest before the snap, in the snap and after it.  Offset against the post
    filter's output (cf_comb_lag 0), seed 7: measured 0.68x, 0.34x, 0.48x.  Against the comb
    (cf_comb_lag 0.8 ms: its noise white from one period to the next, its error in motion a
    delay, so the offset filter gets fresh information each period), seeds 7-9: 0.55-0.83x,
    0.11-0.23x (cf_comb_lag 0 on the same seeds: 0.19-0.34x), 0.45-0.5x."""
    t, v, i, C = _rc(seed=seed)
    ours, anchor = _run(fusion, v, i), _run(ANCHOR, v, i)
    for (a, b), bound in zip(((0.2, 0.3), (0.3, 0.33), (0.34, 0.6)), bounds):
        a, b = int(a / TS), int(b / TS)
        e_ours = np.sqrt(np.mean((ours[a:b] / C[a:b] - 1) ** 2))
        e_anchor = np.sqrt(np.mean((anchor[a:b] / C[a:b] - 1) ** 2))
        assert e_ours < bound * e_anchor, (a, b, e_ours, e_anchor)


@pytest.mark.parametrize("factor", [0.7, 1.5])
@pytest.mark.parametrize("fusion", [FUSION, LAGGED], ids=["anchor", "comb"])
def test_a_wrong_leakage_time_constant_is_estimated(factor, fusion):
    """cf_tau_l off by -30 % / +50 %: after the snap the error stays within 0.1 % (measured
    0.03 %: over 0.6 s the offset's random walk absorbs the drift, with or without the
    leakage-rate state; over the 10-20 s validation runs that state is what keeps the
    noise-free RMS at 0.04-0.19 % instead of 0.11-0.31 %, docs/BEST.md)."""
    t, v, i, C = _rc()
    ours = _run(dict(fusion, cf_tau_l=TAU_L * factor), v, i)
    late = (int(0.36 / TS), int(0.6 / TS))
    assert _rel(ours, C, *late).max() < 1e-3


def test_low_voltage_falls_back_to_the_anchor():
    """At u << cf_u0 the output is the anchor (weight u^2 / (u^2 + cf_u0^2)): with cf_u0 huge the
    fused estimate equals the anchor up to the notch at f_e."""
    t, v, i, C = _rc(n=4000)
    ours = _run(dict(FUSION, cf_u0=1e5), v, i)
    anchor = _run(ANCHOR, v, i)
    assert np.allclose(ours[1000:], anchor[1000:], rtol=2e-4)


@pytest.mark.parametrize("bad, match", [
    (dict(model=2), "model 5"),
    (dict(v_clean_tau=5e-3), "v_clean_tau"),
    (dict(f_e=600.0, comb_fractional=1, post_filter=1, kf_rest_rate=0.0), "integer"),
    (dict(cf_u0=0.0), "cf_u0"),
    (dict(cf_tau_l=-1.0), "cf_tau_l"),
    (dict(cf_comb_lag=0.8e-3, post_filter=1, kf_rest_rate=0.0), "post_filter = 3"),
    (dict(cf_comb_lag=1e-3), "1 to 19"),
    (dict(cf_comb_lag=1e-5), "1 to 19"),
    (dict(cf_comb_lag=-1e-3), "cf_comb_lag"),
])
def test_refusals(bad, match):
    with pytest.raises(ParameterError, match=match):
        Core(**dict(FUSION, **bad))


@pytest.mark.parametrize("FUSION", [FUSION, LAGGED], ids=["anchor", "comb"])
def test_state_round_trip_and_refused_samples_change_nothing(FUSION):
    t, v, i, C = _rc(n=3000, seed=2)
    a = Core(**FUSION)
    a.process(v[:1509], i[:1509], t0=0.0)    # mid-period, after the comb snapshot
    st = a.get_state()
    b = Core(**FUSION)
    b.set_state(st)
    ra = a.process(v[1509:], i[1509:], outputs=("C_hat", "d_hat"))
    b_t = 1509 * TS
    rb = b.process(v[1509:], i[1509:], t0=b_t, outputs=("C_hat", "d_hat"))
    assert ra == rb
    c = Core(**FUSION)
    c.process(v[:100], i[:100], t0=0.0)
    before = c.get_state()
    with pytest.raises(StepError):
        c.step(100 * TS, TS, float("nan"), 1e-6)
    assert c.get_state() == before
    bad = dict(before, kernel=dict(before["kernel"], charge_fusion=dict(
        before["kernel"]["charge_fusion"], q=float("inf"))))
    with pytest.raises(ParameterError, match="malformed"):
        Core(**FUSION).set_state(bad)
    cs = dict(before["kernel"]["charge_fusion"])
    del cs["qs"]                                  # a state without the comb snapshot
    with pytest.raises(ParameterError, match="malformed"):
        Core(**FUSION).set_state(dict(before, kernel=dict(before["kernel"], charge_fusion=cs)))


@pytest.mark.parametrize("FUSION", [FUSION, LAGGED], ids=["anchor", "comb"])
def test_lost_excitation_keeps_the_charge_path_running(FUSION):
    """The injection faded out for 50 ms at 1.8 kV (the excitation monitor holds the anchor):
    the fused estimate stays within 0.1 % of C, and after the injection returns too."""
    def env(t):
        x = np.clip((np.abs(t - 0.225) - 0.025) / 2e-3, 0.0, 1.0)   # 0 in 0.2 .. 0.25 s
        return x * x * (3 - 2 * x)
    vf = lambda t: 400.0 + 1400.0 * np.minimum(t / 0.1, 1.0) + 100.0 * env(t) * np.sin(W * t)
    Cf = lambda t: np.full(np.shape(t), 1.5e-10) if np.ndim(t) else 1.5e-10
    t, v, i, C = _rc(n=8000, vf=vf, Cf=Cf)
    r = Core(**FUSION).process(v, i, t0=0.0, outputs=("C_hat", "excited"))
    c, ex = np.array(r["C_hat"]), np.array(r["excited"])
    assert ex[int(0.22 / TS)] == 0.0 and ex[-1] == 1.0
    assert _rel(c, C, int(0.15 / TS), t.size).max() < 1e-3
