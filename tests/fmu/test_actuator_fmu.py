"""fmus/SelfSensingActuator.fmu (FMI 2 with the project's native binary, and FMI 3) and
fmus/SpringLoad.fmu: clean model descriptions whose part parameters carry the part FMUs' own
declarations, the three-FMU SSP's numbers at a 1 ms step, the status rules of the other FMUs,
FMU states, and fmusim (a C host without Python in the process) equal to fmpy."""
from __future__ import annotations

import csv
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from native_host import AWKWARD, ERROR, FMUSIM, OK, Host

from deasense.cosim import ssp as sspfile
from deasense.fmu.table import BY_NAME

ROOT = Path(__file__).resolve().parents[2]
RUN = "Sine0p5Hz"
H = 1e-3
OUTPUTS = {"d": "plant.d", "velocity": "plant.velocity", "d_hat": "estimator.d_hat",
           "C_hat": "estimator.C_hat", "excited": "estimator.excited", "v_out": "amplifier.v_out",
           "v_meas": "amplifier.v_meas", "i_meas": "amplifier.i_meas",
           "clamped": "amplifier.clamped"}
DISCARD = 2


@pytest.fixture(scope="module")
def fmus(built):
    return {"fmi2": built["fmus"]["SelfSensingActuator"],
            "fmi3": built["fmus"]["SelfSensingActuator"].parent / "fmi3" / "SelfSensingActuator.fmu",
            "load2": built["fmus"]["SpringLoad"],
            "load3": built["fmus"]["SpringLoad"].parent / "fmi3" / "SpringLoad.fmu"}


@pytest.fixture
def folder(tmp_path):
    f = tmp_path / AWKWARD
    f.mkdir()
    return f


def run_values():
    return sspfile.read_ssv(ROOT / "ssp" / f"{RUN}.ssv")


@pytest.mark.parametrize("key", ["fmi2", "fmi3", "load2", "load3"])
def test_fmpy_validate_is_clean(fmus, key):
    if not fmus[key].exists():
        pytest.skip("FMI 3 builds not present (build_fmus.py --no-fmi3)")
    assert validate_fmu(str(fmus[key])) == []


def test_part_parameters_are_declared_as_in_the_part_fmus(fmus, built):
    mine = {v.name: v for v in read_model_description(str(fmus["fmi2"])).modelVariables}
    spec = BY_NAME["SelfSensingActuator"]
    seen = 0
    for comp in spec.parts:
        part = read_model_description(str(built["fmus"][next(
            s.name for s in BY_NAME.values() if s.component == comp)]))
        for v in part.modelVariables:
            if v.causality != "parameter":
                continue
            w = mine[f"{comp}.{v.name}"]
            assert (w.type, w.causality, w.variability, w.start, w.unit, w.min, w.max,
                    w.description) == (v.type, v.causality, v.variability, v.start, v.unit,
                                       v.min, v.max, v.description), w.name
            seen += 1
    assert seen > 100
    assert "positive out of plane" in mine["F_ext"].description and mine["F_ext"].unit == "N"
    assert mine["h_int"].start == "5e-05" and mine["h_int"].variability == "fixed"
    assert {"v_ref", "F_ext"} == {n for n, v in mine.items() if v.causality == "input"}
    assert set(OUTPUTS) <= {n for n, v in mine.items() if v.causality == "output"}


@pytest.mark.parametrize("key", ["fmi2", "fmi3"])
def test_at_1_ms_in_fmpy_it_gives_the_three_fmu_ssp_at_50_us_bit_for_bit(fmus, built, key):
    from deasense.cosim.runner import run_ssp
    from deasense.fmu.native.compile import has_native_binary
    if not fmus[key].exists():
        pytest.skip("FMI 3 builds not present (build_fmus.py --no-fmi3)")
    if key == "fmi2":
        assert has_native_binary(fmus[key])
    stop = 0.2
    ref = run_ssp(built["ssp"] / f"{RUN}.ssp", stop_time=stop,
                  record=["plant.velocity", "amplifier.clamped"])
    res = simulate_fmu(str(fmus[key]), start_time=0.0, stop_time=stop, step_size=H,
                       output_interval=H, start_values=run_values(), output=list(OUTPUTS),
                       fmi_type="CoSimulation")
    assert len(res) == int(round(stop / H)) + 1
    for name, full in OUTPUTS.items():
        assert np.array_equal(res[name], ref[full][::20]), name
    assert np.ptp(res["d"]) > 1e-5 and np.ptp(res["C_hat"]) > 0


def _host(fmus, folder, name="inst"):
    h = Host(fmus["fmi2"], folder / name, name)
    assert h.init(**{k: v for k, v in run_values().items()}) == OK
    return h


def _steps(h, k0, k1, **inputs):
    statuses = []
    for k in range(k0, k1):
        for name, value in inputs.items():
            h.set(name, value)
        statuses.append(h.call("doStep", k * H, H))
    return statuses


@pytest.mark.parametrize("name", ["F_ext", "v_ref"])
def test_a_non_finite_input_is_fmi2error_with_a_message_and_loses_nothing(fmus, folder, name):
    a, b = _host(fmus, folder, "under_test"), _host(fmus, folder, "reference")
    try:
        outs = list(OUTPUTS)
        assert _steps(a, 0, 10) == [OK] * 10 and _steps(b, 0, 10) == [OK] * 10
        n = len(a.messages)
        a.set(name, float("nan"))
        assert a.call("doStep", 10 * H, H) == ERROR
        assert any(f"input {name} = nan" in m for m in a.errors_since(n)), a.messages
        assert a.get(*outs) == b.get(*outs)
        a.set(name, 0.0)  # the host corrects the input and repeats the step
        assert _steps(a, 10, 20) == [OK] * 10 and _steps(b, 10, 20) == [OK] * 10
        assert a.get(*outs) == b.get(*outs)
    finally:
        a.close()
        b.close()


def test_a_step_that_is_no_whole_multiple_of_h_int_is_fmi2error_naming_both(fmus, folder):
    h = _host(fmus, folder)
    try:
        assert _steps(h, 0, 3) == [OK] * 3
        n = len(h.messages)
        assert h.call("doStep", 3 * H, 0.00123) == ERROR
        text = " ".join(h.errors_since(n))
        assert "h = 0.00123 s" in text and "h_int = 5e-05 s" in text, text
        assert h.call("doStep", 3 * H, 2 * H) == OK  # a multiple goes on
    finally:
        h.close()


def test_fmu_state_get_set_and_serialize_restore_exactly(fmus, folder):
    h = _host(fmus, folder)
    try:
        outs = list(OUTPUTS)
        _steps(h, 0, 50, F_ext=0.005)
        state = h.fmu.getFMUstate()
        blob = h.fmu.serializeFMUstate(state)
        _steps(h, 50, 80, F_ext=-0.01)
        first = h.get(*outs)
        h.fmu.setFMUstate(state)
        _steps(h, 50, 80, F_ext=-0.01)
        assert h.get(*outs) == first
        h.fmu.setFMUstate(h.fmu.deSerializeFMUstate(blob))
        _steps(h, 50, 80, F_ext=-0.01)
        assert h.get(*outs) == first
        h.fmu.freeFMUstate(state)
    finally:
        h.close()


def test_a_force_step_through_f_ext_moves_d_and_d_hat_follows(fmus, folder):
    """Two instances on the same sine; from 1.5 s one gets +20 mN out of plane.  The force
    moves its stroke, and the change of its self-sensed stroke follows the true change."""
    loaded, free = _host(fmus, folder, "loaded"), _host(fmus, folder, "free")
    try:
        assert _steps(loaded, 0, 1500) == [OK] * 1500 and _steps(free, 0, 1500) == [OK] * 1500
        moved, missed = [], []
        for k in range(1500, 2000):
            assert _steps(loaded, k, k + 1, F_ext=0.02) == [OK] and _steps(free, k, k + 1) == [OK]
            (d, d_hat), (d_free, d_hat_free) = loaded.get("d", "d_hat"), free.get("d", "d_hat")
            moved.append(d - d_free)
            missed.append((d_hat - d_hat_free) - (d - d_free))
        moved, missed = np.array(moved[-100:]), np.array(missed[-100:])
        assert moved.mean() > 2e-4  # the force pushes the frame out of plane
        # the sensed change misses the true one by a tenth of it at most (the unloaded run's
        # self-sensing error over this sine: RMS 15 um, peak 47 um)
        assert np.sqrt(np.mean(missed ** 2)) < 0.1 * moved.mean()
    finally:
        loaded.close()
        free.close()


@pytest.mark.skipif(not FMUSIM.exists(), reason="../shared/tools/fmusim is absent (a user's clone)")
def test_fmusim_runs_the_actuator_like_fmpy_to_the_last_digit(fmus, folder):
    fmu = folder / "SelfSensingActuator.fmu"
    fmu.write_bytes(fmus["fmi2"].read_bytes())
    values = run_values()
    args = []
    for name, value in values.items():
        args += ["--start-value", name, repr(value)]
    env = {"PATH": "/usr/bin:/bin", "HOME": str(folder)}
    proc = subprocess.run([str(FMUSIM), "--interface-type", "cs", "--stop-time", "0.1",
                           "--output-interval", repr(H), *args, "--output-file", "out.csv",
                           str(fmu)], cwd=folder, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    ref = simulate_fmu(str(fmus["fmi2"]), stop_time=0.1, step_size=H, output_interval=H,
                       start_values=values)
    with open(folder / "out.csv", newline="") as f:
        rows = list(csv.reader(f))
    head, rows = rows[0], rows[1:]
    assert len(rows) == len(ref) == 101 and set(OUTPUTS) <= set(head)
    for j, col in enumerate(head):
        mine = [float(r[j]) for r in rows]
        # fmusim prints %.16g: fmpy's doubles printed the same way must give the same numbers
        assert mine == [float(f"{x:.16g}") for x in ref[col]], col
    assert np.ptp([float(r[head.index("d")]) for r in rows]) > 0


@pytest.mark.parametrize("key", ["load2", "load3"])
def test_the_spring_load_fmu_computes_the_force_as_its_core(fmus, key):
    from deasense.core.load import SpringLoadCore
    if not fmus[key].exists():
        pytest.skip("FMI 3 builds not present (build_fmus.py --no-fmi3)")
    params = {"preload": 0.01, "stiffness": 40.0, "d_0": 3.8e-3, "damping": 0.3}
    t = np.arange(0, 21) * H
    rows = np.array([(tk, 3e-3 + 1e-3 * math.sin(20 * tk), 0.02 * math.cos(20 * tk)) for tk in t],
                    dtype=[("time", float), ("d", float), ("velocity", float)])
    res = simulate_fmu(str(fmus[key]), stop_time=0.02, step_size=H, output_interval=H,
                       start_values=params, input=rows, output=["F"])
    core = SpringLoadCore(**params)
    expected = [core.F]
    for k in range(20):
        core.step(k * H, H, rows["d"][k], rows["velocity"][k])
        expected.append(core.F)
    np.testing.assert_allclose(res["F"], expected, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("bad", [{"F_ext": float("nan")}, {"v_ref": float("inf")}, {"step": 0.00123}])
def test_fmi3_refuses_a_non_finite_input_or_a_bad_step_with_an_error_message(fmus, bad):
    """FMI 3: the step is refused (fmi3Discard from pythonfmu3's binary, fmi3Error from a
    native one) with an error-category message, and nothing changed: the host may go on."""
    fmi3 = pytest.importorskip("fmpy.fmi3")
    from fmpy import extract
    from fmpy.fmi1 import FMICallException
    if not fmus["fmi3"].exists():
        pytest.skip("FMI 3 builds not present (build_fmus.py --no-fmi3)")
    md = read_model_description(str(fmus["fmi3"]))
    vr = {v.name: v for v in md.modelVariables}
    messages = []

    def log(env, status, category, message):
        messages.append((status, message.decode()))

    unzipped = extract(str(fmus["fmi3"]))
    fmu = fmi3.FMU3Slave(guid=md.guid, unzipDirectory=unzipped,
                         modelIdentifier=md.coSimulation.modelIdentifier, instanceName="inst")
    fmu.instantiate(loggingOn=True, logMessage=log)
    try:
        for name, value in run_values().items():
            if vr[name].type == "Int32":
                fmu.setInt32([vr[name].valueReference], [int(value)])
            else:
                fmu.setFloat64([vr[name].valueReference], [float(value)])
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        outs = [vr[n].valueReference for n in OUTPUTS]
        for k in range(5):
            fmu.doStep(k * H, H)
        before = fmu.getFloat64(outs)
        h = bad.pop("step", H)
        for name, value in bad.items():
            fmu.setFloat64([vr[name].valueReference], [value])
        with pytest.raises(FMICallException) as exc:
            fmu.doStep(5 * H, h)
        assert exc.value.status in (DISCARD, ERROR)
        expected = f"input {next(iter(bad))} = " if bad else "h_int = 5e-05 s"
        assert any(s == ERROR and expected in m for s, m in messages), messages
        assert fmu.getFloat64(outs) == before
        for name in bad:
            fmu.setFloat64([vr[name].valueReference], [0.0])
        fmu.doStep(5 * H, H)  # corrected, the step goes on
    finally:
        fmu.terminate()
        fmu.freeInstance()
