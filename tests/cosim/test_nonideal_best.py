"""The best configuration of each single non-ideality's device (``NONIDEAL_BEST`` of
``deasense reproduce``) is not worse than the paper configuration there, on any run, in peak
and in RMS.

Each configuration is calibrated here on that device's calibration run with the test's seed
(not read from a file); the options were chosen on the shipped seeds and the channel matching's
5 us is the current channel's time constant, so seeds 601-605 (calibration first, then the
four validation runs in Table IV order) are fresh.
"""
import pytest

from deasense.analysis.accuracy import error_figures
from deasense.analysis.best import CHAIN_CONFIG
from deasense.analysis.best import fit_calibration_for
from deasense.analysis.reproduce import NONIDEAL, NONIDEAL_BEST
from deasense.cosim.experiments import VALIDATION
from deasense.cosim.system import run_system

SEEDS = (601, 602, 603, 604, 605)


def _table(built, common, vonly, config):
    calib, _ = fit_calibration_for({**common, **config, "amplifier.seed": SEEDS[0]},
                                   built["ssp"] / "Calibration.ssp")
    rows = {}
    for name, seed in zip(VALIDATION, SEEDS[1:]):
        e = error_figures(run_system(built["ssp"] / f"{name}.ssp", parameters={
            **common, **vonly, **config, **calib, "amplifier.seed": seed}))
        rows[name] = (abs(e.peak), e.rms)
    return rows


@pytest.mark.parametrize("key", sorted(NONIDEAL))
def test_best_of_each_nonideal_device_is_not_worse_than_the_paper_configuration(built, key):
    _, common, vonly = NONIDEAL[key]
    paper = _table(built, common, vonly, {})
    best = _table(built, common, vonly, {**CHAIN_CONFIG, **NONIDEAL_BEST[key]})
    ratios = {n: (best[n][0] / paper[n][0], best[n][1] / paper[n][1]) for n in VALIDATION}
    assert all(pk <= 1.0 and rms <= 1.0 for pk, rms in ratios.values()), ratios
