"""Physics and error paths checked through the FMUs themselves, driven by fmpy at 50 us."""
from __future__ import annotations

import math

import numpy as np
import pytest

import plant_reference as ref
from fmu_driver import FMUDriver

H = 50e-6


def test_plant_fmu_current_matches_solve_ivp(built):
    """The FMU at the 50 us communication step against a solve_ivp (rtol 1e-10)
    integration of the same equations: 0.1 s of 300 V + 100 V at 1 kHz, membrane moving."""
    from deasense.core.plant.plant import DEAPlantCore
    core = DEAPlantCore()
    core.initialize(0.0)
    st0 = (core._q, core._d, core._vel, core._ev)
    k = np.arange(2000)
    u = 300.0 + 100.0 * np.sin(2 * np.pi * 1000.0 * k * H)
    fmu = FMUDriver(built["fmus"]["DEAPlant"])
    try:
        i = np.empty(k.size)
        d = np.empty(k.size)
        for j in k:
            fmu.step(j * H, H, v=float(u[j]))
            i[j], d[j] = fmu.get("i", "d")
    finally:
        fmu.close()
    r, _ = ref.simulate(core.params, u, H, st0, 0.0)
    assert np.ptp(r[:, 1]) > 5e-6                               # the membrane moves
    rms = np.sqrt(np.mean((i - r[:, 0]) ** 2) / np.mean(r[:, 0] ** 2))
    assert rms < 1e-3 and rms < 1e-5                            # issue: 0.1 %; measured ~2.5e-7


def test_plant_fmu_breakdown_is_an_error_naming_field_and_time(built):
    """Ramp the voltage into a film with a 20 MV/m breakdown strength: the step that would
    exceed it is refused, with the field and the time in the message, and nothing is lost."""
    from fmpy.fmi1 import FMICallException
    fmu = FMUDriver(built["fmus"]["DEAPlant"], parameters={"E_bd": 20e6})
    try:
        refused_at = None
        for j in range(400):
            try:
                fmu.step(j * H, H, v=10.0 * j)
            except FMICallException:
                refused_at = j
                break
        assert refused_at is not None
        msg = [m for _, m in fmu.messages if "field" in m.lower()]
        assert msg and "MV/m" in msg[-1] and f"t = {(refused_at + 1) * H:.9g} s" in msg[-1], msg
        # the state is the one before the refused step: a lower voltage continues the run
        fmu.step(refused_at * H, H, v=10.0 * (refused_at - 20))
        assert fmu.get("v_dea") == 10.0 * (refused_at - 20)
    finally:
        fmu.close()


def test_amplifier_fmu_logs_clamping_once_per_episode(built):
    fmu = FMUDriver(built["fmus"]["Amplifier"], parameters={"waveform": 1, "v_const": 2480.0})
    flags = []
    try:
        for j in range(400):
            fmu.step(j * H, H, v_load=0.0, i_load=0.0)
            flags.append(fmu.get("clamped"))
        clamped = [m for s, m in fmu.messages if "clamp" in m.lower()]
    finally:
        fmu.close()
    # 2480 V + 100 V injection exceeds v_max = 2500 V at every crest: 19 episodes in 20 ms
    # (the amplifier is switched on at 0 V and reaches the level during the first period);
    # one warning per episode (counted on the `clamped` output), not one per clamped step
    episodes = sum(1 for a, b in zip([0.0] + flags, flags) if b == 1.0 and a == 0.0)
    assert episodes == 19 and sum(flags) > 2 * episodes
    assert len(clamped) == episodes, clamped


def test_cli_reports_bad_parameters_clearly(built, tmp_path, capsys):
    from deasense.cli import main
    rc = main(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--stop-time", "0.01",
               "--set", "estimator.mu=2", "--out", str(tmp_path), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1 and "mu" in err and "maximum" in err, err


@pytest.mark.parametrize("argv,needle", [
    (["--stop-time", "0.00012"], "whole number"),
    (["--set", "plant.nope=1"], "no variable 'nope'"),
])
def test_cli_rejects_bad_runs_with_a_message(built, tmp_path, capsys, argv, needle):
    from deasense.cli import main
    rc = main(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--out", str(tmp_path), "--quiet"] + argv)
    assert rc == 1 and needle in capsys.readouterr().err


def test_cli_rejects_a_bare_ssd(built, tmp_path, capsys):
    from deasense.cli import main
    from deasense.cosim.project import SOURCES
    rc = main(["run", str(SOURCES / "DEASelfSensing.ssd"), "--out", str(tmp_path)])
    assert rc == 1 and "not an .ssp archive" in capsys.readouterr().err


def test_stock_results_carry_what_the_reports_need(built, tmp_path):
    from deasense.analysis.calibration import calibration_check as _calibration_check
    from deasense.cosim.stock import run_stock
    r = run_stock(built["ssp"] / "Sine0p5Hz.ssp", 0.2, 5e-5, built["ssp"] / "Sine0p5Hz.ssv")
    assert r.meta["steps"] == 4000 and r.meta["step_size"] == 5e-5
    assert r.meta["parameters"]["estimator"]["mu"] == 0.7
    assert _calibration_check(r, tmp_path / "c.png").stat().st_size > 1000
