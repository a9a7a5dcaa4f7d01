"""End-to-end: the SSP through fmpy, against the in-process cores, the stock master and physics."""
from __future__ import annotations

import numpy as np
import pytest

from deasense.analysis.accuracy import error_figures
from deasense.cosim.experiments import DEFAULT, EXPERIMENTS
from deasense.cosim.runner import run_ssp
from deasense.cosim.ssp import read_ssp
from deasense.cosim.stock import run_stock
from deasense.cosim.system import run_system


def test_every_ssp_validates_and_binds_at_component_level(built):
    from fmpy.ssp.ssd import read_ssd
    for name in list(EXPERIMENTS) + ["DEASelfSensing"]:
        path = built["ssp"] / f"{name}.ssp"
        read_ssd(str(path), validate=True)
        s = read_ssp(path)
        assert set(s.components) == {"amplifier", "plant", "estimator"}
        assert s.experiment.step_size == pytest.approx(50e-6)
        assert s.experiment.stop_time > 0
        est = s.components["estimator"].parameters
        assert est["model"] == 2 and est["mu"] == 0.7 and est["tau_f"] == 250e-6
        assert s.components["amplifier"].parameters, "experiment parameters must be bound"
        inputs = {(c, con.name) for c, comp in s.components.items() for con in comp.connectors
                  if con.kind == "input"}
        assert inputs == {(b, bc) for _, _, b, bc in s.connections}


def test_runner_and_in_process_cores_give_identical_numbers(built):
    """The FMU adapters add nothing: every recorded signal is bit-identical."""
    path = built["ssp"] / f"{DEFAULT}.ssp"
    fmi = run_ssp(path, stop_time=0.3)
    ref = run_system(path, stop_time=0.3)
    assert fmi.names == ref.names
    np.testing.assert_array_equal(fmi.time, ref.time)
    for name in fmi.names:
        np.testing.assert_array_equal(fmi[name], ref[name], err_msg=name)


def test_stock_simulate_ssp_gives_the_runners_numbers(built):
    """The documented stock call (flat .ssv, 50 us) reproduces the runner's run."""
    path = built["ssp"] / f"{DEFAULT}.ssp"
    ours = run_ssp(path, stop_time=0.1)
    stock = run_stock(path, 0.1, 5e-5, built["ssp"] / f"{DEFAULT}.ssv")
    assert len(stock.time) == len(ours.time) - 1
    np.testing.assert_allclose(stock.time, ours.time[1:], rtol=0, atol=1e-12)
    for name in ours.names:
        # dv_out = (u - v_out) / tau cancels at the sine's peaks, where the two masters' time
        # points (t0 + k h against an accumulated sum) differ by round-off: compare it on its scale
        atol = 1e-11 * np.max(np.abs(ours[name])) if name == "amplifier.dv_out" else 1e-18
        np.testing.assert_allclose(stock[name], ours[name][1:], rtol=1e-9, atol=atol, err_msg=name)


def test_self_sensed_stroke_tracks_the_plant(built):
    """Up to the first maximum of the 0.5 Hz sine and back, with the default noise
    (measured: RMS 0.45 %, peak 1.60 % of the 3.27 mm stroke; the membrane now snaps up within
    the first rise, with the continuous drive)."""
    result = run_ssp(built["ssp"] / "Sine0p5Hz.ssp", stop_time=1.5)
    e = error_figures(result)
    assert e.stroke > 2.5e-3
    assert abs(e.mean) < 0.3 and e.rms < 0.8 and abs(e.peak) < 2.5, e


def test_without_measurement_noise_the_error_is_calibration_and_delay_only(built):
    """Noise off: what is left is the cubic calibration's residual and the filter delay
    (measured: RMS 0.22 %, peak 0.77 %)."""
    result = run_ssp(built["ssp"] / "Sine0p5Hz.ssp", stop_time=2.5,
                     parameters={"amplifier.v_noise": 0.0, "amplifier.i_noise": 0.0})
    e = error_figures(result)
    assert e.rms < 0.4 and abs(e.peak) < 1.0, e


def test_plant_stroke_converges_with_the_communication_step(built):
    """Halving the step (25 us, estimator T_s along) with the membrane moving (5 Hz sine,
    1.0 mm in 0.4 s).  Same-time difference: measured 6.8e-4 of the stroke, almost all of it
    the 25 us of extra first-order-hold latency at 50 us; compared 25 us apart: 7.8e-5."""
    path = built["ssp"] / "Sine0p5Hz.ssp"
    fast = {"amplifier.sine_freq": 5.0}
    a = run_ssp(path, stop_time=0.4, parameters=fast)
    b = run_ssp(path, stop_time=0.4, step_size=25e-6, parameters=dict(fast, **{"estimator.T_s": 25e-6}))
    da = a["plant.d"]
    stroke = np.ptp(da)
    assert stroke > 0.9e-3
    assert np.max(np.abs(da - b["plant.d"][::2])) < 1e-3 * stroke
    assert np.max(np.abs(da[1:] - b["plant.d"][1::2][:da.size - 1])) < 2e-4 * stroke


def test_several_systems_side_by_side_in_one_process(built):
    """Three systems (two SSPs, one of them twice with another seed) interleaved step by step
    in one process give exactly the numbers of each run alone."""
    from deasense.cosim.runner import CoSimulation
    specs = [("Sine0p5Hz", {}), ("SquareWave", {}), ("Sine0p5Hz", {"amplifier.seed": 11})]
    alone = [run_ssp(built["ssp"] / f"{n}.ssp", stop_time=0.1, parameters=p) for n, p in specs]
    sims = [CoSimulation(built["ssp"] / f"{n}.ssp", stop_time=0.1, parameters=p) for n, p in specs]
    try:
        while not all(s.done for s in sims):
            for s in sims:
                s.advance(7)
        together = [s.result() for s in sims]
    finally:
        for s in sims:
            s.close()
    for a, b in zip(alone, together):
        for name in a.names:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert not np.array_equal(together[0]["amplifier.i_meas"], together[2]["amplifier.i_meas"])


def test_shipped_calibration_is_current():
    """The shipped calibration.ssv was produced by `deasense calibrate` from the current cores
    and calibration run (its fingerprint), not typed in or left stale."""
    from deasense.analysis.calibration import calibration_state
    from deasense.cosim.project import SOURCES
    calibration = SOURCES / "calibration.ssv"
    assert calibration.exists()
    text = calibration.read_text()
    assert "Written by `deasense calibrate`" in text
    assert calibration_state() == "current", "run `make calibrate` and commit calibration.ssv"


# Table IV on the full runs, the shipped calibration, the in-process cores (bit-identical to the
# FMUs, test_fmu_run_equals_the_same_system_without_fmi).  Measured (default noise | noise off),
# continuous drive and silicone-strength membrane: peaks 2.13 | 0.77, 2.33 | 0.98,
# 2.51 | 1.37, 1.82 | 0.82 %; RMS 0.45 | 0.24, 0.48 | 0.31, 0.63 | 0.52, 0.41 | 0.21 %.  The
# 0-10 Hz sweep now swings through the NBS up to 7 Hz (with the elastic membrane it stayed in the upper
# well after 4 s), so the filter chain's delay during the fast snaps weighs more.  Other seeds
# move the noisy peaks (docs/ARCHITECTURE.md), the noise-free ones not at all.
@pytest.mark.parametrize("name", ["Sine0p5Hz", "Sweep0to2Hz", "Sweep0to10Hz", "SquareWave"])
def test_table_iv_of_the_full_validation_runs(built, name):
    noisy = error_figures(run_system(built["ssp"] / f"{name}.ssp"))
    assert abs(noisy.peak) < 2.8 and noisy.rms < 0.75 and abs(noisy.mean) < 0.3, noisy
    quiet = error_figures(run_system(built["ssp"] / f"{name}.ssp",
                                     parameters={"amplifier.v_noise": 0.0, "amplifier.i_noise": 0.0}))
    assert abs(quiet.peak) < 1.6 and quiet.rms < 0.6, quiet
