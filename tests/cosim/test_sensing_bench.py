"""The sensing bench of Sec. IV.A (ssp/SensingBench.ssp) and the continuous drive.

All runs on the in-process cores (bit-identical to the FMUs), shortened; the full figures are
in `deasense reproduce`'s report.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from deasense.analysis import bench
from deasense.cosim.experiments import BENCH_MECHANICAL, BENCH_SENSING
from deasense.cosim.system import run_system

QUIET = {"amplifier.v_noise": 0.0, "amplifier.i_noise": 0.0, "amplifier.adc_bits": 0}
TS = 50e-6


@pytest.mark.parametrize("fe", [200.0, 1000.0])
def test_fixed_stroke_continuous_drive_matches_continuous_data_theory(built, fe):
    """At a fixed stroke without noise the co-simulated bench is the continuous-data case:
    |Z| from the sampled current is the plant's own impedance; model 2 (forward Euler) has the
    bias (T_s/2)/K - 1 with K = tan(w T_s/2)/w, model 5 none.  (With the first-order hold it
    was the other way round: model 2 exact, model 5 +0.83 % at 1 kHz; NOTES 4.)"""
    w = 2 * math.pi * fe
    K = math.tan(w * TS / 2) / w
    bias = {}
    for model in (2, 5):
        pars = dict(QUIET, **bench.bench_parameters(0.0, fe, model))
        pars.update({"plant.stage_freq": 0.0, "plant.stage_offset": 3e-3})
        r = run_system(built["ssp"] / "SensingBench.ssp", stop_time=0.1, parameters=pars)
        half = len(r.time) // 2
        C = r["plant.C"][-1]
        bias[model] = np.mean(r["estimator.C_hat"][half:]) / C - 1
    m = int(round(1 / (fe * TS)))
    sl = slice(half, half + ((len(r.time) - half) // m) * m)
    e = np.exp(-2j * np.pi * fe * r.time[sl])
    Z = np.sum(r["plant.v_dea"][sl] * e) / np.sum(r["plant.i"][sl] * e)
    zc = 1 / (1j * w * C)
    Zt = r["plant.Rs"][-1] + zc * r["plant.Rl"][-1] / (zc + r["plant.Rl"][-1])
    assert abs(abs(Z) / abs(Zt) - 1) < 5e-4                  # measured < 1e-6
    assert bias[2] == pytest.approx((TS / 2) / K - 1, abs=5e-4)   # measured within 2e-6
    assert abs(bias[5]) < 5e-4                               # measured 1.4e-5 at 1 kHz


@pytest.fixture(scope="module")
def bench_runs(built):
    """All 15 bench cells, one stage period each (after 50 ms of settling)."""
    return {(fm, fe): bench.run_bench(fm, fe, periods=1.0, models=(2, 3) if fm == 1.0 else ())
            for fm in BENCH_MECHANICAL for fe in BENCH_SENSING}


def test_table_ii_full_table(bench_runs):
    """Table II (average power from p_meas), all 15 cells.  The 1 Hz row within +-35 % of the
    paper (+-45 % at 600 Hz, whose paper cell equals the 800 Hz one, which no series RC gives)
    and every row rising with f_e.  Measured (mW): 0.15 0.51 0.93 1.35 1.72 at 1 Hz."""
    tabs = bench.power_tables(bench_runs)
    t2 = tabs["II"]
    for fm in BENCH_MECHANICAL:
        assert all(np.diff(t2[fm]) > 0), (fm, t2[fm])
    for k, fe in enumerate(BENCH_SENSING):
        tol = 0.45 if fe == 600.0 else 0.35
        assert t2[1.0][k] == pytest.approx(bench.PAPER_TABLE_II[1.0][k], rel=tol), (fe, t2[1.0][k])
    # the other rows: a series RC on a kinematic stroke, so nearly independent of the stage
    # frequency (the paper's rise with it is not reproduced: docs/ARCHITECTURE.md)
    for k in range(5):
        assert t2[2.0][k] / t2[0.5][k] == pytest.approx(1.0, abs=0.06)   # measured <= 1.04
    # Table III: the peak of p_meas, rising with f_e as the current amplitude does
    t3 = tabs["III"]
    assert all(np.diff(t3[1.0]) > 0) and 4.0 < t3[1.0][0] < 9.0   # measured 6.99 mW at 200 Hz


def test_rc_curves_agree_across_fe_while_forward_euler_capacitor_spreads(bench_runs):
    runs = [bench_runs[(1.0, fe)] for fe in BENCH_SENSING]
    rc = bench.curves_spread(runs, model=2)
    cap = bench.curves_spread(runs, model=3)
    assert rc < 0.015                                        # measured 1.04 %
    assert cap >= 3 * rc                                     # measured 230 %


@pytest.mark.parametrize("fe", [600.0, 1000.0])
def test_comb_removes_the_harmonics_of_f_e(built, fe):
    """No noise, stage at 2 Hz over one period: the lines at k f_e in C_hat are at least 40 dB
    below those in C_raw (600 Hz: M = 33.3 with the fractional-tap comb)."""
    r = bench.run_bench(2.0, fe, periods=1.0, models=(2,), parameters=QUIET)
    att = bench.comb_attenuation(r, harmonics=4)
    assert len(att) == 4 and max(att) < -40.0, att           # measured -65 .. -106 dB


def test_sweep_0_2_hz_follows_the_full_swing(built):
    """From 10 to 20 s of the 0-2 Hz sweep (1-2 Hz) every 1 s window reaches within 0.3 mm of
    both ends of the calibration run's stroke range: snap-down and snap-up in every cycle."""
    cal = run_system(built["ssp"] / "Calibration.ssp", stop_time=2.05, parameters=QUIET)
    keep = cal.time >= 0.05
    lo, hi = cal["plant.d"][keep].min(), cal["plant.d"][keep].max()
    r = run_system(built["ssp"] / "Sweep0to2Hz.ssp", parameters=QUIET)
    t, d = r.time, r["plant.d"]
    for a in range(10, 20):
        sel = (t >= a) & (t < a + 1)
        assert d[sel].min() < lo + 0.3e-3 and d[sel].max() > hi - 0.3e-3, (a, d[sel].min(), d[sel].max())
