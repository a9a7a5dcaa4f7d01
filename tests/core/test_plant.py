"""Physics of DEAPlantCore against independent references (see tests/plant_reference.py).

Bounds are the measured errors with a margin of 3-10x, not the loose figures of the issue,
so that a regression of the integrator shows.  Measured on the defaults:
RMS current error vs solve_ivp 2.5e-7 (300 V + 100 V 1 kHz), 2.0e-4 (1200 V + 800 V 20 Hz +
100 V 1 kHz, lightly damped); impedance vs the FOH-sampled analytic response 1e-14; energy
balance 1.4e-5 (fixed stroke) to 1.1e-4 (large motion).
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

sys.path.insert(0, os.path.dirname(__file__))
import plant_reference as ref  # noqa: E402

from deasense.core.plant import electrodes, membrane, springs  # noqa: E402
from deasense.core.errors import BreakdownError, ParameterError, StepError  # noqa: E402
from deasense.core.plant.plant import (DEAPlantCore, INPUTS, OUTPUTS, PARAMETERS, quasi_static_sweep,  # noqa: E402
                            static_stroke)

H = 50e-6
SRC = os.path.join(os.path.dirname(__file__), "..", "src")


def run(core, u, h=H, d_in=0.0, t0=0.0, names=("i", "d", "C", "Rs", "Rl", "v_dea")):
    """Step core through the voltage samples u; returns {name: array of outputs at t_k + h}."""
    out = {n: np.empty(len(u)) for n in names}
    t = t0
    for j, uj in enumerate(u):
        core.step(t, h, float(uj), d_in if np.isscalar(d_in) else float(d_in[j]))
        t = t0 + (j + 1) * h
        for n in names:
            out[n][j] = getattr(core, n)
    return out


# ---------------------------------------------------------------------------- declarations

def test_declarations_follow_the_interface():
    names = {p.name for p in PARAMETERS}
    assert "drive" in names and "stage_stroke" in names and "stage_freq" in names
    assert [s.name for s in INPUTS] == ["v", "d_in", "dv", "F_ext"]
    outs = [s.name for s in OUTPUTS]
    for n in ("v_dea", "i", "d", "C", "Rs", "Rl"):
        assert n in outs
    for p in PARAMETERS:
        assert p.description and p.default is not None
        assert p.check(p.default) == p.default
        if not p.integer:
            assert p.minimum is not None and p.maximum is not None, p.name
    core = DEAPlantCore()
    core.initialize()
    for s in OUTPUTS:
        assert math.isfinite(getattr(core, s.name)), s.name


# ---------------------------------------------------------------------------- electrical

def foh_admittance(freq, c, rs, rl, h=H, n_alias=4000):
    """Phasor i/u of the sampled current for sampled input u through the delayed FOH.

    The terminal voltage is sum_k u_k tri((t - (k+1) h) / h), whose spectrum is
    U(e^{jwh}) h sinc^2(w h / 2 pi) e^{-jwh}; sampling the current folds the spectrum, so
    i_m = u_m * sum_n Y(j w_n) sinc^2(w_n h / 2 pi) e^{-j w_n h}, w_n = w + 2 pi n / h,
    with Y = 1 / (Rs + (Rl || C)) the analytic admittance.
    """
    n = np.arange(-n_alias, n_alias + 1)
    wn = 2 * np.pi * freq + 2 * np.pi * n / h
    z = rs + rl / (1 + 1j * wn * rl * c)
    total = np.sum(np.sinc(wn * h / (2 * np.pi)) ** 2 * np.exp(-1j * wn * h) / z)
    # tail |n| > n_alias: Y -> 1/Rs, sinc^2 -> sin^2(pi f h) / (pi (n + f h))^2
    fh = freq * h
    tail = (np.sin(np.pi * fh) / np.pi) ** 2 * (1 / (n_alias + 0.5 + fh) + 1 / (n_alias + 0.5 - fh))
    return total + tail * np.exp(-2j * np.pi * fh) / rs


def _sine_response(freq, h, d_fix=4e-3, periods=20):
    """Steady response at fixed stroke to 300 V + 100 V sin; returns (i/u phasor, core, out, u)."""
    core = DEAPlantCore(drive=2)
    core.initialize(0.0, v=300.0, d_in=d_fix)
    n_settle = int(round(0.02 / h))                               # 20 ms >> Rs C: start forgotten
    n_meas = int(round(periods / freq / h))                       # whole periods
    k = np.arange(n_settle + n_meas)
    u = 300.0 + 100.0 * np.sin(2 * np.pi * freq * k * h)
    out = run(core, u, h=h, d_in=d_fix)
    assert np.ptp(out["C"]) == 0.0 and np.ptp(out["Rs"]) == 0.0   # d really fixed
    tm = (k[n_settle:] + 1) * h                                    # output k is at t_k + h
    i_ph = 2 * np.mean(out["i"][n_settle:] * np.exp(-2j * np.pi * freq * tm))
    u_ph = 2 * np.mean(u[n_settle:] * np.exp(-2j * np.pi * freq * k[n_settle:] * h))
    return i_ph / u_ph, core, out, u


@pytest.mark.parametrize("freq", [200.0, 1000.0])
def test_impedance_at_fixed_stroke_sampled_at_50us(freq):
    """At the 50 us step the sampled current folds the FOH harmonics (19, 21 kHz, ...) onto
    f_e, which moves |i/u| by 0.8 % at 1 kHz from the bare impedance: compare with the exact
    sampled response of Rs + (Rl || C) to the held input instead."""
    measured, core, out, u = _sine_response(freq, H)
    exact = foh_admittance(freq, core.C, core.Rs, core.Rl)
    assert abs(measured / exact - 1) < 1e-9                        # measured 1e-14
    assert np.array_equal(out["v_dea"], u)                         # v_dea(t+h) = v received at t


@pytest.mark.parametrize("freq", [200.0, 1000.0])
def test_impedance_at_fixed_stroke_matches_analytic(freq):
    """With a fine step (5 us) the held voltage is nearly the sine itself: the current phasor
    matches the analytic admittance 1 / (Rs + (Rl || C)) of the plant's own C, Rs, Rl outputs,
    delayed by the one-step latency of the hold, within 0.5 % in amplitude and phase."""
    h = 5e-6
    measured, core, out, u = _sine_response(freq, h, periods=4)
    w = 2 * np.pi * freq
    ideal = np.exp(-1j * w * h) / (core.Rs + core.Rl / (1 + 1j * w * core.Rl * core.C))
    assert abs(abs(measured) / abs(ideal) - 1) < 5e-3              # measured 4e-9
    assert abs(np.angle(measured / ideal)) < 5e-3                  # measured 7e-5 rad (1 kHz)


def test_dc_current_is_v_over_rs_plus_rl():
    core = DEAPlantCore(drive=2)
    core.initialize(0.0, v=0.0, d_in=3e-3)
    out = run(core, np.full(400, 800.0), d_in=3e-3)               # 20 ms >> Rs C
    expected = 800.0 / (core.Rs + core.Rl)
    assert abs(out["i"][-1] / expected - 1) < 1e-8
    assert core.Rl * core.C == pytest.approx(core.params["rho_l"] * membrane.EPS0 * 2.8, rel=1e-12)


def test_energy_balance_fixed_and_moving():
    # fixed stroke: nothing converted
    core = DEAPlantCore(drive=2)
    core.initialize(0.0, v=0.0, d_in=4e-3)
    k = np.arange(4000)
    run(core, 300 + 100 * np.sin(2 * np.pi * 1000 * k * H), d_in=4e-3)
    assert core.energy_converted == 0.0
    bal = core.energy_stored + core.energy_dissipated
    assert abs(core.energy_in / bal - 1) < 1e-4                    # measured 1.4e-5
    # free membrane driven hard (large motion): in = stored + dissipated + converted
    core = DEAPlantCore()
    core.initialize()
    st0 = core.energy_stored
    u = 1200 + 800 * np.sin(2 * np.pi * 20 * k * H) + 100 * np.sin(2 * np.pi * 1000 * k * H)
    run(core, u)
    assert core.energy_converted != 0.0
    bal = core.energy_stored - st0 + core.energy_dissipated + core.energy_converted
    assert abs(core.energy_in / bal - 1) < 4e-4                    # measured 1.1e-4


# ---------------------------------------------------------------------------- integration

def _ref_run(u, **params):
    core = DEAPlantCore(**params)
    core.initialize()
    st0 = (core._q, core._d, core._vel, core._ev)
    out = run(core, u, names=("i", "d", "energy_in", "energy_dissipated", "energy_converted"))
    r, energies = ref.simulate(core.params, u, H, st0, 0.0)
    return core, out, r, energies


def test_accuracy_against_solve_ivp_sensing_bias():
    k = np.arange(2000)                                            # 0.1 s
    u = 300 + 100 * np.sin(2 * np.pi * 1000 * k * H)               # from the 0 V equilibrium
    core, out, r, en = _ref_run(u)
    assert np.ptp(r[:, 1]) > 5e-6                                  # the membrane moves (9.0 um)
    rms = np.sqrt(np.mean((out["i"] - r[:, 0]) ** 2) / np.mean(r[:, 0] ** 2))
    assert rms < 1e-6                                              # measured 2.5e-7 (required: 1e-3)
    assert np.max(np.abs(out["d"] - r[:, 1])) < 5e-10              # measured 4.5e-11
    assert abs(out["energy_in"][-1] / en[0] - 1) < 2e-4            # measured 5.1e-5
    assert abs(out["energy_dissipated"][-1] / (en[1] + en[2]) - 1) < 5e-4   # measured 1.2e-4


def test_accuracy_against_solve_ivp_large_motion():
    k = np.arange(2000)
    u = 1200 + 800 * np.sin(2 * np.pi * 20 * k * H) + 100 * np.sin(2 * np.pi * 1000 * k * H)
    core, out, r, en = _ref_run(u, damping=0.08)     # lightly damped: 1.9 mm of motion at 20 Hz
    assert np.ptp(r[:, 1]) > 1.5e-3                                # measured 1.95 mm
    rms = np.sqrt(np.mean((out["i"] - r[:, 0]) ** 2) / np.mean(r[:, 0] ** 2))
    assert rms < 1e-3                                              # measured 3.3e-4
    assert np.max(np.abs(out["d"] - r[:, 1])) < 3e-7               # measured 1.0e-7 (5e-5 of it)
    assert abs(out["energy_converted"][-1] / en[3] - 1) < 3e-4     # measured 9.4e-5
    assert abs(out["energy_dissipated"][-1] / (en[1] + en[2]) - 1) < 6e-4   # measured 1.9e-4
    assert abs(out["energy_in"][-1] / en[0] - 1) < 1.5e-4          # measured 3.1e-5


def test_hold_1_cubic_hermite_against_solve_ivp():
    """hold = 1: the voltage between points is the cubic Hermite of (v, dv); the exact solution
    for frozen coefficients matches solve_ivp on the same Hermite input."""
    k = np.arange(1, 2001)
    w = 2 * np.pi * 1000
    u = 300 + 100 * np.sin(w * k * H)
    du = 100 * w * np.cos(w * k * H)
    core = DEAPlantCore(hold=1)
    core.initialize(0.0, v=300.0)           # at rest under the bias: no start-up step
    st0 = (core._q, core._d, core._vel, core._ev)
    out = {"i": np.empty(len(u)), "energy_in": np.empty(len(u))}
    for j in range(len(u)):
        core.step(j * H, H, float(u[j]), 0.0, float(du[j]))
        out["i"][j], out["energy_in"][j] = core.i, core.energy_in
    r, en = ref.simulate(core.params, u, H, st0, 300.0, du=du, dv_start=0.0)
    rms = np.sqrt(np.mean((out["i"] - r[:, 0]) ** 2) / np.mean(r[:, 0] ** 2))
    assert rms < 1e-6                                              # measured 2.5e-7
    assert abs(out["energy_in"][-1] / en[0] - 1) < 2e-4
    # and the Hermite is what makes the current continuous-data: against a first-order hold of
    # the same samples the current differs by the interpolation error (~1 % at 20 samples/period)
    core0 = DEAPlantCore(hold=0)
    core0.initialize(0.0, v=300.0)
    i0 = run(core0, u, names=("i",))["i"]
    assert np.sqrt(np.mean((i0 - out["i"]) ** 2) / np.mean(out["i"] ** 2)) > 3e-3


def test_non_idealities_default_off_and_act_as_documented():
    base = DEAPlantCore(drive=2)
    base.initialize(0.0, v=300.0, d_in=3e-3)
    for name in ("c_voltage", "c_visco", "eps_shift", "eps_drift", "drift_c0", "drift_cs",
                 "session_start"):
        assert base.params[name] == 0.0
    # thinning: C x (1 + c_voltage v_C^2) at a fixed stroke
    th = DEAPlantCore(drive=2, c_voltage=2e-9)
    th.initialize(0.0, v=2000.0, d_in=3e-3)
    run(th, np.full(400, 2000.0), d_in=3e-3, names=("C",))
    c_d = membrane.capacitance(3e-3, th.constants["c0"], th.constants["w"])
    assert th.C / c_d - 1 == pytest.approx(2e-9 * th.v_C ** 2, rel=1e-3)
    # permittivity shift and drift
    ep = DEAPlantCore(drive=2, eps_shift=-0.003, eps_drift=1e-3)
    ep.initialize(0.0, v=300.0, d_in=3e-3)
    run(ep, np.full(2000, 300.0), d_in=3e-3, names=("C",))
    assert ep.C / c_d == pytest.approx(1 - 0.003 + 1e-3 * 0.1, rel=1e-9)
    # viscoelastic-state C: loading (stretching faster than e_v relaxes) raises C above C(d)
    vc = DEAPlantCore(drive=1, stage_freq=2.0, c_visco=0.5)
    vc.initialize(0.0, v=300.0)
    out = run(vc, np.full(20000, 300.0), names=("C", "d"))
    ideal = np.array([membrane.capacitance(d, vc.constants["c0"], vc.constants["w"]) for d in out["d"]])
    rising = (np.gradient(out["d"]) > 0)[10000:]
    dev = (out["C"] / ideal - 1)[10000:]
    assert np.mean(dev[rising]) > 1e-3 and np.mean(dev[~rising]) < -1e-3


def test_session_drift_changes_the_c_stroke_map_as_documented():
    """C = C0 (s (1 + drift_c0 g) + drift_cs g (s - 1)), g = 1 - exp(-t_s / drift_tau) on the
    session clock: nothing at the start of the session, the full drift long after it."""
    a, b, tau = -0.0165, 0.0463, 300.0
    for start, d in ((0.0, 3e-3), (300.0, 3e-3), (1e5, 2.4e-3), (1e5, 5.5e-3)):
        core = DEAPlantCore(drive=2, drift_c0=a, drift_cs=b, drift_tau=tau, session_start=start)
        core.initialize(0.0, v=300.0, d_in=d)
        run(core, np.full(2000, 300.0), d_in=d, names=("C",))
        e = d * d / core.constants["w"] ** 2
        g = 1.0 - math.exp(-(start + 0.1) / tau)
        expected = core.constants["c0"] * ((1.0 + e) * (1.0 + a * g) + b * g * e)
        assert core.C == pytest.approx(expected, rel=1e-12)
    # the session clock alone (no drift) changes nothing, bit for bit
    ref = DEAPlantCore(drive=1)
    ref.initialize(0.0, v=300.0)
    late = DEAPlantCore(drive=1, session_start=900.0)
    late.initialize(0.0, v=300.0)
    u = 300.0 + 100.0 * np.sin(2 * np.pi * 1000.0 * np.arange(400) * 50e-6)
    assert np.array_equal(run(ref, u, names=("i", "C"))["i"], run(late, u, names=("i", "C"))["i"])


def test_stroke_converges_with_the_step():
    def stroke(h):
        n = int(round(0.3 / h))
        t = np.arange(n) * h
        u = 1200 + 800 * np.sin(2 * np.pi * 5 * t) + 100 * np.sin(2 * np.pi * 1000 * t)
        core = DEAPlantCore()
        core.initialize(0.0, v=1200.0)          # start at rest: no start-up impulse to differ
        return run(core, u, h=h, names=("d",))["d"]
    d50, d25 = stroke(50e-6), stroke(25e-6)
    # The hold delays the voltage by one step, i.e. 25 us more at h = 50 us: d50 at t matches
    # d25 at t - 25 us (a same-time comparison shows that latency: 8e-4 of the stroke).  What
    # remains is mostly the hold's sinc^2 on the 1 kHz sine, which shifts the mean of v^2
    # (3e-6 without the sine).
    diff = d50 - d25[0::2]
    assert np.max(np.abs(diff)) / np.ptp(d25) < 1e-4               # measured 2.8e-5


# ---------------------------------------------------------------------------- statics

def _scipy_root(p, v, lo, hi):
    k = ref.constants(p)
    return brentq(lambda d: ref.static_net(p, k, d, v), lo, hi, xtol=1e-15)


def test_initial_equilibrium_is_static_and_stays_at_rest():
    core = DEAPlantCore()
    core.initialize()
    d0 = core.d
    assert d0 == pytest.approx(_scipy_root(core.params, 0.0, 0.0, 3.5e-3), abs=1e-12)
    assert 2.25e-3 < d0 < 2.38e-3                                    # measured 2.314 mm
    out = run(core, np.zeros(2000), names=("d", "i"))
    assert np.max(np.abs(out["d"] - d0)) < 1e-12
    assert np.max(np.abs(out["i"])) < 1e-15


# lower branch below the fold at 3.02 mm (1000 V: 2.42 mm, 1700 V: 2.74 mm); 2500 V: 5.73 mm
@pytest.mark.parametrize("v_end,bracket", [(1000.0, (2.3e-3, 3.0e-3)), (1700.0, (2.3e-3, 3.0e-3)),
                                           (2500.0, (5.0e-3, 7.0e-3))])
def test_settled_stroke_matches_scipy_force_balance(v_end, bracket):
    h = 5e-4                                                       # statics: a coarse step is fine
    n_ramp, n_hold = 2000, 12000                                   # 1 s ramp, 6 s hold (creep)
    u = np.concatenate([np.linspace(0, v_end, n_ramp), np.full(n_hold, v_end)])
    core = DEAPlantCore()
    core.initialize()
    run(core, u, h=h, names=("d",))
    expected = _scipy_root(core.params, v_end, *bracket)
    assert core.d == pytest.approx(expected, abs=1e-10)            # measured < 1e-11
    assert core.d == pytest.approx(static_stroke(core.params, v_end, core.d), abs=1e-10)


def test_quasi_static_sweep_shows_nbs_hysteresis():
    h = 5e-4
    n = 20000                                                      # 10 s up, 10 s down
    u = np.concatenate([np.linspace(0, 2500, n), np.linspace(2500, 0, n)])
    core = DEAPlantCore()
    core.initialize()
    d = run(core, u, h=h, names=("d",))["d"]
    up, down = d[:n], d[n:][::-1]
    vv = u[:n]
    area = np.trapezoid(down - up, vv)                             # loop area of d(v) [m V]
    assert 2.1 < area < 2.6                                        # measured 2.32 m V (static 1.98; 3.05
    #                                                                with the old mu_v 40 kPa, tau_v 0.2 s)
    # fold voltages of the static curve v(d) = sqrt(R(d) / (1/2 dC/dd)) (Rl/(Rs+Rl)), by scipy
    p = core.params
    k = ref.constants(p)

    def v_of_d(dd):
        c, rs, rl, dc, f_mem, f_bias = ref.parts(p, k, dd, dd * dd / k["w"] ** 2)
        vc = math.sqrt(max(f_mem - f_bias, 0.0) / (0.5 * dc))
        return vc * (rs + rl) / rl
    v_up = -minimize_scalar(lambda x: -v_of_d(x), bounds=(2.5e-3, 3.7e-3), method="bounded",
                            options={"xatol": 1e-10}).fun
    v_down = minimize_scalar(v_of_d, bounds=(3.7e-3, 5.2e-3), method="bounded",
                             options={"xatol": 1e-10}).fun
    assert 1795 < v_up < 1850 and 960 < v_down < 1010              # measured 1822 / 984 V
    # The snap through the NBS's unstable point x_nbs lags the static fold: passing a fold is
    # slow, and the viscoelastic overstress resists the fast snap until it relaxes (tau_v), more
    # so on the way down where the net rate is smaller.  Measured at 250 V/s: folds 1822 / 984 V,
    # crossings 1888 / 902 V (1962 / 717 V with the old, stronger branch mu_v 40 kPa, tau_v 0.2 s).
    v_cross_up = vv[np.argmax(up > p["x_nbs"])]
    v_cross_down = vv[np.nonzero(down < p["x_nbs"])[0].max()]
    assert v_up + 30 < v_cross_up < v_up + 120
    assert v_down - 140 < v_cross_down < v_down - 40
    # the stdlib quasi-static helper finds the same folds
    vs = np.arange(0.0, 2501.0, 5.0)
    s_up = quasi_static_sweep(p, vs)
    s_down = quasi_static_sweep(p, vs[::-1], s_up[-1])[::-1]
    assert vs[np.argmax(np.diff(s_up)) + 1] == pytest.approx(v_up, abs=5.0)
    assert vs[np.argmax(np.diff(s_down))] == pytest.approx(v_down, abs=5.0)
    assert 2.1e-3 < np.max(np.diff(s_up)) < 2.5e-3                 # jump up 2.98 -> 5.27 mm
    assert 1.8e-3 < np.max(np.diff(s_down)) < 2.2e-3               # jump down 4.42 -> 2.41 mm
    stroke = s_up[-1] - s_up[0]
    assert 3.3e-3 < stroke < 3.55e-3                               # 3.42 mm for 0-2.5 kV
    assert 1.8 < np.trapezoid(np.array(s_down) - np.array(s_up), vs) < 2.2   # measured 1.98


# ---------------------------------------------------------------------------- geometry, parts

def test_capacitance_follows_the_cone_geometry():
    p = DEAPlantCore().params
    k = ref.constants(p)
    w = k["w"]
    for d in (0.0, 2e-3, 5e-3, 8e-3):
        lam = math.hypot(w, d) / w
        area = math.pi * (p["r_el_out"] ** 2 - p["r_el_in"] ** 2) * lam   # slant area of the cone
        t = p["t0"] / lam                                                  # incompressible
        c_geom = membrane.EPS0 * p["eps_r"] * area / t
        assert membrane.capacitance(d, k["c0"], w) == pytest.approx(c_geom, rel=1e-12)
        num = (membrane.capacitance(d + 1e-7, k["c0"], w)
               - membrane.capacitance(d - 1e-7, k["c0"], w)) / 2e-7
        assert membrane.capacitance_slope(d, k["c0"], w) == pytest.approx(num, rel=1e-7, abs=1e-15)
    # membrane force is the derivative of the strain energy (Yeoh, with C20 active)
    c10, c20, lp = 1e5, 2e4, math.sqrt(1.25)

    def energy(d):
        s = 1 + d * d / w ** 2
        i1 = lp ** 2 * s + lp ** 2 + 1 / (lp ** 4 * s)
        return k["vol"] * (c10 * (i1 - 3) + c20 * (i1 - 3) ** 2)
    for d in (1e-3, 4e-3, 7e-3):
        num = (energy(d + 1e-8) - energy(d - 1e-8)) / 2e-8
        assert membrane.equilibrium_force(d, c10, c20, lp, k["vol"], w) == pytest.approx(num, rel=1e-6)
    # NBS: force is the derivative of its energy, rate negative at the flat point
    kn, ln, an, xn = p["k_nbs"], p["L_nbs"], p["a_nbs"], p["x_nbs"]
    for d in (1e-3, 4e-3, 7e-3):
        num = (springs.nbs_energy(d + 1e-8, kn, ln, an, xn)
               - springs.nbs_energy(d - 1e-8, kn, ln, an, xn)) / 2e-8
        assert springs.nbs_force(d, kn, ln, an, xn) == pytest.approx(num, rel=1e-6)
    assert springs.nbs_stiffness(xn, kn, ln, an, xn) < 0


def test_default_operating_figures():
    """The defaults of the paper's device (NOTES 2): a 5 mm wide annulus (r 5-10 mm), C ~ 0.12 nF
    and Rs C ~ 190 us mid-range, C nearly doubling over the 0-2.5 kV stroke, which starts from a
    rest position pre-deflected to about half the membrane width, first resonance ~25 Hz with a
    damping ratio ~0.5, the field at 2.5 kV ~5 % below breakdown."""
    core = DEAPlantCore()
    p, k = core.params, ref.constants(core.params)
    assert k["w"] == pytest.approx(5e-3)
    d_lo = static_stroke(p, 0.0)
    d_hi = quasi_static_sweep(p, np.arange(0.0, 2501.0, 10.0))[-1]
    assert 2.25e-3 < d_lo < 2.38e-3 and 5.68e-3 < d_hi < 5.78e-3    # measured 2.314 / 5.733 mm
    # the only equilibrium at 0 V between -20 and 30 mm, and a stable one
    ds = np.linspace(-20e-3, 30e-3, 5001)
    net = np.array([ref.static_net(p, k, x, 0.0) for x in ds])
    assert np.count_nonzero(np.diff(np.sign(net))) == 1
    assert _scipy_root(p, 0.0, -20e-3, 30e-3) == pytest.approx(d_lo, abs=1e-12)
    c_lo, c_hi = (membrane.capacitance(d, k["c0"], k["w"]) for d in (d_lo, d_hi))
    assert 0.100e-9 < c_lo < 0.104e-9 and 0.192e-9 < c_hi < 0.197e-9   # measured 0.1022 / 0.1947 nF
    assert 1.85 < c_hi / c_lo < 1.95                                 # measured 1.906
    d_mid = 0.5 * (d_lo + d_hi)
    rs_lo, rs_mid, rs_hi = (electrodes.series_resistance(d, 0.0, p["R_a"], p["R_e0"], k["w"],
                                                         p["beta_h"], p["beta_r"])
                            for d in (d_lo, d_mid, d_hi))
    assert 1.22e6 < rs_lo < 1.27e6 and 1.44e6 < rs_hi < 1.49e6       # measured 1.24 / 1.46 MOhm
    c_mid = membrane.capacitance(d_mid, k["c0"], k["w"])
    assert 0.135e-9 < c_mid < 0.142e-9                               # measured 0.1386 nF
    assert 178e-6 < rs_mid * c_mid < 192e-6                          # "Rs C ~ 190 us": 184.3 us
    assert 16e9 < k["tau_l"] / c_mid < 20e9                          # Rl of order GOhm: 17.9
    # relative sensitivity (dC/dd)/C [1/m]: 152 /m at rest, 195 /m mid-range
    assert 148 < membrane.capacitance_slope(d_lo, k["c0"], k["w"]) / c_lo < 157
    assert 190 < membrane.capacitance_slope(d_mid, k["c0"], k["w"]) / c_mid < 200
    e_hi = membrane.electric_field(2500.0, d_hi, p["t0"], k["w"])
    assert 93e6 < e_hi < 0.96 * p["E_bd"]                            # measured 95.1 MV/m
    # first resonance: free ring-down from the rest position.  The undamped natural frequency
    # (the Maxwell branch adds a little stiffness), then the damping ratio of the defaults
    # from the logarithmic decrement of the first two peaks.
    def ring(**kw):
        c = DEAPlantCore(**kw)
        c.initialize()
        c._vel = 1e-3
        c._acc = 0.0
        return run(c, np.zeros(8000), names=("d",))["d"] - d_lo
    d = ring(damping=0.0)
    up = np.nonzero((d[:-1] < 0) & (d[1:] >= 0))[0]
    f_res = 1.0 / (np.mean(np.diff(up)) * H)
    assert 23.2 < f_res < 24.3                                       # measured 23.7 Hz
    d = ring()
    peaks = [j for j in range(1, len(d) - 1) if d[j - 1] < d[j] >= d[j + 1] and d[j] > 0]
    delta = math.log(d[peaks[0]] / d[peaks[1]])
    zeta = delta / math.sqrt(4 * math.pi ** 2 + delta ** 2)
    assert 0.47 < zeta < 0.53                                        # measured 0.498


def test_series_resistance_hysteretic_and_rising_with_mechanical_frequency():
    means, loops, boxes = [], [], []
    for f in (0.5, 1.0, 2.0):
        core = DEAPlantCore(drive=1, stage_freq=f)
        core.initialize()
        n = int(round(2.0 / f / H))                                   # two periods
        out = run(core, np.full(n, 300.0), names=("d", "Rs", "C"))
        half = n // 2                                                 # the second period
        d, rs = out["d"][half:], out["Rs"][half:]
        assert np.ptp(d) == pytest.approx(5e-3, rel=1e-6)
        means.append(np.mean(rs))
        loops.append(abs(np.trapezoid(rs, d)))                        # loop area in (d, Rs)
        boxes.append(np.ptp(rs) * np.ptp(d))
        # C is a single-valued function of d (no hysteresis) while Rs is not
        c_fit = np.polyval(np.polyfit(d, out["C"][half:], 2), d)
        assert np.max(np.abs(c_fit - out["C"][half:])) < 1e-6 * np.max(out["C"])
    # Rs = Ra + 2 Re with Ra = 1 MOhm: only the electrode part (~20 % of Rs) moves
    assert means[0] < means[1] < means[2]                           # measured 1.285/1.297/1.307 MOhm
    assert 1.012 < means[2] / means[0] < 1.022                      # measured 1.0166
    # an open loop: its area is a sizeable part of the box span(Rs) x span(d) (measured ~12 %)
    assert all(lp > 0.05 * box for lp, box in zip(loops, boxes))  # measured 14.5/12.7/8.3 %


# Table II (all 15 cells, from p_meas through the whole bench) is in
# tests/cosim/test_sensing_bench.py::test_table_ii_full_table.


# ---------------------------------------------------------------------------- errors, state

def test_breakdown_raises_before_changing_state():
    core = DEAPlantCore(drive=2)
    core.initialize(0.0, v=0.0, d_in=4e-3)
    run(core, np.full(10, 2000.0), d_in=4e-3)
    for _ in range(20):                    # v_C follows 5 kV with Rs C: breakdown a few steps on
        before = core.get_state()
        t = core._t
        try:
            core.step(t, H, 5000.0, 4e-3)
        except BreakdownError as err:
            msg = str(err)
            break
    else:
        pytest.fail("no breakdown at 5 kV")
    assert 2500 < core.v_C < 3125                                    # E_bd 100 MV/m, t = 31.2 um
    assert "electric field" in msg and "MV/m" in msg and f"t = {t + H:.9g} s" in msg
    assert core.get_state() == before
    core.step(t, H, 2000.0, 4e-3)                                    # the host may go on
    with pytest.raises(BreakdownError):
        DEAPlantCore(E_bd=1e6).initialize(0.0, v=100.0)


@pytest.mark.parametrize("args", [(float("nan"), 0.0), (float("inf"), 0.0), (100.0, float("nan"))])
def test_non_finite_inputs_refused(args):
    core = DEAPlantCore()
    core.initialize()
    before = core.get_state()
    with pytest.raises(StepError) as exc:
        core.step(0.0, H, *args)
    assert ("input v" in str(exc.value)) or ("input d_in" in str(exc.value))
    assert core.get_state() == before


@pytest.mark.parametrize("h", [0.0, -H, float("nan"), float("inf")])
def test_bad_step_refused(h):
    core = DEAPlantCore()
    core.initialize()
    before = core.get_state()
    with pytest.raises(StepError):
        core.step(0.0, h, 100.0)
    with pytest.raises(StepError):
        core.step(1.0, H, 100.0)                                      # not the plant's time
    assert core.get_state() == before


@pytest.mark.parametrize("kw,name", [
    (dict(t0=-1.0), "t0"), (dict(drive=3), "drive"), (dict(drive=1.5), "drive"),
    (dict(E_bd=float("nan")), "E_bd"), (dict(r_out=5e-3), "r_out"),
    (dict(r_el_out=20e-3), "r_el_out"), (dict(r_el_in=4e-3), "r_el_in"),
    (dict(t0=60e-6), "t0"), (dict(beta_h=5.0), "beta_h"), (dict(stage_strok=1.0), "stage_strok"),
    (dict(mass=0.0), "mass"),
])
def test_bad_parameters_raise_naming_the_parameter(kw, name):
    with pytest.raises(ParameterError) as exc:
        DEAPlantCore(**kw)
    assert name in str(exc.value)


def test_no_equilibrium_raises_parameter_error():
    with pytest.raises(ParameterError) as exc:
        DEAPlantCore(k_lbs=1e3, x_lbs=1.0, k_nbs=0.0, C10=1.0, mu_v=0.0).initialize()
    assert "equilibrium" in str(exc.value)


@pytest.mark.parametrize("drive", [0, 1, 2])
def test_state_save_restore_identical(drive):
    core = DEAPlantCore(drive=drive)
    core.initialize(0.0, d_in=3e-3)
    k = np.arange(300)
    u = 1000 + 100 * np.sin(2 * np.pi * 1000 * k * H)
    dins = 3e-3 + 1e-3 * np.sin(2 * np.pi * 50 * k * H)
    run(core, u[:100], d_in=dins[:100])
    saved = json.loads(json.dumps(core.get_state()))
    names = tuple(s.name for s in OUTPUTS)
    first = run(core, u[100:], d_in=dins[100:], t0=100 * H, names=names)
    core.set_state(saved)
    second = run(core, u[100:], d_in=dins[100:], t0=100 * H, names=names)
    for n in names:
        assert np.array_equal(first[n], second[n]), n
    other = DEAPlantCore(drive=drive)
    other.set_state(saved)                                            # restore into a fresh core
    third = run(other, u[100:], d_in=dins[100:], t0=100 * H, names=names)
    for n in names:
        assert np.array_equal(first[n], third[n]), n


def test_stage_drive_imposes_the_stroke():
    core = DEAPlantCore(drive=1, stage_stroke=5e-3, stage_freq=2.0, stage_offset=1e-3)
    core.initialize()
    n = 10000
    d = run(core, np.full(n, 300.0), names=("d",))["d"]
    t = (np.arange(n) + 1) * H
    assert np.allclose(d, 1e-3 + 2.5e-3 * (1 - np.cos(2 * np.pi * 2.0 * t)), atol=1e-15, rtol=0)


def test_runtime_modules_import_without_numpy():
    code = ("import sys; sys.modules['numpy'] = None; sys.modules['scipy'] = None\n"
            "import deasense.core.plant.membrane, deasense.core.plant.springs, deasense.core.plant.electrodes, deasense.core.plant.plant\n"
            "c = deasense.core.plant.plant.DEAPlantCore(); c.initialize()\n"
            "for k in range(10): c.step(k * 5e-5, 5e-5, 500.0, 0.0)\n"
            "print('ok', c.d)\n")
    env = dict(os.environ, PYTHONPATH=os.path.abspath(SRC))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("ok")
