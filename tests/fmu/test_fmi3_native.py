"""What only the FMI 3 front end of the FMUs' own binary has, through fmpy's FMU3Slave with
loggingOn=False: the start time of fmi3EnterInitializationMode reaching the model,
fmi3DoStep's outputs, resource paths (native, of any spelling), FMI 3's instantiation
failures, and FMU states of every FMU of the table.  The status rules common to both
versions are tested for both in test_native_binary.py.

Every instance is extracted into a folder whose name would need percent-encoding in a
URI and holds a literal '%20' (FMI 3 passes a native path, which must be taken as it is)."""
from __future__ import annotations

import ctypes
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

fmi3 = pytest.importorskip("fmpy.fmi3")

from native_host import ERROR, OK, Host3, extract, fmus3, table_names  # noqa: E402
from test_native_binary import INPUTS, NAMES, folder, step  # noqa: E402

H = 50e-6
__all__ = ["fmus3", "folder"]  # fixtures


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


