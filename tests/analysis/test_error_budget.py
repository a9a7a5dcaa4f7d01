"""The Cramer-Rao bound of C_hat and the error-budget pieces, against independent
references: Monte Carlo of the efficient estimator, a numerically inverted Fisher matrix, the
Table I estimator's own noise, and a short co-simulation."""
from __future__ import annotations

import math

import numpy as np
import pytest

from deasense.analysis import cramer_rao as cr
from deasense.analysis import error_budget as eb

C, RS = 1.39e-10, 1.32e6          # mid-stroke of the default plant (Rs C = 184 us)
FE, TS, AMP = 1000.0, 50e-6, 100.0
SV, SI = 0.3, 0.2e-6


def test_closed_form_bound_equals_the_inverted_fisher_matrix():
    for n in (20, 40, 100):
        for c, rs in ((1.0e-10, 1.2e6), (C, RS), (1.9e-10, 1.5e6)):
            cf = cr.crb_closed_form(c, rs, FE, AMP, SV, SI, n)
            nu = cr.crb_numeric(c, rs, FE, TS, AMP, SV, SI, n)
            assert cf[0] == pytest.approx(nu[0], rel=1e-6)
            assert cf[1] == pytest.approx(nu[1], rel=1e-6)


def test_bound_by_hand_at_mid_stroke():
    # w Rs C = 2 pi 1e3 * 1.32e6 * 1.39e-10 = 1.1528; |I| = 100 w C / sqrt(1 + 1.1528^2)
    wrc = 2 * math.pi * FE * RS * C
    i_amp = AMP * 2 * math.pi * FE * C / math.sqrt(1 + wrc ** 2)
    assert i_amp == pytest.approx(57.2e-6, rel=2e-3)
    by_hand = math.sqrt(2 / 20 * ((SV / AMP) ** 2 + (SI / i_amp) ** 2)) * math.sqrt(1 + wrc ** 2)
    assert cr.crb_closed_form(C, RS, FE, AMP, SV, SI, 20)[0] == pytest.approx(by_hand, rel=1e-12)
    assert by_hand == pytest.approx(2.22e-3, rel=1e-2)     # 0.22 % of C for one sensing period


def test_nuisances_and_a_known_voltage_move_the_bound_the_right_way():
    base = cr.crb_numeric(C, RS, FE, TS, AMP, SV, SI, 20)[0]
    trend = cr.crb_numeric(C, RS, FE, TS, AMP, SV, SI, 20, trend=1)[0]
    known = cr.crb_numeric(C, RS, FE, TS, AMP, SV, SI, 20, known_voltage=True)[0]
    assert trend > 1.1 * base          # a ramp is not orthogonal to the line over one period
    # known voltage: only the current's term is left in the closed form
    i_amp = cr.current_amplitude(C, RS, FE, AMP)
    wrc = 2 * math.pi * FE * RS * C
    assert known == pytest.approx(math.sqrt(2 / 20) * SI / i_amp * math.sqrt(1 + wrc ** 2), rel=1e-6)
    # 1/sqrt(N) scaling over whole periods
    assert cr.crb_closed_form(C, RS, FE, AMP, SV, SI, 80)[0] == pytest.approx(base / 2, rel=1e-9)


def test_monte_carlo_of_the_efficient_estimator_reaches_the_bound():
    """The least-squares phasor estimator (the ML estimator of this model) on synthetic RC
    samples with white Gaussian noise on both channels: its empirical std of C and Rs is within
    15 % of the bound (the 2000-trial std itself is known to ~1.6 %), and it is unbiased."""
    rng = np.random.default_rng(20261214)
    n, trials = 40, 2000
    cs, rs = np.empty(trials), np.empty(trials)
    for k in range(trials):
        v, i = cr.synthetic_rc(C, RS, FE, TS, AMP, n, SV, SI, rng=rng, start=7 * k)
        cs[k], rs[k] = cr.window_estimate(v, i, FE, TS, trend=0)
    bc, br = cr.crb_closed_form(C, RS, FE, AMP, SV, SI, n)
    assert np.std(cs) / C == pytest.approx(bc, rel=0.15)
    assert np.std(rs) / RS == pytest.approx(br, rel=0.15)
    assert abs(np.mean(cs) / C - 1) < 4 * bc / math.sqrt(trials)
    # the bound is a bound: nothing below it by more than the Monte Carlo spread
    assert np.std(cs) / C > 0.9 * bc


def test_the_sliding_window_is_the_window_estimate():
    rng = np.random.default_rng(3)
    v, i = cr.synthetic_rc(C, RS, FE, TS, AMP, 300, SV, SI, rng=rng, bias=1200.0)
    v = v + 4.0e4 * np.arange(300) * TS                     # an actuation ramp
    cw, rw = cr.sliding_phasor_capacitance(v, i, 40, FE, TS, trend=1)
    assert np.all(np.isnan(cw[:39]))
    for k in (39, 123, 299):
        c1, r1 = cr.window_estimate(v[k - 39:k + 1], i[k - 39:k + 1], FE, TS, trend=1)
        assert cw[k] == pytest.approx(c1, rel=1e-10)
        assert rw[k] == pytest.approx(r1, rel=1e-9)
    # noise-free, with the ramp: exact (the ramp is a nuisance column)
    v0, i0 = cr.synthetic_rc(C, RS, FE, TS, AMP, 100, bias=1200.0)
    c0, _ = cr.window_estimate(v0 + 3.0e4 * np.arange(100) * TS, i0, FE, TS, trend=1)
    assert c0 == pytest.approx(C, rel=1e-9)


def test_the_paper_estimator_is_not_below_the_bound_and_close_to_it_at_its_delay():
    """Table I estimator on an ideal RC with the default noise: its C_hat noise is above the
    bound for every window it could have used (its output depends on ~60 samples: comb 20,
    RLS mu^40 < 1e-6), and about 0.84 of the bound's variance at the window of the same delay
    (measured 0.193 % against 0.172 %)."""
    hat, raw = eb.paper_noise_synthetic(C, RS, n=16000)
    assert hat > cr.crb_closed_form(C, RS, FE, AMP, SV, SI, 60)[0]
    lag, _, _ = eb.chain_lag()
    at_delay = cr.crb_closed_form(C, RS, FE, AMP, SV, SI, 2 * lag + 1)[0]
    assert 0.70 < (at_delay / hat) ** 2 < 0.98
    assert raw > 1.5 * hat               # the comb averages the RLS's noise


def test_chain_lag_adds_up_from_its_stages():
    full, raw, _ = eb.chain_lag()
    nocomb, _, _ = eb.chain_lag(post_filter=0)
    # the comb's lag is (M - 1)/2 = 9.5 samples for a ramp
    assert full - nocomb == pytest.approx(9.5, abs=0.05)
    assert raw == pytest.approx(nocomb, abs=1e-9)
    # RLS with mu = 0.7 and the one-sample difference: a few samples; the prefilter adds ~1
    noprefilter, _, _ = eb.chain_lag(tau_f=0.0)
    assert 2.0 < noprefilter - 9.5 < 4.0
    assert 0.5 < full - noprefilter < 2.0
    # longer RLS memory, longer lag: mu/(1 - mu) grows from 2.3 to 9 samples
    assert eb.chain_lag(mu=0.9)[0] - full == pytest.approx(9.0 - 2.33, abs=1.0)


def test_class_weights():
    age, w = eb.class_weights(40, "average")
    assert np.sum(w) == pytest.approx(1.0) and np.sum(w * age) == pytest.approx(2 + 19.5)
    age, w = eb.class_weights(40, "predict")
    assert np.sum(w) == pytest.approx(1.0) and np.sum(w * age) == pytest.approx(0.0, abs=1e-9)
    # the endpoint of a least-squares line is noisier than the mean: (4n - 2)/(n(n + 1))
    assert np.sum(w * w) == pytest.approx(1.0 * (4 * 40 - 2) / (40 * 41), rel=0.3)


def test_stroke_map():
    d = np.array([2.5e-3, 4e-3])
    C0 = 8.4e-11
    Cd = C0 * (1 + (d / cr.CONE_WIDTH) ** 2)
    assert cr.cone_stroke(Cd, C0) == pytest.approx(d, rel=1e-12)
    # dd = (w^2 + d^2)/(2d) dC/C, checked by a difference
    rel = 1e-6
    dd = cr.cone_stroke(Cd * (1 + rel), C0) - d
    assert dd == pytest.approx(cr.stroke_sensitivity(d) * rel, rel=1e-4)


def test_budget_of_a_short_run_splits_the_noise_by_channel():
    """0.6 s of the 0.5 Hz sine, every noise case on the cores master: the noise does not act
    back on the plant, the noisy case is the shipped one, the channels' noise parts add in
    quadrature (independent generators), and the noise-free error stays below the noisy one."""
    res = {case: eb.run_case("Sine0p5Hz", case, stop_time=0.6) for case in eb.NOISE_CASES}
    rb = eb.RunBudget("Sine0p5Hz", res, eb.chain_lag()[0])
    from deasense.analysis.accuracy import error_figures
    shipped = error_figures(res["both"])
    tab = rb.table()
    assert tab["both (d) = Table IV"][1] == pytest.approx(shipped.rms, rel=1e-12)
    rms = {k: eb.figures(rb.noise_err[k], rb.keep)[1] for k in ("current", "voltage", "both")}
    assert math.hypot(rms["current"], rms["voltage"]) == pytest.approx(rms["both"], rel=0.1)
    assert tab["noise-free (a)"][1] < tab["both (d) = Table IV"][1]
    assert rb.delay == pytest.approx(2 + 13.4, abs=0.3)


def test_deasense_budget_writes_the_report_and_the_figure(tmp_path):
    """The command of docs/ERROR_BUDGET.md on a 1 s run (one snap-through at 0.8 s)."""
    from deasense.cli import main
    out = tmp_path / "budget"
    assert main(["budget", "--stop-time", "1.0", "--runs", "Sine0p5Hz", "--out", str(out)]) == 0
    text = (out / "budget.txt").read_text()
    for needle in ("Sine0p5Hz (seed 2", "noise part of (d)", "Cramer-Rao bound", "Efficiency of the paper",
                   "best of each class", "quadrature"):
        assert needle in text
    assert (out / "budget.png").stat().st_size > 50_000
