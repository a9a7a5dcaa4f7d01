"""FMI 3.0 builds (pythonfmu3, the project's FMI 3 binary) of the FMUs: clean, the cores'
numbers, exact state.

The FMI 3 FMUs are built once per session into a temporary folder with
:func:`deasense.fmu.build.build_fmu` (``fmi=3``); the FMI 2 ones for the mixed-process test
with ``deasense.fmu.build.build_fmu`` (what ``deasense build --fmus-only`` runs), also
into a temporary folder, so that this module never writes into fmus/.
"""
from __future__ import annotations

import math
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytest.importorskip("pythonfmu3")
fmi3 = pytest.importorskip("fmpy.fmi3")

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402

import test_fmu_adapters as ref  # noqa: E402  (same inputs and parameters as the FMI 2 tests)
from fmu_driver import FMUDriver  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
H = ref.H
N = ref.N
NAMES = list(ref.CASES)
DISCARD = 2
ERROR = 3


class FMU3Driver:
    """Drive one FMI 3 FMU through fmpy's FMU3Slave step by step."""

    def __init__(self, path, name="instance", parameters=None, start_time=0.0, unzipdir=None):
        self.md = read_model_description(str(path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.own_dir = unzipdir is None
        self.dir = extract(str(path)) if unzipdir is None else unzipdir
        self.messages = []

        def _log(env, status, category, msg):
            self.messages.append((status, msg.decode()))

        self._log = _log  # keep the callback alive
        self.fmu = fmi3.FMU3Slave(guid=self.md.guid, unzipDirectory=self.dir,
                                  modelIdentifier=self.md.coSimulation.modelIdentifier,
                                  instanceName=name)
        self.fmu.instantiate(loggingOn=True, logMessage=_log)
        self.initialize(parameters or {}, start_time)

    def initialize(self, parameters, start_time=0.0):
        for k, v in parameters.items():
            self.set(k, v)
        self.fmu.enterInitializationMode(startTime=start_time)
        self.fmu.exitInitializationMode()

    def set(self, name, value):
        v = self.vars[name]
        if v.type == "Int32":
            self.fmu.setInt32([v.valueReference], [int(value)])
        else:
            self.fmu.setFloat64([v.valueReference], [float(value)])

    def get(self, *names):
        vals = self.fmu.getFloat64([self.vars[n].valueReference for n in names])
        return vals if len(names) > 1 else vals[0]

    def step(self, t, h, **inputs):
        for k, v in inputs.items():
            self.set(k, v)
        return self.fmu.doStep(t, h)

    def close(self):
        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
        finally:
            if self.own_dir:
                shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture(scope="session")
def fmus3(tmp_path_factory):
    from deasense.fmu.build import build_fmu
    dest = tmp_path_factory.mktemp("fmi3")
    return {n: build_fmu(n, dest, fmi=3) for n in NAMES}


@pytest.fixture(scope="session")
def fmus2(tmp_path_factory):
    from deasense.fmu.build import build_fmu
    dest = tmp_path_factory.mktemp("fmi2")
    return {n: build_fmu(n, dest) for n in NAMES}


def _core(name, params):
    return ref._core(name, params)


def _in_names(name):
    return [s.name for s in _core(name, {}).INPUTS]


@pytest.mark.parametrize("name", NAMES)
def test_fmpy_validate_is_clean(fmus3, name):
    proc = subprocess.run([str(BIN / "fmpy"), "validate", str(fmus3[name])],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "No problems found" in proc.stdout


@pytest.mark.parametrize("name", NAMES)
def test_fmu3_runtime_uses_only_the_standard_library(fmus3, name, tmp_path):
    """Import the entry module as the FMU does, with numpy, scipy, matplotlib blocked."""
    with zipfile.ZipFile(fmus3[name]) as z:
        z.extractall(tmp_path)
    res = tmp_path / "resources"
    entry = (res / "slavemodule.txt").read_text().strip()
    code = ("import sys\n"
            "for m in ('numpy', 'scipy', 'matplotlib', 'fmpy', 'pythonfmu'): sys.modules[m] = None\n"
            f"sys.path.insert(0, {str(res)!r})\n"
            f"import {entry} as e\n"
            "import pythonfmu3\n"
            f"assert pythonfmu3.__file__.startswith({str(res)!r}), pythonfmu3.__file__\n"
            f"inst = e.{name}(instance_name='x', resources='.')\n"
            "inst.exit_initialization_mode()\n"
            "assert inst.do_step(0.0, 5e-5)\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('numpy','scipy','matplotlib') "
            "and sys.modules[m] is not None]\n"
            "assert not bad, bad\n"
            "print('ok')\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=tmp_path)
    assert proc.returncode == 0 and "ok" in proc.stdout, proc.stdout + proc.stderr


@pytest.mark.parametrize("name", NAMES)
def test_model_description_mirrors_the_fmi2_one(fmus2, fmus3, name):
    md = read_model_description(str(fmus3[name]))
    md2 = read_model_description(str(fmus2[name]))
    assert md.description == md2.description
    types = {"Real": "Float64", "Integer": "Int32"}
    assert [(x.name, types[x.type], x.causality, x.variability, x.description, x.unit,
             x.min, x.max, x.start) for x in md2.modelVariables] == \
        [(x.name, x.type, x.causality, x.variability, x.description, x.unit,
          x.min, x.max, x.start) for x in md.modelVariables if x.name != "time"]
    assert md.fmiVersion == "3.0"
    assert (md.defaultExperiment.startTime, md.defaultExperiment.stopTime,
            md.defaultExperiment.stepSize) == ("0.0", "0.05", "5e-05")
    core = _core(name, {})
    v = {x.name: x for x in md.modelVariables}
    assert v["time"].causality == "independent"
    for p in core.PARAMETERS:
        var = v[p.name]
        assert (var.causality, var.variability, var.type) == (
            "parameter", "fixed", "Int32" if p.integer else "Float64")
        assert var.description.startswith(p.description)
        if not p.integer:
            assert (var.unit or "") == p.unit
        if p.minimum is not None:
            assert float(var.min) == p.minimum
        if p.maximum is not None:
            assert float(var.max) == p.maximum
    for s in core.INPUTS:
        assert (v[s.name].causality, v[s.name].unit or "") == ("input", s.unit)
    outs = [v[s.name] for s in core.OUTPUTS]
    assert all(o.causality == "output" and (o.unit or "") == s.unit
               for o, s in zip(outs, core.OUTPUTS))
    assert [u.variable for u in md.outputs] == outs
    assert all(u.dependencies == [] for u in md.outputs)  # no direct feedthrough
    assert sorted(u.variable.valueReference for u in md.initialUnknowns) == \
        sorted(o.valueReference for o in outs)


@pytest.mark.parametrize("name", NAMES)
def test_fmu3_equals_core_and_state_is_exact(fmus3, name):
    _, _, inputs, params = ref.CASES[name]
    core = _core(name, params)
    out_names = [s.name for s in core.OUTPUTS]
    in_names = [s.name for s in core.INPUTS]
    fmu = FMU3Driver(fmus3[name], parameters=params)
    try:
        assert fmu.get(*out_names) == ref._outputs(core)
        rows = []
        for k in range(N):
            u = inputs(k)
            core.step(k * H, H, *[u[n] for n in in_names])
            fmu.step(k * H, H, **u)
            got = fmu.get(*out_names)
            assert got == ref._outputs(core), f"step {k}"
            rows.append(got)
            if k == N // 2:
                saved = fmu.fmu.getFMUState()
                blob = fmu.fmu.serializeFMUState(saved)
        assert fmu.get("time") == (N - 1) * H + H
        restored = fmu.fmu.deserializeFMUState(blob)
        for state in (saved, restored):
            fmu.fmu.setFMUState(state)
            assert fmu.get(*out_names) == rows[N // 2]
            for k in range(N // 2 + 1, N):
                fmu.step(k * H, H, **inputs(k))
                assert fmu.get(*out_names) == rows[k], f"restored step {k}"
        fmu.fmu.freeFMUState(saved)
        fmu.fmu.freeFMUState(restored)
        # fmi3Reset returns the FMU to its initial state
        fmu.fmu.reset()
        fmu.initialize(params)
        fresh = _core(name, params)
        assert fmu.get(*out_names) == ref._outputs(fresh)
        u = inputs(0)
        fmu.step(0.0, H, **u)
        fresh.step(0.0, H, *[u[n] for n in in_names])
        assert fmu.get(*out_names) == ref._outputs(fresh)
        assert not [m for s, m in fmu.messages if s >= 2], fmu.messages
    finally:
        fmu.close()


@pytest.mark.parametrize("name", NAMES)
def test_non_finite_input_is_refused_and_loses_nothing(fmus3, name):
    _, _, inputs, params = ref.CASES[name]
    fmu = FMU3Driver(fmus3[name], parameters=params)
    other = FMU3Driver(fmus3[name], "reference", parameters=params)
    try:
        outs = [s.name for s in _core(name, params).OUTPUTS]
        for k in range(20):
            fmu.step(k * H, H, **inputs(k))
            other.step(k * H, H, **inputs(k))
        first_input = next(iter(inputs(0)))
        bad = dict(inputs(20), **{first_input: float("nan")})
        with pytest.raises(FMICallException) as exc:
            fmu.step(20 * H, H, **bad)
        assert exc.value.status == ERROR  # the project's rule: a refused step is fmi3Error
        assert any(first_input in m and "not finite" in m and s == 3  # logged as fmi3Error
                   for s, m in fmu.messages), fmu.messages
        assert fmu.get(*outs, "time") == other.get(*outs, "time")  # nothing changed
        for k in range(20, 40):  # the host corrects the input and repeats the step
            fmu.step(k * H, H, **inputs(k))
            other.step(k * H, H, **inputs(k))
        assert fmu.get(*outs) == other.get(*outs)
    finally:
        fmu.close()
        other.close()


@pytest.mark.parametrize("name,param,value", [("SelfSensingEstimator", "mu", 1.5),
                                              ("DEAPlant", "drive", 7)])
def test_out_of_range_parameter_is_refused_with_its_name(fmus3, name, param, value):
    """Refused by fmi3ExitInitializationMode (fmi3Error), not at the first step."""
    with pytest.raises(FMICallException) as exc:
        FMU3Driver(fmus3[name], parameters={param: value})
    assert exc.value.status == ERROR


def test_start_time_reaches_the_cores(fmus3):
    """fmi3EnterInitializationMode's startTime is the cores' t0 (pythonfmu3's own binary
    dropped it): the plant steps from t = 1 s and refuses a step from t = 0."""
    fmu = FMU3Driver(fmus3["DEAPlant"], start_time=1.0)
    try:
        assert fmu.get("time") == 1.0
        with pytest.raises(FMICallException):
            fmu.step(0.0, H, **ref.plant_inputs(0))
        assert any("plant is at t = 1 s" in m for _, m in fmu.messages), fmu.messages
        fmu.step(1.0, H, **ref.plant_inputs(0))
        assert fmu.get("time") == 1.0 + H
    finally:
        fmu.close()


def test_fifty_instantiations_of_one_fmu_in_one_process(fmus3):
    """pythonfmu 0.7.0 re-executed the entry and lost a reference at every instantiation;
    pythonfmu3 imports it once.  Fifty instances, half kept alive, all give the core's numbers."""
    name = "SelfSensingEstimator"
    path = fmus3[name]
    unzipped = extract(str(path))
    kept = []
    try:
        u = ref.estimator_inputs(0)
        for k in range(50):
            d = FMU3Driver(path, f"e{k}", unzipdir=unzipped)
            d.step(0.0, H, **u)
            (kept.append(d) if k % 2 else d.close())
        core = _core(name, {})
        core.step(0.0, H, u["v"], u["i"])
        for d in kept:
            assert d.get("C_hat", "Rs_hat") == [core.C_hat, core.Rs_hat]
    finally:
        for d in kept:
            d.close()
        shutil.rmtree(unzipped, ignore_errors=True)


def test_fmi2_and_fmi3_builds_of_all_three_in_one_process(fmus2, fmus3):
    """Six FMUs, interleaved: each gives its core's numbers (unique module names)."""
    tops = []
    for path in list(fmus2.values()) + list(fmus3.values()):
        with zipfile.ZipFile(path) as z:
            entry = z.read("resources/slavemodule.txt").decode().strip()
            own = {n.split("/")[1] for n in z.namelist()
                   if n.startswith("resources/") and n.count("/") >= 2}
        tops.append((own - {"pythonfmu", "pythonfmu3"}) | {entry})
    assert sum(len(t) for t in tops) == len(set().union(*tops)), tops
    drivers, cores = [], []
    try:
        for name in NAMES:
            _, _, inputs, params = ref.CASES[name]
            drivers += [(name, FMUDriver(fmus2[name], f"{name}2", parameters=params)),
                        (name, FMU3Driver(fmus3[name], f"{name}3", parameters=params))]
            cores += [_core(name, params), _core(name, params)]
        for k in range(100):
            for (name, d), c in zip(drivers, cores):
                u = ref.CASES[name][2](k)
                d.step(k * H, H, **u)
                c.step(k * H, H, *[u[n] for n in _in_names(name)])
        for (name, d), c in zip(drivers, cores):
            assert d.get(*[s.name for s in c.OUTPUTS]) == ref._outputs(c), name
    finally:
        for _, d in drivers:
            d.close()


_MISUSE = """
import sys
sys.path[:0] = {paths!r}
from test_fmi3 import FMU3Driver
from fmpy.fmi1 import FMICallException
d = FMU3Driver({path!r})
for call in (lambda: d.fmu.setFloat64([d.vars["drive"].valueReference], [1.0]),  # an Int32
             lambda: d.fmu.getFloat64([9999]),                                     # unknown
             lambda: d.fmu.deserializeFMUState(b"not a state")):
    try:
        call()
        print("accepted")
    except FMICallException as e:
        print("status", e.status)
d.step(0.0, 5e-5, v=1.0, d_in=0.0)
print("step accepted")
for s, m in d.messages:
    print(s, m)
d.close()
print("closed")
"""


def test_host_misuse_is_an_error_not_fatal(fmus3):
    """A wrong reference or a corrupt state is fmi3Error with a message, and the instance
    goes on (pythonfmu3's own binary made an escaping exception fmi3Fatal and crashed at
    fmi3FreeInstance).  In a subprocess: a regression must not kill pytest."""
    code = _MISUSE.format(paths=[str(Path(__file__).parent), str(Path(__file__).parents[1]),
                                  str(ROOT / "src")],
                          path=str(fmus3["DEAPlant"]))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    out = proc.stdout
    assert proc.returncode == 0 and "closed" in out, out + proc.stderr
    assert out.count(f"status {ERROR}") == 3 and "step accepted" in out, out
    assert "is of type Int32, not Float64" in out
    assert "unknown value reference 9999" in out
    assert "too short to be a serialized FMU state" in out
    assert "Fatal" not in out
