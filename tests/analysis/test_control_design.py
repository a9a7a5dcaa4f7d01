"""The position loop's tuning (docs/CONTROL.md): the self-sensed stroke's delay and the
margins of the default gains on the linearised loop across the stroke."""
from __future__ import annotations

import numpy as np
import pytest

from deasense.analysis import control_design as cd
from deasense.cosim.project import SOURCES


def test_self_sensed_stroke_lags_about_one_millisecond(built):
    """d_hat behind d at 20 Hz (the loop's crossover region), measured through the whole
    chain: 0.80 ms + the connection to the controller; the gain is the calibration's slope
    there (0.95)."""
    delay, gain = cd.measured_sensing_delay(20.0, built["ssp"] / "Sine0p5Hz.ssp")
    assert 0.7e-3 < delay < 1.0e-3, delay
    assert 0.9 < gain < 1.0, gain


def test_default_gains_stiffen_the_nbs_branch():
    """Kp exceeds the largest negative static stiffness on the NBS branch (measured -32.4 N/m
    against Kp 90 N/m), so the loop has a positive stiffness everywhere even after the
    viscoelastic branch has relaxed."""
    from deasense.core.controller import PositionControllerCore
    kp = {p.name: p.default for p in PositionControllerCore.PARAMETERS}["Kp"]
    ks = [cd.linearised_plant(d)["k"] for d in np.linspace(3.0e-3, 4.4e-3, 15)]
    assert min(ks) < -25.0                   # the branch is unstable in open loop
    assert kp + min(ks) > 1.5 * abs(min(ks))


def test_core_defaults_are_the_shipped_tuning():
    """The controller FMU's own defaults are the gains both closed-loop SSPs bind (a user who
    drops the FMU in elsewhere gets the tuned loop, not the former limit-cycling one)."""
    from deasense.core.controller import PositionControllerCore
    from deasense.cosim.ssp import read_ssv
    defaults = {p.name: p.default for p in PositionControllerCore.PARAMETERS}
    bound = read_ssv(SOURCES / "experiments" / "ClosedLoop.ssv")
    for name in ("Kp", "T_i", "Kd", "T_f", "gamma"):
        assert defaults[name] == pytest.approx(bound[f"controller.{name}"], rel=1e-12), name


@pytest.mark.parametrize("d", cd.STROKES)
def test_default_tuning_margins(d):
    """Self-sensing loop (0.85 ms) at the default gains: phase margin >= 28 deg, gain margin
    >= 11 dB, crossover 18-30 Hz around the plant's 25 Hz resonance (measured 30.5-57.9 deg,
    12.2-12.8 dB, 18.3-26.5 Hz; the least margin on the NBS branch); the sensor loop has more
    phase margin at the same crossover (measured +5.3 to +7.6 deg)."""
    own = cd.margins(d, 0.85e-3)
    ref = cd.margins(d, cd.H)
    assert own["pm"] >= 28.0, own
    assert own["gm"] >= 11.0, own
    assert 18.0 <= own["fc"] <= 30.0, own
    assert ref["pm"] > own["pm"] + 5.0 and ref["fc"] == pytest.approx(own["fc"], rel=0.01)


def test_margin_model_predicts_the_simulated_stability_limit(built):
    """The linear model gives the former gains 12 dB of gain margin at 3.8 mm (x4.0).  The
    simulated self-sensing loop holding 3.8 mm agrees: at the former gains it never
    saturates and the stroke spreads 13 um; at four times the gains (model: no margin left)
    it is in a limit cycle that saturates the command half of the time (measured 48 %, 91 um)."""
    from deasense.cosim.system import run_system
    assert 20 * np.log10(4.0) == pytest.approx(cd.margins(3.8e-3, 0.85e-3, cd.FORMER_GAINS)["gm"], abs=0.5)
    assert cd.margins(3.8e-3, 0.85e-3, dict(cd.FORMER_GAINS, Kp=480.0, Kd=2.4))["pm"] < 1.0
    hold = {"controller.ref_mode": 0, "controller.d_start": 3.8e-3}
    for g, stable in ((1.0, True), (4.0, False)):
        r = run_system(built["ssp"] / "ClosedLoop.ssp", stop_time=0.6, parameters=dict(
            hold, **{"controller.Kp": 120.0 * g, "controller.Kd": 0.6 * g,
                     "controller.T_i": 0.05, "controller.T_f": 2e-3,
                     "controller.gamma": 0.0}))   # the former gains
        m = r.time > 0.4
        spread, sat = np.std(r["plant.d"][m]), np.mean(r["controller.saturated"][m])
        if stable:
            assert spread < 25e-6 and sat == 0.0, (spread, sat)
        else:
            assert spread > 50e-6 and sat > 0.3, (spread, sat)
    assert cd.damping_of_phase_margin(49.35) == pytest.approx(0.47, abs=0.005)


def test_shipped_gains_margins_and_fairness():
    """The closed-loop SSPs bind one set of gains for both loops (the experiments/
    ClosedLoop*.ssv).  On the linear model the self-sensing loop keeps at least 28 deg of phase
    margin and 11 dB of gain margin at every stroke, crossover 18-30 Hz (measured 30.6-58.0 deg,
    12.3-12.9 dB, 18.3-26.5 Hz); the least margin is on the NBS branch."""
    from deasense.cosim.ssp import read_ssv
    root = SOURCES / "experiments"
    own = {k: v for k, v in read_ssv(root / "ClosedLoop.ssv").items() if k.startswith("controller.")}
    ref = {k: v for k, v in read_ssv(root / "ClosedLoopSensor.ssv").items() if k.startswith("controller.")}
    assert own == ref
    g = cd.shipped_gains()
    assert set(g) == {"Kp", "T_i", "Kd", "T_f"}
    for d in cd.STROKES:
        m = cd.margins(d, 0.85e-3, g)
        assert m["pm"] >= 28.0 and m["gm"] >= 11.0 and 18.0 <= m["fc"] <= 30.0, (d, m)


def test_feedthrough_margin_predicts_the_500_hz_limit_cycle(built):
    """The command moves d_hat by the electrical path at f_e / 2 = 500 Hz (measured 170 nm/V at
    2.6 mm, where dv/du is largest).  The former gains leave that loop a margin of 0.38 and the
    self-sensing loop holding 2.6 mm without noise limit-cycles there (measured: 101 V on the
    command at 500 Hz, rate limited 96 % of the time); the shipped gains leave 1.38 and the
    command's 500 Hz line stays below 2 V (measured 0.72 V)."""
    from deasense.cosim.system import run_system
    g = cd.measured_feedthrough(2.6e-3, ssp_path=built["ssp"] / "ClosedLoopSensor.ssp")
    assert 100e-9 < g < 250e-9, g
    assert cd.feedthrough_margin(2.6e-3, g, cd.shipped_gains()) > 1.3
    assert cd.feedthrough_margin(2.6e-3, g, cd.FORMER_GAINS) < 0.5
    hold = {"amplifier.v_noise": 0.0, "amplifier.i_noise": 0.0, "controller.ref_mode": 0,
            "controller.d_start": 2.6e-3}
    for gains, cycles in (({}, False), (cd.FORMER_GAINS, True)):
        r = run_system(built["ssp"] / "ClosedLoop.ssp", stop_time=0.6, parameters=dict(
            hold, **{f"controller.{k}": v for k, v in gains.items()}))
        m = r.time > 0.4
        t, v = r.time[m], np.asarray(r["controller.v_ref"])[m]
        line = 2 * abs(np.sum((v - v.mean()) * np.exp(-2j * np.pi * 500.0 * t))) / v.size
        rate = np.mean(r["controller.rate_limited"][m])
        if cycles:
            assert line > 30.0 and rate > 0.5, (line, rate)
        else:
            assert line < 2.0 and rate < 0.05, (line, rate)


def test_virtual_sensor_with_the_ssps_own_connection_is_the_sensor_loop(built):
    from deasense.cosim.system import run_system
    t, ref, d = cd.virtual_sensor_run(delay_steps=1, stop_time=0.2,
                                      ssp_path=built["ssp"] / "ClosedLoopSensor.ssp")
    r = run_system(built["ssp"] / "ClosedLoopSensor.ssp", stop_time=0.2)
    np.testing.assert_array_equal(t, r.time)
    np.testing.assert_array_equal(d, r["plant.d"])
    np.testing.assert_array_equal(ref, r["controller.d_ref"])


def test_decomposition_of_the_former_gap(built):
    """1.2 s of the staircase (the moves to 3.2 and 3.8 mm).  Former gains (measured, um):
    sensor 37.0, self-sensing 95.5 quiet; the delay alone 34.3 and the estimator's own error
    fed in from outside 34.2 (quiet) / 37.5 (noisy) cost nothing, while in the loop the
    sensing error grows from 7.0 to 33.5 um (quiet): the loop acting on the estimate.  Shipped
    gains: self-sensing 24.2 / sensor 27.3, the in-loop sensing error 7.1 um as when only
    observing (7.4 um)."""
    former = cd.decompose({**{f"controller.{k}": v for k, v in cd.FORMER_GAINS.items()},
                           "controller.gamma": 0.0}, stop_time=1.2, ssp_dir=built["ssp"])
    assert former["self_sensing_quiet"] > 2.0 * former["sensor_quiet"], former
    for key in ("delay", "exogenous", "delay_quiet", "exogenous_quiet"):
        assert former[key] < 1.15 * former["sensor"], (key, former)
    assert former["sensing_in_loop_quiet"] > 3.0 * former["sensing_observing_quiet"], former
    shipped = cd.decompose(stop_time=1.2, ssp_dir=built["ssp"])
    assert shipped["self_sensing"] < 1.2 * shipped["sensor"], shipped
    assert shipped["sensing_in_loop_quiet"] < 1.2 * shipped["sensing_observing_quiet"], shipped
