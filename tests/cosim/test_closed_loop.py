"""Closed-loop position control: the PositionController on the self-sensed stroke
(ssp/ClosedLoop.ssp) against the same loop on the true stroke (ssp/ClosedLoopSensor.ssp).

Shortened runs on the in-process cores (bit-identical to the FMUs, checked below): the
shipped staircase 2.6 -> 5.0 mm (levels 3.2, 3.8, 4.4 inside the NBS's bistable band, where
the open loop jumps) up to the first step back down (2.6 s), and a 0.5 Hz sine over the same
band.  Both systems bind the same gains (the experiments/ClosedLoop*.ssv: Kp 90 N/m,
T_i 40 ms, Kd 0.25 N.s/m, T_f 10 ms, gamma 1).  Measured (docs/CONTROL.md): staircase RMS
20.8 um / 20.7 um (0.86 % of the 2.4 mm span, ratio 1.00), sine 8.1 um / 3.6 um (ratio 2.29:
on the slow sine the sensor loop is nearly exact and the self-sensing loop sits at its sensing
error's slow part, the calibration residual).
"""
from __future__ import annotations

import numpy as np
import pytest

from deasense.analysis.tracking import tracking_figures
from deasense.core.controller import static_map as sm
from deasense.core.params import resolve
from deasense.core.plant.plant import PARAMETERS as PLANT, static_stroke
from deasense.cosim.experiments import CLOSED_LOOP, EXPERIMENTS
from deasense.cosim.runner import run_ssp
from deasense.cosim.ssp import read_ssp
from deasense.cosim.system import run_system

QUIET = {"amplifier.v_noise": 0.0, "amplifier.i_noise": 0.0}
SINE = {"controller.ref_mode": 3, "controller.sine_freq": 0.5, "controller.d_end": 4.8e-3}
HOLDS = (0.1, 0.6, 1.1, 1.6, 2.1)       # starts of the staircase's holds (0.5 s each)


_cache = {}


def run(built, name, stop, **parameters):
    key = (name, stop, tuple(sorted(parameters.items())))
    if key not in _cache:
        _cache[key] = run_system(built["ssp"] / f"{name}.ssp", stop_time=stop, parameters=parameters)
    return _cache[key]


def window(result, a, b):
    return (result.time > a) & (result.time <= b)


def test_closed_loop_ssps_wire_the_controller(built):
    for name, source in (("ClosedLoop", ("estimator", "d_hat")), ("ClosedLoopSensor", ("plant", "d"))):
        s = read_ssp(built["ssp"] / f"{name}.ssp")
        assert set(s.components) == {"amplifier", "plant", "estimator", "controller"}
        assert (*source, "controller", "d_meas") in s.connections
        assert ("controller", "v_ref", "amplifier", "v_ref") in s.connections
        assert s.components["amplifier"].parameters["waveform"] == 0
        assert s.components["estimator"].parameters["calib_a1"] != 0.0   # shipped calibration
        inputs = {(c, con.name) for c, comp in s.components.items() for con in comp.connectors
                  if con.kind == "input"}
        assert inputs == {(b, bc) for _, _, b, bc in s.connections}


def test_each_ssp_carries_the_fmus_its_ssd_uses(built):
    """The paper's SSPs keep exactly their three FMUs; the closed loops have the fourth."""
    import zipfile
    for name in list(EXPERIMENTS) + ["DEASelfSensing"] + list(CLOSED_LOOP):
        with zipfile.ZipFile(built["ssp"] / f"{name}.ssp") as z:
            fmus = sorted(n for n in z.namelist() if n.endswith(".fmu"))
        expected = {"resources/Amplifier.fmu", "resources/DEAPlant.fmu",
                    "resources/SelfSensingEstimator.fmu"}
        if name in CLOSED_LOOP:
            expected.add("resources/PositionController.fmu")
        assert fmus == sorted(expected), name


def test_calibration_fingerprint_ignores_the_controller(built, monkeypatch):
    """The calibration run has no controller: its fingerprint hashes only the FMUs it uses."""
    from deasense.analysis import calibration
    from deasense.cosim.packaging import compose_ssd, fmus_of
    assert fmus_of(compose_ssd("Calibration")[0]) == \
        ["Amplifier", "DEAPlant", "SelfSensingEstimator"]
    before = calibration.calibration_fingerprint()
    real = calibration.fmu_sources
    monkeypatch.setattr(calibration, "fmu_sources", lambda path: {"x.py": b"changed"}
                        if path.stem == "PositionController" else real(path))
    assert calibration.calibration_fingerprint() == before


@pytest.mark.parametrize("reference,stop", [({}, 2.6), (SINE, 2.5)], ids=["staircase", "sine"])
def test_self_sensing_loop_tracks_across_the_bistable_band(built, reference, stop):
    """RMS of d_ref - d after 0.5 s at most 5 % of the span (>= 2 mm, across the band), and at
    most 1.5x the sensor loop's plus 1.5x the loop's own sensing error (d_hat - d), which the
    self-sensing loop cannot see; the amplifier never clamps or over-ranges a measurement.
    (Measured: staircase 20.8 / 20.7 um, sine 8.1 / 3.6 um, the loop's sensing error 14.3 /
    14.5 um; with the former gains 64.4 / 28.7 um on the staircase, sensing error 28.6 um.)"""
    own = run(built, "ClosedLoop", stop, **reference)
    ref = run(built, "ClosedLoopSensor", stop, **reference)
    a, b = tracking_figures(own), tracking_figures(ref)
    assert a.span >= 2e-3
    d_ref = own["controller.d_ref"]
    assert d_ref.min() < sm.D_FOLD_UP - 0.3e-3 and d_ref.max() > sm.D_FOLD_DOWN + 0.3e-3
    assert a.rms_pct <= 5.0, a
    assert a.rms <= 1.5 * b.rms + 1.5 * a.sensing_rms, (a, b)
    for r in (own, ref):
        assert r["amplifier.clamped"].max() == 0.0
        assert r["amplifier.over_range"].max() == 0.0


def test_issue_17_target_self_sensing_within_1p5x_of_the_sensor_loop(built):
    """The closed loop's own criterion, as written: on the staircase across the bistable band the
    self-sensing loop's RMS is at most 1.5x the sensor loop's (measured 20.8 / 20.7 um, ratio
    1.00, 0.99-1.04 over noise seeds 1-4 and 104; the former gains: 64.4 / 28.7 um, ratio 2.2,
    their 500 Hz limit cycle through the estimator), and the sensor loop is no worse than with
    the former gains (28.7 um)."""
    a = tracking_figures(run(built, "ClosedLoop", 2.6))
    b = tracking_figures(run(built, "ClosedLoopSensor", 2.6))
    assert a.rms <= 1.5 * b.rms, (a, b)
    assert a.rms <= 1.2 * b.rms, (a, b)    # the margin the retuning left
    assert b.rms <= 28.7e-6, b


def test_loop_holds_positions_where_the_open_loop_jumps(built):
    """In the last 0.2 s of the holds at 3.2, 3.8 and 4.4 mm the true stroke sits within 40 um
    (1.7 % of the span) of the reference (measured: 5.6, 6.6, 9.1 um; spread 4.3-5.3 um RMS with
    the noise, 0.2-0.4 um without).  The voltage that holds
    3.8 mm lies between the fold voltages, where the open loop has two stable equilibria, on
    the lower and the upper branch, and 3.8 mm is more than 0.5 mm from either: left alone
    at that voltage the plant would settle on one of them."""
    r = run(built, "ClosedLoop", 2.6)
    p = resolve(PLANT, {})
    for start, level in zip(HOLDS[:3], (3.2e-3, 3.8e-3, 4.4e-3)):
        m = window(r, start + 0.3, start + 0.5)
        assert np.all(np.abs(r["controller.d_ref"][m] - level) < 1e-12)
        err = np.mean(r["controller.d_ref"][m] - r["plant.d"][m])
        assert abs(err) < 40e-6, (level, err)
        if level == 3.8e-3:
            v = float(np.mean(r["controller.v_ref"][m]))
            assert sm.V_FOLD_DOWN < v < sm.V_FOLD_UP, v
            d = float(np.mean(r["plant.d"][m]))
            lower, upper = static_stroke(p, v, 0.0), static_stroke(p, v, 6e-3)
            assert lower < sm.D_FOLD_UP and upper > sm.D_FOLD_DOWN
            assert lower + 0.5e-3 < d < upper - 0.5e-3, (lower, d, upper)


def test_no_sustained_oscillation(built):
    """Without measurement noise every hold settles: the stroke's spread in the hold's last
    0.2 s is below a third of the spread 0.1-0.2 s after the move (or below 2 um) and no spectral line above
    10 Hz exceeds 5 um (measured: 0.16-0.66 um); with the noise, whatever the loop passes on
    stays below 15 um (measured: 3.1-5.1 um; 4.1-11.4 um with the former gains, whose 500 Hz
    limit cycle through the estimator kept the command rate limited)."""
    quiet = run(built, "ClosedLoop", 2.6, **QUIET)
    noisy = run(built, "ClosedLoop", 2.6)
    for start in HOLDS:
        for r, bound in ((quiet, 5e-6), (noisy, 15e-6)):
            late = window(r, start + 0.3, start + 0.5)
            x = r["plant.d"][late] - np.mean(r["plant.d"][late])
            lines = np.abs(np.fft.rfft(x)) / x.size * 2
            f = np.fft.rfftfreq(x.size, 50e-6)
            assert lines[f >= 10.0].max() < bound, (start, lines[f >= 10.0].max())
        early = window(quiet, start + 0.1, start + 0.2)
        late = window(quiet, start + 0.3, start + 0.5)
        # (or within 2 um: at the 5 mm hold the loop has nearly settled 0.1 s after the move,
        # measured early spread 1.6 um, late 1.1 um)
        assert np.std(quiet["plant.d"][late]) < max(np.std(quiet["plant.d"][early]) / 3.0, 2e-6), start


# --------------------------------------------------------------------------- the masters
@pytest.mark.parametrize("name", sorted(CLOSED_LOOP))
def test_runner_and_cores_give_identical_numbers(built, name):
    path = built["ssp"] / f"{name}.ssp"
    fmi = run_ssp(path, stop_time=0.15)
    cores = run_system(path, stop_time=0.15)
    assert fmi.names == cores.names
    for sig in fmi.names:
        np.testing.assert_array_equal(fmi[sig], cores[sig], err_msg=sig)
    assert fmi["controller.engaged"][-1] == 1.0
    assert not any("clamped" in m[2] for m in fmi.meta["log"]), fmi.meta["log"]


@pytest.mark.parametrize("name", sorted(CLOSED_LOOP))
def test_stock_fmpy_master_gives_the_runners_numbers(built, name):
    """fmpy's simulate_ssp starts every connector at 0.0: the loop is built so that this does
    not matter (the controller's v_ref is 0 V at t0 and d_meas is not read before t_engage).
    Its time is accumulated (t += h), so the time-dependent sources (injection, reference)
    differ by round-off, which the loop carries on: compared to each signal's scale, as the
    libcosim comparison does."""
    from deasense.cosim.stock import run_stock
    path = built["ssp"] / f"{name}.ssp"
    ours = run_ssp(path, stop_time=0.1)
    stock = run_stock(path, 0.1, 5e-5, built["ssp"] / f"{name}.ssv")
    assert len(stock.time) == len(ours.time) - 1
    for sig in ours.names:
        a, b = stock[sig], ours[sig][1:]
        assert np.max(np.abs(a - b)) <= 1e-9 * max(np.max(np.abs(b)), 1e-30), sig


@pytest.mark.parametrize("name", sorted(CLOSED_LOOP))
def test_libcosim_gives_the_runners_numbers(built, name):
    pytest.importorskip("libcosimpy")
    from deasense.cosim.libcosim_host import run_libcosim
    path = built["ssp"] / f"{name}.ssp"
    theirs = run_libcosim(path, stop_time=0.1)
    ours = run_ssp(path, stop_time=0.1)
    assert theirs.names == ours.names
    for sig in ours.names:
        a, b = theirs[sig][1:], ours[sig][1:]
        scale = max(np.max(np.abs(b)), 1e-30)
        assert np.max(np.abs(a - b)) <= 1e-9 * scale, sig
    assert theirs["controller.engaged"][-1] == 1.0
