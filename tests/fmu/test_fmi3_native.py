"""The FMUs' own FMI 3 binary (src/deasense/fmu/native/, FMI 3 front end) through fmpy's
FMU3Slave with loggingOn=False: each status rule (status, message received, instance
usable and unchanged afterwards), the start time reaching the model, FMU states with
identity and checksum, resource paths, instantiation failures.

Every instance is extracted into a folder whose name would need percent-encoding in a
URI (FMI 3 passes a native path, which must be taken as it is)."""
from __future__ import annotations

import ctypes
import json
import math
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

fmi3 = pytest.importorskip("fmpy.fmi3")

from native_host import AWKWARD, ERROR, FATAL, OK, ROOT, Host3, extract  # noqa: E402
from test_native_binary import _header  # noqa: E402  (the serialized-state header)

H = 50e-6
FMI3_DIR = ROOT / "fmus" / "fmi3"
NAMES = ("DEAPlant", "Amplifier", "SelfSensingEstimator", "PositionController")
INPUTS = {
    "DEAPlant": lambda k: {"v": 1500.0, "d_in": 0.0},
    "Amplifier": lambda k: {"v_ref": 300.0 + 100.0 * math.sin(2e3 * math.pi * k * H),
                            "v_load": 0.0, "i_load": 0.0},
    "SelfSensingEstimator": lambda k: {"v": 300.0 + 100.0 * math.sin(2e3 * math.pi * k * H),
                                       "i": 3e-5 * math.cos(2e3 * math.pi * k * H)},
    "PositionController": lambda k: {"d_meas": 2.5e-3 + 1e-4 * math.sin(2e3 * math.pi * k * H)},
}


def table_names():
    from deasense.fmu.table import FMUS
    return [s.name for s in FMUS]


@pytest.fixture(scope="module")
def fmus3(built):
    """fmus/fmi3/*.fmu as build_fmus.py built them (next to the FMI 2 ones): the FMUs of
    the table that are built (the four of NAMES at least)."""
    from deasense.fmu.native.compile import has_native_binary
    paths = {n: FMI3_DIR / f"{n}.fmu" for n in table_names()}
    if not all(paths[n].exists() for n in NAMES):
        pytest.skip("fmus/fmi3 is not built (build_fmus.py)")
    paths = {n: p for n, p in paths.items() if p.exists()}
    if not all(has_native_binary(p) for p in paths.values()):
        pytest.skip("the FMI 3 FMUs carry pythonfmu3's binary (no C compiler when they were built)")
    return paths


@pytest.fixture
def folder(tmp_path):
    f = tmp_path / AWKWARD / "a%20b"  # a literal '%20': not to be decoded in an FMI 3 path
    f.mkdir(parents=True)
    return f


def pair(fmus3, name, folder, **params):
    """An instance under test and a reference instance fed the same good calls."""
    a = Host3(fmus3[name], folder / "a", "under_test")
    b = Host3(fmus3[name], folder / "b", "reference")
    assert a.init(**params) == OK and b.init(**params) == OK
    return a, b


def step(hosts, name, k, **override):
    statuses = []
    for h in hosts:
        for var, value in dict(INPUTS[name](k), **override).items():
            h.set(var, value)
        statuses.append(h.call("doStep", k * H, H))
    return statuses


def test_fmi3_fmus_carry_the_native_binary_not_linked_against_libpython(fmus3):
    for name, path in fmus3.items():
        with zipfile.ZipFile(path) as z:
            data = z.read(f"binaries/x86_64-linux/{name}.so")
        assert b"deasense_fmi3_binary" in data and b"PyGILState_Ensure" in data
        if shutil.which("readelf"):
            so = Path(extract(path, Path(str(path) + ".x"))) / "binaries" / "x86_64-linux" / f"{name}.so"
            try:
                needed = subprocess.run(["readelf", "-d", str(so)], capture_output=True,
                                        text=True).stdout
            finally:
                shutil.rmtree(Path(str(path) + ".x"), ignore_errors=True)
            assert "NEEDED" in needed and "libpython" not in needed, needed


@pytest.mark.parametrize("name", NAMES)
def test_refused_step_is_error_and_a_corrected_retry_continues(fmus3, folder, name):
    a, b = pair(fmus3, name, folder)
    try:
        for k in range(10):
            assert step((a, b), name, k) == [OK, OK]
        first = next(iter(INPUTS[name](0)))
        n = len(a.messages)
        assert step((a,), name, 10, **{first: float("nan")}) == [ERROR]   # not fmi3Discard
        assert any(first in m and "not finite" in m for m in a.errors_since(n)), a.messages
        assert a.get("time") == [10 * H]
        assert a.outputs() == b.outputs()          # refused before any change
        for k in range(10, 30):
            assert step((a, b), name, k) == [OK, OK]
        assert a.outputs() == b.outputs()
        assert a.get("time") == b.get("time")
    finally:
        a.close()
        b.close()


def test_last_successful_time_and_no_event_or_early_return(fmus3, folder):
    a = Host3(fmus3["DEAPlant"], folder / "a")
    try:
        assert a.init() == OK
        for k in range(3):
            for var, value in INPUTS["DEAPlant"](k).items():
                a.set(var, value)
            event, terminate, early, last = a.fmu.doStep(k * H, H)
            assert (event, terminate, early) == (False, False, False)
            assert last == (k + 1) * H == a.get("time")[0]
    finally:
        a.close()


def test_unknown_value_reference_and_wrong_type_are_errors(fmus3, folder):
    a, b = pair(fmus3, "DEAPlant", folder)
    try:
        step((a, b), "DEAPlant", 0)
        n = len(a.messages)
        assert a.call("getFloat64", [10 ** 6]) == ERROR
        assert a.call("setFloat64", [10 ** 6], [1.0]) == ERROR
        assert a.call("setInt32", [a.vr["v"]], [1]) == ERROR       # v is a Float64
        assert a.call("getFloat64", [a.vr["drive"]]) == ERROR      # drive is an Int32
        assert a.call("getBoolean", [a.vr["d"]]) == ERROR
        assert a.call("setString", [a.vr["v"]], ["x"]) == ERROR
        assert a.call("getFloat32", [a.vr["v"]]) == ERROR
        assert a.call("setFloat64", [a.vr["time"]], [1.0]) == ERROR  # the independent variable
        errs = a.errors_since(n)
        assert len(errs) == 8, a.messages
        assert "unknown value reference 1000000" in errs[0] and "under_test" in errs[0]
        assert "v" in errs[2] and "Float64, not Int32" in errs[2]
        assert "drive" in errs[3] and "Int32, not Float64" in errs[3]
        assert "Float64, not Float32" in errs[6]
        assert "cannot set independent time" in errs[7]
        for k in range(1, 20):
            assert step((a, b), "DEAPlant", k) == [OK, OK]
        assert a.outputs() == b.outputs()
    finally:
        a.close()
        b.close()


@pytest.mark.parametrize("name,output", [("DEAPlant", "v_dea"), ("Amplifier", "v_out"),
                                         ("SelfSensingEstimator", "C_hat")])
def test_setting_an_output_is_an_error_in_every_mode(fmus3, folder, name, output):
    h = Host3(fmus3[name], folder / "x")
    try:
        for phase in ("instantiated", "initialization", "step"):
            if phase == "initialization":
                h.fmu.enterInitializationMode(startTime=0.0)
            if phase == "step":
                assert h.call("exitInitializationMode") == OK
            before = h.get(output)
            n = len(h.messages)
            assert h.call("setFloat64", [h.vr[output]], [123.0]) == ERROR
            assert any(f"cannot set output {output}" in m for m in h.errors_since(n)), h.messages
            assert h.get(output) == before
        assert step((h,), name, 0) == [OK]
    finally:
        h.close()


def test_fixed_parameter_can_be_set_only_before_initialization_ends(fmus3, folder):
    h = Host3(fmus3["Amplifier"], folder / "x")
    try:
        assert h.call("setFloat64", [h.vr["sense_amplitude"]], [50.0]) == OK   # instantiated
        h.fmu.enterInitializationMode(startTime=0.0)
        assert h.call("setFloat64", [h.vr["sense_amplitude"]], [60.0]) == OK   # initialization
        assert h.call("exitInitializationMode") == OK
        n = len(h.messages)
        assert h.call("setFloat64", [h.vr["sense_amplitude"]], [70.0]) == ERROR
        assert h.call("setInt32", [h.vr["seed"]], [3]) == ERROR
        errs = h.errors_since(n)
        assert "sense_amplitude" in errs[0] and "fixed parameter" in errs[0], errs
        assert "fmi3Reset" in errs[0] and "fmi3ExitInitializationMode" in errs[0]
        assert h.get("sense_amplitude") == [60.0]
        assert step((h,), "Amplifier", 0) == [OK]
        assert h.call("reset") == OK                  # after a reset it can be set again
        assert h.call("setFloat64", [h.vr["sense_amplitude"]], [70.0]) == OK
    finally:
        h.close()


@pytest.mark.parametrize("name,param,bad,good", [("Amplifier", "v_max", -5.0, 2500.0),
                                                 ("SelfSensingEstimator", "mu", 0.0, 0.7),
                                                 ("DEAPlant", "drive", 7, 0),
                                                 ("PositionController", "Kp", -1.0, 120.0)])
def test_invalid_parameter_makes_exit_initialization_an_error(fmus3, folder, name, param, bad, good):
    a = Host3(fmus3[name], folder / "a")
    b = Host3(fmus3[name], folder / "b")
    try:
        assert a.init(**{param: bad}) == ERROR
        assert any(param in m for m in a.errors_since(0)), a.messages
        assert step((a,), name, 0) == [ERROR]          # still in initialization mode
        assert any("fmi3DoStep is not allowed in initialization mode" in m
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


@pytest.mark.parametrize("name", NAMES)
def test_start_time_of_enter_initialization_mode_reaches_the_model(fmus3, folder, name):
    """A run from t0 = 0.25 s gives the numbers of the core itself initialized at 0.25 s
    and stepped with the same inputs; a step from another time is refused."""
    import test_fmu_adapters as ref
    mod, cls, inputs, params = ref.CASES[name]
    import importlib
    core = getattr(importlib.import_module(mod), cls)(**params)
    t0 = 0.25
    core.initialize(t0)
    h = Host3(fmus3[name], folder / "x")
    try:
        assert h.init(start_time=t0, **params) == OK
        assert h.get("time") == [t0]
        n = len(h.messages)
        assert step((h,), name, 0) == [ERROR]         # from t = 0: not where the model is
        assert h.errors_since(n), h.messages
        in_names = [s.name for s in core.INPUTS]
        for k in range(20):
            u = inputs(k)
            t = t0 + k * H
            for var, value in u.items():
                h.set(var, value)
            assert h.call("doStep", t, H) == OK
            core.step(t, H, *[u[s] for s in in_names])
        assert h.outputs() == [float(getattr(core, s.name)) for s in core.OUTPUTS]
        assert h.get("time") == [t0 + 19 * H + H]
    finally:
        h.close()


def test_invalid_experiment_is_an_error(fmus3, folder):
    h = Host3(fmus3["DEAPlant"], folder / "x")
    try:
        assert h.call("enterInitializationMode", None, 1.0, 0.5) == ERROR   # stop < start
        assert any("invalid experiment" in m for m in h.errors_since(0)), h.messages
        assert h.init() == OK                        # still instantiated: a retry counts
    finally:
        h.close()


def test_errors_and_warnings_reach_the_logger_with_logging_off_debug_messages_do_not(fmus3, folder):
    quiet = Host3(fmus3["Amplifier"], folder / "q", logging_on=False)
    loud = Host3(fmus3["Amplifier"], folder / "l", logging_on=True)
    try:
        for h in (quiet, loud):
            assert h.init(sense_freq=15e3) == OK       # above Nyquist: a warning at the 1st step
            for var, value in INPUTS["Amplifier"](0).items():
                h.set(var, value)
            assert h.call("doStep", 0.0, H) == OK      # a warning is logged, the step is OK
            assert any(s == 1 and "inst" in m and "Nyquist" in m
                       for s, _, m in h.messages), h.messages
        assert not [m for m in quiet.messages if m[0] == OK]
        assert any("deasense-fmi3-python" in m for s, _, m in loud.messages if s == OK), loud.messages
    finally:
        quiet.close()
        loud.close()


def test_fmu_state_round_trip_and_foreign_or_corrupt_states_are_errors(fmus3, folder):
    a, b = pair(fmus3, "DEAPlant", folder)
    amp = Host3(fmus3["Amplifier"], folder / "amp")
    try:
        assert amp.init() == OK
        for k in range(10):
            step((a, b), "DEAPlant", k)
        state = a.fmu.getFMUState()
        blob = a.fmu.serializeFMUState(state)
        for k in range(10, 20):
            step((a,), "DEAPlant", k)
        after = a.outputs()
        a.fmu.setFMUState(state)
        assert a.outputs() == b.outputs() and a.get("time") == [10 * H]
        for k in range(10, 20):
            step((a,), "DEAPlant", k)
        assert a.outputs() == after
        restored = a.fmu.deserializeFMUState(blob)
        a.fmu.setFMUState(restored)
        assert a.outputs() == b.outputs()

        n = len(a.messages)
        corrupt = bytearray(blob)
        corrupt[-3] ^= 0x20
        assert a.call("deserializeFMUState", bytes(corrupt)) == ERROR
        assert a.call("deserializeFMUState", blob[:40]) == ERROR
        payload = blob[blob.index(b"{"):]
        assert a.call("deserializeFMUState", payload) == ERROR   # pythonfmu3's bare JSON
        amp_state = amp.fmu.getFMUState()
        assert a.call("setFMUState", amp_state) == ERROR         # another FMU's pointer
        assert a.call("deserializeFMUState", amp.fmu.serializeFMUState(amp_state)) == ERROR
        # well-formed, right checksum, but the contents of another FMU: refused by the model
        doc = json.loads(payload)
        doc["fmu"] = "AmplifierCore 0.1.0"
        forged = a.fmu.deserializeFMUState(_header(a.md.guid, json.dumps(doc).encode()))
        assert a.call("setFMUState", forged) == ERROR
        errs = a.errors_since(n)
        assert len(errs) == 6, a.messages
        assert "checksum" in errs[0] and "another FMU" in errs[4] and "belongs to" in errs[5]
        assert not [s for s, _, _ in a.messages if s == FATAL]
        a.fmu.freeFMUState(forged)
        # the instance is unharmed: it continues exactly like the reference
        assert a.outputs() == b.outputs()
        for k in range(10, 30):
            assert step((a, b), "DEAPlant", k) == [OK, OK]
        assert a.outputs() == b.outputs()
        a.fmu.freeFMUState(state)
        a.fmu.freeFMUState(restored)
        amp.fmu.freeFMUState(amp_state)
    finally:
        a.close()
        b.close()
        amp.close()


@pytest.mark.parametrize("name", table_names())
def test_every_fmu_of_the_table_saves_and_restores_its_state_exactly(fmus3, folder, name):
    """No per-FMU knowledge: default parameters and inputs, a state saved after 5 steps,
    serialized, restored into a fresh instance (FMI state included): identical outputs."""
    if name not in fmus3:
        pytest.skip(f"fmus/fmi3/{name}.fmu is not built")
    a = Host3(fmus3[name], folder / "a")
    b = Host3(fmus3[name], folder / "b")
    try:
        assert a.init() == OK
        for k in range(5):
            assert a.call("doStep", k * H, H) == OK
        blob = a.fmu.serializeFMUState(a.fmu.getFMUState())
        for k in range(5, 10):
            assert a.call("doStep", k * H, H) == OK
        state = b.fmu.deserializeFMUState(blob)    # b is still instantiated
        b.fmu.setFMUState(state)
        for k in range(5, 10):
            assert b.call("doStep", k * H, H) == OK
        assert a.outputs() == b.outputs() and a.get("time") == b.get("time") == [10 * H]
        b.fmu.freeFMUState(state)
    finally:
        a.close()
        b.close()


def test_terminate_then_reset_starts_over(fmus3, folder):
    a, b = pair(fmus3, "SelfSensingEstimator", folder)
    try:
        for k in range(10):
            step((a, b), "SelfSensingEstimator", k)
        assert a.call("terminate") == OK
        n = len(a.messages)
        assert a.call("doStep", 10 * H, H) == ERROR
        assert a.call("setFloat64", [a.vr["v"]], [1.0]) == ERROR
        assert len(a.errors_since(n)) == 2
        assert a.get("C_hat") == b.get("C_hat")        # outputs can still be read
        assert a.call("reset") == OK
        fresh = Host3(fmus3["SelfSensingEstimator"], folder / "fresh")
        assert a.init() == OK and fresh.init() == OK
        for k in range(10):
            step((a, fresh), "SelfSensingEstimator", k)
        assert a.outputs() == fresh.outputs()
        fresh.close()
    finally:
        a.close()
        b.close()


def test_many_bad_calls_in_a_row_are_errors_never_fatal(fmus3, folder):
    a, b = pair(fmus3, "Amplifier", folder)
    try:
        out = a.vr["v_out"]
        statuses = []
        for _ in range(100):
            statuses += [a.call("setFloat64", [out], [1.0]), a.call("getInt32", [out]),
                         a.call("getFloat64", [123456]), a.call("exitInitializationMode"),
                         a.call("enterInitializationMode"), a.call("enterEventMode"),
                         a.call("enterStepMode"), a.call("enterConfigurationMode"),
                         a.call("doStep", 0.0, -H), a.call("doStep", float("nan"), H),
                         a.call("getFloat64", [out, out], 3),
                         a.call("deserializeFMUState", b"\0" * 100)]
        assert set(statuses) == {ERROR}
        assert len(a.errors_since(0)) == len(statuses)
        assert not [s for s, _, _ in a.messages if s == FATAL]
        for k in range(20):
            assert step((a, b), "Amplifier", k) == [OK, OK]
        assert a.outputs() == b.outputs()
    finally:
        a.close()
        b.close()


# ---- instantiation ------------------------------------------------------------------
LOG = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)


def direct(folder, path, token=None, function="fmi3InstantiateCoSimulation"):
    """fmi3InstantiateCoSimulation (or ...ModelExchange) called directly with any resource
    path; returns (instance or None, messages, dll, callback)."""
    from fmpy import read_model_description
    md = read_model_description(str(folder / "modelDescription.xml"))
    ident = md.coSimulation.modelIdentifier
    dll = ctypes.CDLL(str(folder / "binaries" / "x86_64-linux" / f"{ident}.so"))
    messages = []
    cb = LOG(lambda env, status, category, message: messages.append((status, message.decode())))
    f = getattr(dll, function)
    f.restype = ctypes.c_void_p
    token = (md.guid if token is None else token).encode()
    if function == "fmi3InstantiateCoSimulation":
        f.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_bool,
                      ctypes.c_bool, ctypes.c_bool, ctypes.c_bool, ctypes.c_void_p,
                      ctypes.c_size_t, ctypes.c_void_p, LOG, ctypes.c_void_p]
        c = f(b"direct", token, None if path is None else path.encode(), False, False, False,
              False, None, 0, None, cb, None)
    else:
        f.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_bool,
                      ctypes.c_bool, ctypes.c_void_p, LOG]
        c = f(b"direct", token, path.encode(), False, False, None, cb)
    return c, messages, dll, cb


@pytest.mark.parametrize("form", ["plain", "no trailing slash", "file URI"])
def test_resource_path_forms(fmus3, folder, form):
    d = extract(fmus3["DEAPlant"], folder / "ü é+(x)")
    res = d / "resources"
    path = {"plain": f"{res}/", "no trailing slash": str(res),
            "file URI": res.as_uri() + "/"}[form]
    c, messages, dll, _ = direct(d, path)
    assert c, messages
    dll.fmi3FreeInstance.argtypes = [ctypes.c_void_p]
    dll.fmi3FreeInstance(c)


@pytest.mark.parametrize("path,token,expected", [
    (None, None, "no resourcePath given"),
    ("relative/resources/", None, "not an absolute path"),
    ("/nonexistent/deasense/resources/", None, "does not exist"),
    ("", "{not-the-token}", "instantiation token {not-the-token} does not match"),
])
def test_bad_instantiation_gives_null_and_a_message(fmus3, folder, path, token, expected):
    d = extract(fmus3["DEAPlant"], folder / "x")
    path = f"{d / 'resources'}/" if path == "" else path
    c, messages, _, _ = direct(d, path, token)
    assert not c
    assert any(s == ERROR and expected in m for s, m in messages), messages


def test_model_exchange_is_refused_with_a_message(fmus3, folder):
    d = extract(fmus3["DEAPlant"], folder / "x")
    c, messages, _, _ = direct(d, f"{d / 'resources'}/", function="fmi3InstantiateModelExchange")
    assert not c
    assert any("co-simulation FMU only" in m for _, m in messages), messages


def test_without_a_compiler_the_build_keeps_pythonfmu3s_binary_with_a_warning(tmp_path):
    """The fallback: pythonfmu3's binary (with its own status rules), and the Python side
    still works with it: the adapter's refusals reach the log, a refused step is
    fmi3Discard there."""
    import os
    import sys
    env = dict(os.environ, CC="/nonexistent/cc")
    code = ("import sys; sys.path.insert(0, 'src')\n"
            "from deasense.fmu.build import build_fmu; from pathlib import Path\n"
            f"build_fmu('SelfSensingEstimator', Path({str(tmp_path)!r}), fmi=3)\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "WARNING" in proc.stderr and "pythonfmu3's binary" in proc.stderr
    assert "/nonexistent/cc" in proc.stderr
    fmu = tmp_path / "SelfSensingEstimator.fmu"
    from deasense.fmu.native.compile import has_native_binary
    assert not has_native_binary(fmu)
    h = Host3(fmu, tmp_path / "plain_folder")
    try:
        assert h.init() == OK
        for k in range(10):
            assert step((h,), "SelfSensingEstimator", k) == [OK]
        assert step((h,), "SelfSensingEstimator", 10, v=float("nan")) == [2]  # fmi3Discard
        assert any("not finite" in m for _, _, m in h.messages)
    finally:
        h.close()
