"""The best configuration (ssp/Best.ssv) against the paper's, on noise seeds that
nothing was tuned on.

Tuning used the calibration run (amplifier.seed 1) and the 0-10 Hz sweep with its shipped
seed (4) only (docs/BEST.md).  Here the four validation runs, full length, on the cores
master (bit-identical to the FMUs), with seeds 701 and 702, for both configurations: they
were first run after the stroke observer's configuration was frozen (301/302 and 401/402 had
reported the configurations before it, and 301, 302, 401 and 402 were looked at, not tuned
on, while the observer was prototyped).

Measured (docs/BEST.md, `python studies/best_configuration.py --compare 701 702`), best / paper:

    run            seed 701: peak  RMS     seed 702: peak  RMS
    Sine0p5Hz                0.20  0.12              0.22  0.12
    Sweep0to2Hz              0.21  0.15              0.24  0.15
    Sweep0to10Hz             0.19  0.19              0.19  0.19
    SquareWave               0.22  0.08              0.20  0.07

The targets, peak <= 0.5 and the RMS no worse on every run, hold with room; on seeds 301,
302, 401 and 402 the peaks are 0.17-0.29 and the RMS 0.07-0.19 of the paper's.  The bounds
below are the measured ratios plus a modest margin, so a change that loses the gains fails
here, and the peak target itself is asserted on every run.
"""
import pytest

from deasense.analysis.accuracy import error_figures
from deasense.cosim.system import run_system

SEEDS = (701, 702)

#: per run: (largest peak ratio, largest RMS ratio) measured over SEEDS, best / paper
BEST_RATIOS = {
    "Sine0p5Hz": (0.22, 0.12),
    "Sweep0to2Hz": (0.24, 0.15),
    "Sweep0to10Hz": (0.19, 0.19),
    "SquareWave": (0.22, 0.08),
}
#: the best configuration's target: at most half the paper configuration's peak on every run
PEAK_TARGET = 0.5
PEAK_MARGIN = 0.05
RMS_MARGIN = 0.02


def test_shipped_best_configuration_is_current(built):
    """The shipped best.ssv was written by the command from the current cores, the calibration
    run and CONFIG (its fingerprint), and ssp/Best.ssv is its copy."""
    from deasense.analysis.best import CONFIG, best_state, read_best
    from deasense.cosim.project import SOURCES
    src = SOURCES / "best.ssv"
    assert "Written by deasense.analysis.best.write_best" in src.read_text()
    assert best_state() == "current", "run `deasense calibrate --config best` and commit best.ssv"
    assert (built["ssp"] / "Best.ssv").read_bytes() == src.read_bytes()
    values = read_best()
    assert all(k.startswith("estimator.") for k in values)
    assert {k: values[k] for k in CONFIG} == CONFIG


def test_best_calibration_is_fitted_on_the_calibration_run(built):
    """Refitting on the calibration run gives the shipped values (nothing else was fitted)."""
    from deasense.analysis.best import (CALIBRATION_KEYS, CONFIG, OBSERVER_KEYS,
                                        fit_calibration_for, read_best)
    from deasense.core.plant.plant import DEAPlantCore
    shipped = read_best()
    calib, summary = fit_calibration_for(CONFIG, built["ssp"] / "Calibration.ssp")
    for k in CALIBRATION_KEYS + OBSERVER_KEYS:
        assert calib[f"estimator.{k}"] == pytest.approx(shipped[f"estimator.{k}"], rel=1e-9, abs=1e-15)
    # the stroke observer's mechanics are the plant's: its moving mass, damping and the film's
    # relaxation time, identified from the laser's stroke and the measured voltage alone
    plant = {q.name: q.default for q in DEAPlantCore.PARAMETERS}
    assert shipped["estimator.obs_m"] == pytest.approx(plant["mass"], rel=0.02)
    assert shipped["estimator.obs_c"] == pytest.approx(plant["damping"], rel=0.02)
    assert shipped["estimator.obs_tau_v"] == pytest.approx(plant["tau_v"], rel=0.02)
    # the physics map: a1 is the cone's w = 5 mm (measured 5.001 mm: the charge path's C is
    # unbiased, so c_ref is the flat membrane's C0 and nothing else bends the map)
    assert shipped["estimator.calib_a1"] == pytest.approx(5e-3, rel=0.01)
    assert summary["rms_um"] < 6.0      # measured 5.27 um; the paper's configuration: 14.66 um


def test_best_ssv_applies_to_every_validation_ssp(built):
    from deasense.cli.overrides import check_overrides
    from deasense.cosim import ssp as sspfile
    from deasense.cosim.experiments import VALIDATION
    from deasense.analysis.best import read_best
    for name in VALIDATION:
        structure = sspfile.read_ssp(built["ssp"] / f"{name}.ssp")
        assert check_overrides(structure, read_best(), source="Best.ssv")


@pytest.mark.parametrize("name", list(BEST_RATIOS))
def test_best_against_the_paper_configuration_on_fresh_seeds(built, name):
    from deasense.analysis.best import read_best
    best = read_best()
    ssp = built["ssp"] / f"{name}.ssp"
    peak_bound, rms_bound = BEST_RATIOS[name]
    for seed in SEEDS:
        paper = error_figures(run_system(ssp, parameters={"amplifier.seed": seed}))
        ours = error_figures(run_system(ssp, parameters={**best, "amplifier.seed": seed}))
        peak = abs(ours.peak) / abs(paper.peak)
        rms = ours.rms / paper.rms
        assert rms <= rms_bound + RMS_MARGIN and rms < 1.0, (seed, paper, ours)
        assert peak <= min(peak_bound + PEAK_MARGIN, PEAK_TARGET), (seed, paper, ours)
        assert abs(ours.mean) < 0.3, ours
