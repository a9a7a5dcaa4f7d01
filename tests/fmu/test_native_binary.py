"""The FMUs' own binary (src/deasense/fmu/native/) through fmpy's FMU2Slave and FMU3Slave
with loggingOn=False: each status rule for both FMI versions (status, message received,
instance usable and unchanged afterwards), FMU states, resource URIs, instantiation
failures, and the fallback to pythonfmu's / pythonfmu3's binary without a compiler.
What only FMI 3 has (its resource paths, the start time of fmi3EnterInitializationMode,
fmi3DoStep's outputs) is in test_fmi3_native.py.

Every instance is extracted into a folder whose name needs percent-encoding in a URI (and
holds a literal '%20', which an FMI 3 path must keep)."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from native_host import (AWKWARD, ERROR, FATAL, LAST_SUCCESSFUL_TIME, OK, TERMINATED, WARNING,
                         Host, Host3, dll_instantiate, extract, fmi, fmus, fmus3,
                         serialized_state)

H = 50e-6
NAMES = ("DEAPlant", "Amplifier", "SelfSensingEstimator", "PositionController")
# inputs per step k (every FMU moves: voltage step, sensing sine, RC data)
INPUTS = {
    "DEAPlant": lambda k: {"v": 1500.0, "d_in": 0.0},
    "Amplifier": lambda k: {"v_ref": 300.0 + 100.0 * math.sin(2e3 * math.pi * k * H),
                            "v_load": 0.0, "i_load": 0.0},
    "SelfSensingEstimator": lambda k: {"v": 300.0 + 100.0 * math.sin(2e3 * math.pi * k * H),
                                       "i": 3e-5 * math.cos(2e3 * math.pi * k * H)},
    "PositionController": lambda k: {"d_meas": 2.5e-3 + 1e-4 * math.sin(2e3 * math.pi * k * H)},
}
__all__ = ["fmi", "fmus", "fmus3"]  # fixtures, used by the tests below


@pytest.fixture
def folder(tmp_path):
    f = tmp_path / AWKWARD / "a%20b"
    f.mkdir(parents=True)
    return f


def pair(fmi, name, folder, **params):
    """An instance under test and a reference instance fed the same good calls."""
    fmus, host = fmi
    a = host(fmus[name], folder / "a", "under_test")
    b = host(fmus[name], folder / "b", "reference")
    assert a.init(**params) == OK and b.init(**params) == OK
    return a, b


def step(hosts, name, k, **override):
    statuses = []
    for h in hosts:
        for var, value in dict(INPUTS[name](k), **override).items():
            h.set(var, value)
        statuses.append(h.call("doStep", k * H, H))
    return statuses


def test_fmus_carry_the_native_binary(fmus):
    import zipfile
    for name, path in fmus.items():
        with zipfile.ZipFile(path) as z:
            data = z.read(f"binaries/linux64/{name}.so")
        assert b"deasense_fmi2_binary" in data and b"PyGILState_Ensure" in data


@pytest.mark.parametrize("name", NAMES)
def test_refused_step_is_error_and_a_corrected_retry_continues(fmi, folder, name):
    a, b = pair(fmi, name, folder)
    try:
        for k in range(10):
            assert step((a, b), name, k) == [OK, OK]
        first = next(iter(INPUTS[name](0)))
        n = len(a.messages)
        assert step((a,), name, 10, **{first: float("nan")}) == [ERROR]   # not Discard
        assert any(first in m and "not finite" in m for m in a.errors_since(n)), a.messages
        if a.FMI == 2:
            assert a.fmu.getBooleanStatus(TERMINATED) is False
            assert a.fmu.getRealStatus(LAST_SUCCESSFUL_TIME) == pytest.approx(10 * H)
        else:
            assert a.get("time") == [10 * H]
        assert a.outputs() == b.outputs()          # refused before any change
        for k in range(10, 30):
            assert step((a, b), name, k) == [OK, OK]
        assert a.outputs() == b.outputs()
    finally:
        a.close()
        b.close()


def test_unknown_value_reference_and_wrong_type_are_errors(fmi, folder):
    a, b = pair(fmi, "DEAPlant", folder)
    try:
        step((a, b), "DEAPlant", 0)
        n = len(a.messages)
        assert a.call("getReal", [10 ** 6]) == ERROR
        assert a.call("setReal", [10 ** 6], [1.0]) == ERROR
        assert a.call("setInteger", [a.vr["v"]], [1]) == ERROR      # v is a Real
        assert a.call("getReal", [a.vr["drive"]]) == ERROR          # drive is an Integer
        assert a.call("getBoolean", [a.vr["d"]]) == ERROR
        assert a.call("setString", [a.vr["v"]], ["x"]) == ERROR
        if a.FMI == 3:
            assert a.call("getFloat32", [a.vr["v"]]) == ERROR
            assert a.call("setFloat64", [a.vr["time"]], [1.0]) == ERROR  # the independent one
        errs = a.errors_since(n)
        assert len(errs) == (6 if a.FMI == 2 else 8), a.messages
        assert "unknown value reference 1000000" in errs[0] and "under_test" in errs[0]
        assert "v" in errs[2] and f"{a.REAL}, not {a.INTEGER}" in errs[2]
        assert "drive" in errs[3] and f"{a.INTEGER}, not {a.REAL}" in errs[3]
        if a.FMI == 3:
            assert "Float64, not Float32" in errs[6] and "cannot set independent time" in errs[7]
        for k in range(1, 20):
            assert step((a, b), "DEAPlant", k) == [OK, OK]
        assert a.outputs() == b.outputs()
    finally:
        a.close()
        b.close()


@pytest.mark.parametrize("name,output", [("DEAPlant", "v_dea"), ("Amplifier", "v_out"),
                                         ("SelfSensingEstimator", "C_hat")])
def test_setting_an_output_is_an_error_in_every_mode(fmi, folder, name, output):
    fmus, host = fmi
    h = host(fmus[name], folder / "x")
    try:
        for phase in ("instantiated", "initialization", "step"):
            if phase == "initialization":
                h.start()
            if phase == "step":
                assert h.call("exitInitializationMode") == OK
            before = h.get(output)
            n = len(h.messages)
            assert h.call("setReal", [h.vr[output]], [123.0]) == ERROR
            assert any(f"cannot set output {output}" in m for m in h.errors_since(n)), h.messages
            assert h.get(output) == before
        assert step((h,), name, 0) == [OK]
    finally:
        h.close()


def test_fixed_parameter_can_be_set_only_before_initialization_ends(fmi, folder):
    fmus, host = fmi
    h = host(fmus["Amplifier"], folder / "x")
    try:
        assert h.call("setReal", [h.vr["sense_amplitude"]], [50.0]) == OK   # instantiated
        h.start()
        assert h.call("setReal", [h.vr["sense_amplitude"]], [60.0]) == OK   # initialization
        assert h.call("exitInitializationMode") == OK
        n = len(h.messages)
        assert h.call("setReal", [h.vr["sense_amplitude"]], [70.0]) == ERROR
        assert h.call("setInteger", [h.vr["seed"]], [3]) == ERROR
        errs = h.errors_since(n)
        assert "sense_amplitude" in errs[0] and "fixed parameter" in errs[0], errs
        assert f"fmi{h.FMI}Reset" in errs[0] and f"fmi{h.FMI}ExitInitializationMode" in errs[0]
        assert h.get("sense_amplitude") == [60.0]
        assert step((h,), "Amplifier", 0) == [OK]
        assert h.call("reset") == OK                  # after a reset it can be set again
        assert h.call("setReal", [h.vr["sense_amplitude"]], [70.0]) == OK
    finally:
        h.close()


@pytest.mark.parametrize("name,param,bad,good", [("Amplifier", "v_max", -5.0, 2500.0),
                                                 ("SelfSensingEstimator", "mu", 0.0, 0.7),
                                                 ("DEAPlant", "drive", 7, 0),
                                                 ("PositionController", "Kp", -1.0, 120.0)])
def test_invalid_parameter_makes_exit_initialization_an_error(fmi, folder, name, param, bad, good):
    a = fmi[1](fmi[0][name], folder / "a")
    b = fmi[1](fmi[0][name], folder / "b")
    try:
        assert a.init(**{param: bad}) == ERROR
        assert any(param in m for m in a.errors_since(0)), a.messages
        assert step((a,), name, 0) == [ERROR]          # still in initialization mode
        assert any(f"fmi{a.FMI}DoStep is not allowed in initialization mode" in m
                   for m in a.errors_since(0)), a.messages
        a.set(param, good)                             # corrected: the retry counts
        assert a.call("exitInitializationMode") == OK
        assert b.init(**{param: good}) == OK
        for k in range(20):
            assert step((a, b), name, k) == [OK, OK]
        assert a.outputs() == b.outputs()
    finally:
        a.close()
        b.close()


def test_errors_and_warnings_reach_the_logger_with_logging_off_debug_messages_do_not(fmi, folder):
    fmus, host = fmi
    quiet = host(fmus["Amplifier"], folder / "q", logging_on=False)
    loud = host(fmus["Amplifier"], folder / "l", logging_on=True)
    try:
        for h in (quiet, loud):
            assert h.init(sense_freq=15e3) == OK       # above Nyquist: a warning at the 1st step
            assert step((h,), "Amplifier", 0) == [OK]  # a warning is logged, the step is OK
            assert any(s == WARNING and "inst" in m and "Nyquist" in m
                       for s, _, m in h.messages), h.messages
        assert not [m for m in quiet.messages if m[0] == OK]
        assert any(f"deasense-fmi{loud.FMI}-python" in m and "Python" in m
                   for s, _, m in loud.messages if s == OK), loud.messages
    finally:
        quiet.close()
        loud.close()


def test_fmu_state_round_trip_and_foreign_or_corrupt_states_are_errors(fmi, folder):
    a, b = pair(fmi, "DEAPlant", folder)
    amp = fmi[1](fmi[0]["Amplifier"], folder / "amp")
    try:
        assert amp.init() == OK
        for k in range(10):
            step((a, b), "DEAPlant", k)
        state = a.fn("getFMUstate")()
        blob = a.fn("serializeFMUstate")(state)
        for k in range(10, 20):
            step((a,), "DEAPlant", k)
        after = a.outputs()
        # restore, repeat: identical; the same through serialize/deserialize
        a.fn("setFMUstate")(state)
        assert a.outputs() == b.outputs()
        for k in range(10, 20):
            step((a,), "DEAPlant", k)
        assert a.outputs() == after
        restored = a.fn("deSerializeFMUstate")(blob)
        a.fn("setFMUstate")(restored)
        assert a.outputs() == b.outputs()

        n = len(a.messages)
        corrupt = bytearray(blob)
        corrupt[-3] ^= 0x20
        assert a.call("deSerializeFMUstate", bytes(corrupt)) == ERROR
        assert a.call("deSerializeFMUstate", blob[:40]) == ERROR
        payload = blob[blob.index(b"{"):]
        assert a.call("deSerializeFMUstate", payload) == ERROR   # the exporter's bare JSON
        amp_state = amp.fn("getFMUstate")()
        assert a.call("setFMUstate", amp_state) == ERROR         # another FMU's pointer
        assert a.call("deSerializeFMUstate", amp.fn("serializeFMUstate")(amp_state)) == ERROR
        # well-formed, right checksum, but the contents of another FMU: refused by the model
        doc = json.loads(payload)
        doc["fmu"] = "AmplifierCore 0.1.0"
        forged = a.fn("deSerializeFMUstate")(serialized_state(a.md.guid, json.dumps(doc).encode()))
        assert a.call("setFMUstate", forged) == ERROR
        doc = json.loads(payload)
        del doc["core"]["v_C"]
        broken = a.fn("deSerializeFMUstate")(serialized_state(a.md.guid, json.dumps(doc).encode()))
        assert a.call("setFMUstate", broken) == ERROR
        errs = a.errors_since(n)
        assert len(errs) == 7, a.messages
        assert "checksum" in errs[0] and "another FMU" in errs[4] and "belongs to" in errs[5]
        assert not [s for s, _, _ in a.messages if s == FATAL]
        a.fn("freeFMUstate")(forged)
        assert a.call("freeFMUstate", forged) == OK              # fmpy passes NULL back
        # the instance is unharmed: it continues exactly like the reference
        assert a.outputs() == b.outputs()
        for k in range(10, 30):
            assert step((a, b), "DEAPlant", k) == [OK, OK]
        assert a.outputs() == b.outputs()
        for s in (state, restored, broken):
            a.fn("freeFMUstate")(s)
        amp.fn("freeFMUstate")(amp_state)
    finally:
        a.close()
        b.close()
        amp.close()


def test_terminated_only_after_terminate_and_reset_starts_over(fmi, folder):
    a, b = pair(fmi, "SelfSensingEstimator", folder)
    terminated = (lambda: a.fmu.getBooleanStatus(TERMINATED)) if a.FMI == 2 else None
    try:
        assert step((a,), "SelfSensingEstimator", 0, v=float("inf")) == [ERROR]
        assert not terminated or terminated() is False
        for k in range(10):
            step((a, b), "SelfSensingEstimator", k)
        assert a.call("terminate") == OK
        assert not terminated or terminated() is True
        n = len(a.messages)
        assert a.call("doStep", 10 * H, H) == ERROR
        assert a.call("setReal", [a.vr["v"]], [1.0]) == ERROR
        assert len(a.errors_since(n)) == 2
        assert a.get("C_hat") == b.get("C_hat")        # outputs can still be read
        assert a.call("reset") == OK
        assert not terminated or terminated() is False
        fresh = fmi[1](fmi[0]["SelfSensingEstimator"], folder / "fresh")
        assert a.init() == OK and fresh.init() == OK
        for k in range(10):
            step((a, fresh), "SelfSensingEstimator", k)
        assert a.outputs() == fresh.outputs()
        fresh.close()
    finally:
        a.close()
        b.close()


def test_many_bad_calls_in_a_row_are_errors_never_fatal(fmi, folder):
    a, b = pair(fmi, "Amplifier", folder)
    try:
        out = a.vr["v_out"]
        statuses = []
        for _ in range(100 if a.FMI == 3 else 300):
            statuses += [a.call("getReal", [99999]), a.call("setReal", [out], [1.0]),
                         a.call("getInteger", [out]), a.call("setFMUstate", None),
                         a.call("deSerializeFMUstate", b"\0" * 64),
                         a.call("enterInitializationMode"), a.call("exitInitializationMode"),
                         a.call("doStep", 0.0, -H), a.call("doStep", float("nan"), H)]
            if a.FMI == 3:
                statuses += [a.call("enterEventMode"), a.call("enterStepMode"),
                             a.call("enterConfigurationMode"),
                             a.call("getFloat64", [out, out], 3)]
        assert set(statuses) == {ERROR}
        assert len(a.errors_since(0)) == len(statuses)
        assert not [s for s, _, _ in a.messages if s == FATAL]
        for k in range(20):
            assert step((a, b), "Amplifier", k) == [OK, OK]
        assert a.outputs() == b.outputs()
    finally:
        a.close()
        b.close()


def test_instances_do_not_grow_sys_path_or_duplicate_modules(fmus, folder):
    before = list(sys.path)
    hosts = []
    try:
        for k in range(20):  # every instance from a fresh extraction folder
            h = Host(fmus[NAMES[k % len(NAMES)]], folder / f"i{k}", f"i{k}")
            assert h.init() == OK
            hosts.append(h)
        assert sys.path == before
        # (other FMUs of the table, loaded by earlier tests in this process, do not count)
        entries = [m for m in sys.modules if m.startswith("_deasense_") and m.endswith("_entry")
                   and any(f"_{n.lower()}_" in m for n in NAMES)]
        assert len(entries) == len(set(entries)) == len(NAMES)
    finally:
        for h in hosts:
            h.close()


@pytest.mark.parametrize("form", ["file:///{p}", "file:/{p}", "file://localhost/{p}",
                                  "FILE://LocalHost/{p}", "/{p}"])
def test_resource_uri_forms_and_percent_encoding(fmus, folder, form):
    from urllib.parse import quote
    d = extract(fmus["DEAPlant"], folder / "x")
    res = str((d / "resources").resolve()).lstrip("/")
    encoded = quote(res, safe="/") if form != "/{p}" else res
    uri = form.format(p=encoded)
    # every byte percent-encoded, lower-case hex: still the same folder
    assert "%" in encoded or form == "/{p}"
    c, messages, dll, cb = dll_instantiate(d, uri, read_guid(d))
    assert c, messages
    dll.fmi2FreeInstance.argtypes = [__import__("ctypes").c_void_p]
    dll.fmi2FreeInstance(c)
    if form == "file:///{p}":
        everything = "file:///" + "".join(f"%{b:02x}" for b in res.encode())
        c, messages, dll, cb = dll_instantiate(d, everything, read_guid(d))
        assert c, messages
        dll.fmi2FreeInstance(c)


def read_guid(d: Path) -> str:
    from fmpy import read_model_description
    return read_model_description(str(d / "modelDescription.xml")).guid


@pytest.mark.parametrize("uri,expected", [
    ("file:///nonexistent/deasense/resources", "does not exist"),
    ("file://otherhost/tmp/resources", "remote host"),
    ("file:///tmp/%zz/resources", "malformed percent-encoding"),
    ("http://example.org/resources", "not a file URI"),
    ("", "no fmuResourceLocation"),
])
def test_bad_resource_location_fails_instantiation_with_a_message(fmus, folder, uri, expected):
    d = extract(fmus["DEAPlant"], folder / "x")
    c, messages, dll, cb = dll_instantiate(d, uri, read_guid(d))
    assert not c
    assert any(s == ERROR and expected in m for s, m in messages), messages


def test_missing_entry_file_wrong_guid_and_wrong_kind_fail_with_a_message(fmus, folder):
    d = extract(fmus["DEAPlant"], folder / "x")
    uri = (d / "resources").resolve().as_uri()
    c, messages, _, _ = dll_instantiate(d, uri, "not-the-guid")
    assert not c and "GUID" in messages[-1][1]
    c, messages, _, _ = dll_instantiate(d, uri, read_guid(d), kind=0)
    assert not c and "co-simulation" in messages[-1][1]
    (d / "resources" / "slavemodule.txt").unlink()
    c, messages, _, _ = dll_instantiate(d, uri, read_guid(d))
    assert not c and "slavemodule.txt is missing" in messages[-1][1]


def test_bad_libpython_setting_fails_instantiation_with_a_message(fmus, folder, tmp_path):
    """In a process without Python (the C host), DEASENSE_LIBPYTHON naming no library is
    reported, not ignored or crashed on."""
    from native_host import c_host_command, compile_c_host
    exe = compile_c_host(tmp_path)
    if exe is None:
        pytest.skip("no C compiler")
    d = extract(fmus["Amplifier"], folder / "x")
    env = dict(os.environ, DEASENSE_LIBPYTHON="/nonexistent/libpython3.99.so.1.0")
    env.pop("LD_PRELOAD", None)
    proc = subprocess.run(c_host_command(exe, d, 5), capture_output=True, text=True, env=env)
    assert proc.returncode == 3, proc.stderr
    assert "DEASENSE_LIBPYTHON=/nonexistent/libpython3.99.so.1.0 cannot be used" in proc.stderr


@pytest.mark.parametrize("version", [2, 3])
def test_without_a_compiler_the_build_keeps_the_exporters_binary_with_a_warning(tmp_path, version):
    """The fallback: pythonfmu's / pythonfmu3's binary, and the Python side still works
    with it (the adapter's refusals reach the log; a refused step is Discard there)."""
    env = dict(os.environ, CC="/nonexistent/cc")
    code = ("import sys; sys.path.insert(0, 'src')\n"
            "from deasense.fmu.build import build_fmu; from pathlib import Path\n"
            f"build_fmu('SelfSensingEstimator', Path({str(tmp_path)!r}), fmi={version})\n")
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.run([sys.executable, "-c", code], cwd=root, env=env,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    exporter = "pythonfmu 0.7.0's binary" if version == 2 else "pythonfmu3's binary"
    assert "WARNING" in proc.stderr and exporter in proc.stderr
    assert "/nonexistent/cc" in proc.stderr
    fmu = tmp_path / "SelfSensingEstimator.fmu"
    from deasense.fmu.native.compile import has_native_binary
    assert not has_native_binary(fmu)
    # pythonfmu's binary crashes on a path that needs percent-encoding: a plain folder
    h = (Host if version == 2 else Host3)(fmu, tmp_path / "plain_folder", logging_on=True)
    try:
        assert h.init() == OK
        for k in range(10):
            assert step((h,), "SelfSensingEstimator", k) == [OK]
        assert step((h,), "SelfSensingEstimator", 10, v=float("nan")) == [2]  # Discard there
        assert any("not finite" in m for _, _, m in h.messages)
    finally:
        h.close()


def test_fmpy_simulate_fmu_stops_with_an_error_instead_of_a_truncated_result(fmus, tmp_path):
    """pythonfmu's fmi2Discard let simulate_fmu end early and return the rows so far as if
    the run were complete; fmi2Error makes it raise, with the model's message logged."""
    import numpy as np
    from fmpy import simulate_fmu
    from fmpy.fmi1 import FMICallException
    t = np.arange(0, 201) * H
    rows = np.array([(tk, 300.0 + 100.0 * math.sin(2e3 * math.pi * tk), 3e-5) for tk in t],
                    dtype=[("time", float), ("v", float), ("i", float)])
    rows["v"][120:] = float("nan")
    messages = []
    with pytest.raises(FMICallException) as exc:
        simulate_fmu(str(fmus["SelfSensingEstimator"]), stop_time=0.01, output_interval=H,
                     input=rows, logger=lambda *a: messages.append(a[-1]))
    assert exc.value.status == ERROR
    assert any(b"not finite" in m for m in messages), messages
