"""The paper's device (ssp/PaperDevice.ssv): the paper configuration reproduces the paper's
Table IV there, on noise seeds nothing was tuned on.

The device was tuned on the shipped seeds (calibration 1, validation 2-5) and spot-checked on
101-105, 201-205 and 301-305; this test uses 401-405 and 501-505 (the calibration run first,
then the four validation runs in Table IV order), and 401-405 for the best configuration.
Every calibration is refitted here on the device's own calibration run with the test's seed,
not read from the shipped file.
"""
import functools
from pathlib import Path

import pytest

from deasense.analysis import device
from deasense.analysis.accuracy import error_figures
from deasense.analysis.best import fit_calibration_for
from deasense.cosim.experiments import EXPERIMENTS, VALIDATION
from deasense.cosim.system import run_system

SEEDS = ((401, 402, 403, 404, 405), (501, 502, 503, 504, 505))


def test_device_file_holds_the_device_only_and_every_mechanism_is_off_by_default(built):
    from deasense.core.amplifier.amplifier import AmplifierCore
    from deasense.core.plant.plant import DEAPlantCore
    values = device.read_device()
    assert values and all(k.startswith(("plant.", "amplifier.")) for k in values)
    plant = {p.name: p.default for p in DEAPlantCore.PARAMETERS}
    for name in ("drift_c0", "drift_cs", "c_visco"):
        assert plant[name] == 0.0 and values[f"plant.{name}"] != 0.0
    amp = {p.name: p.default for p in AmplifierCore.PARAMETERS}
    assert values["amplifier.i_noise"] < amp["i_noise"] and values["amplifier.v_noise"] < amp["v_noise"]
    assert (built["ssp"] / "PaperDevice.ssv").read_bytes() == (
        device.projects.SOURCES / device.DEVICE_FILE).read_bytes()


def test_device_file_with_another_component_is_refused_in_one_line(tmp_path):
    bad = tmp_path / "dev.ssv"
    bad.write_text('<?xml version="1.0" encoding="UTF-8"?>\n<ssv:ParameterSet xmlns:ssv='
                   '"http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" '
                   'name="x"><ssv:Parameters><ssv:Parameter name="estimator.mu"><ssv:Real '
                   'value="0.5"/></ssv:Parameter></ssv:Parameters></ssv:ParameterSet>\n')
    with pytest.raises(device.DeviceError) as err:
        device.read_device(path=bad)
    message = str(err.value)
    assert "dev.ssv" in message and "estimator.mu" in message and "\n" not in message


@pytest.mark.parametrize("config", ["paper", "best"])
def test_shipped_device_calibrations_are_current_and_refit_to_the_same_values(built, config):
    assert device.calibration_state(config) == "current", (
        f"run `deasense calibrate --device paper --config {config}` and commit the file")
    shipped = device.read_calibration(config)
    assert all(k.startswith("estimator.") for k in shipped)
    calib, _ = fit_calibration_for({**device.read_device(), **device.config_of(config)},
                                   built["ssp"] / "Calibration.ssp")
    for k, v in calib.items():
        assert v == pytest.approx(shipped[k], rel=1e-9, abs=1e-15)
    name = device.SHIPPED[device.FILES[config]]
    assert (built["ssp"] / name).read_bytes() == (device.projects.SOURCES / device.FILES[config]).read_bytes()


@functools.lru_cache(maxsize=None)      # the paper configuration's rows serve two tests
def _table(ssp_dir, seeds, config="paper", drift=True):
    """Table IV rows on the paper device (``drift`` False: without its session drift) with
    ``config`` calibrated there on the calibration run with the first seed."""
    dev = device.read_device()
    if not drift:
        dev = {k: v for k, v in dev.items() if not k.startswith("plant.drift")}
    params = {**dev, **device.config_of(config)}
    calib, _ = fit_calibration_for({**params, "amplifier.seed": seeds[0]},
                                   Path(ssp_dir) / "Calibration.ssp")
    rows = {}
    for name, seed in zip(VALIDATION, seeds[1:]):
        e = error_figures(run_system(Path(ssp_dir) / f"{name}.ssp",
                                     parameters={**params, **calib, "amplifier.seed": seed}))
        rows[name] = {"mean": e.mean, "rms": e.rms, "peak": e.peak}
    return rows


@pytest.mark.parametrize("seeds", SEEDS, ids=lambda s: f"seeds{s[0]}")
def test_paper_configuration_reproduces_table_iv_on_the_paper_device(built, seeds):
    rows = _table(str(built["ssp"]), seeds)
    verdict = device.paper_criteria(rows, {n: EXPERIMENTS[n].paper_errors for n in VALIDATION})
    assert all(v["ok"] for v in verdict.values()), verdict


def test_table_command_on_the_paper_device(built, tmp_path, capsys):
    """`deasense table --device paper` prints Table IV on the device beside the paper's (the
    shipped calibration is current, so nothing is refitted) and writes it whole."""
    from deasense.cli import main
    assert main(["table", "--device", "paper", "--master", "cores", "--no-noise-free", "--jobs", "2",
                 "--quiet", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "on the paper device" in out and "-0.66 / 1.40 / 1.86" in out
    assert "running the calibration experiment" not in out
    text = (tmp_path / "table_paper_device" / "table_iv.txt").read_text()
    assert "Sinewave at 0.5 Hz" in text and "PaperDeviceCalibration.ssv" in text


def test_write_calibration_writes_a_parameter_set_with_its_fingerprint(built, tmp_path):
    from deasense.cosim import ssp as sspfile
    path, values = device.write_calibration("paper", path=tmp_path / "cal.ssv")
    text = path.read_text()
    assert f"fingerprint: {device.fingerprint('paper')}" in text
    assert dict(sspfile.read_ssv(path)) == values == device.read_calibration("paper")


def test_best_configuration_on_the_paper_device(built):
    """PaperDeviceBest's configuration, calibrated here, against the paper configuration on the
    test's first seed set (nothing was tuned on it): at most half the paper configuration's
    peak and RMS on every run.  On the device without its session drift the drift tracker
    finds nothing to correct, and the target holds there too."""
    seeds = SEEDS[0]
    paper = _table(str(built["ssp"]), seeds)
    best = _table(str(built["ssp"]), seeds, "best")
    nodrift = _table(str(built["ssp"]), seeds, "best", drift=False)
    ratio = lambda rows, n: (abs(rows[n]["peak"]) / abs(paper[n]["peak"]),   # noqa: E731
                             rows[n]["rms"] / paper[n]["rms"])
    on_device = {n: ratio(best, n) for n in VALIDATION}
    assert all(max(r) <= 0.5 for r in on_device.values()), on_device
    without_drift = {n: ratio(nodrift, n) for n in VALIDATION}
    assert all(max(r) <= 0.5 for r in without_drift.values()), without_drift
