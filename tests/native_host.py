"""Test helpers for the FMUs' native FMI 2 and FMI 3 binaries: fmpy hosts that record every
logger call, the minimal C host of tests/c_host compiled on demand, percent-encoding
folders."""
from __future__ import annotations

import ctypes
import shutil
import struct
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _find_fmusim() -> Path:
    """The Reference-FMUs host in ``shared/tools/fmusim`` beside the checkout (or beside
    a folder above it, for a git worktree); a path that does not exist if there is none."""
    for folder in ROOT.parents:
        candidate = folder / "shared" / "tools" / "fmusim" / "fmusim"
        if candidate.exists():
            return candidate
    return ROOT.parent / "shared" / "tools" / "fmusim" / "fmusim"


FMUSIM = _find_fmusim()
#: a folder name that needs percent-encoding in a file URI: '+', '(', ')', ' ' and non-ASCII
AWKWARD = "deasense+native (ü é)"

OK, WARNING, DISCARD, ERROR, FATAL = range(5)
LAST_SUCCESSFUL_TIME, TERMINATED = 2, 3


def table_names() -> list[str]:
    """The names of the FMUs of the table (deasense.fmu.table), for parametrizing."""
    from deasense.fmu.table import FMUS
    return [s.name for s in FMUS]


@pytest.fixture(scope="module")
def fmus(built):
    """fmus/*.fmu (FMI 2), skipped where they carry pythonfmu's binary.  A fixture: a test
    module imports it to use it (as fmus3 and fmi)."""
    from deasense.fmu.native.compile import has_native_binary
    if not all(has_native_binary(p) for p in built["fmus"].values()):
        pytest.skip("the FMUs carry pythonfmu's binary (no C compiler when they were built)")
    return built["fmus"]


@pytest.fixture(params=[2, 3], ids=["fmi2", "fmi3"])
def fmi(request):
    """(the FMUs, the fmpy host class) of FMI 2 (fmus/) or FMI 3 (fmus/fmi3/)."""
    if request.param == 2:
        return request.getfixturevalue("fmus"), Host
    return request.getfixturevalue("fmus3"), Host3


@pytest.fixture(scope="module")
def fmus3(built):
    """fmus/fmi3/*.fmu as build_fmus.py built them (next to the FMI 2 ones): the FMUs of
    the table that are built (the four of the paper's system at least).  A fixture: a test
    module imports it to use it."""
    from deasense.fmu.native.compile import has_native_binary
    from deasense.fmu.table import FMUS
    paths = {s.name: ROOT / "fmus" / "fmi3" / f"{s.name}.fmu" for s in FMUS}
    if not all(paths[n].exists() for n in ("DEAPlant", "Amplifier", "SelfSensingEstimator",
                                           "PositionController")):
        pytest.skip("fmus/fmi3 is not built (build_fmus.py)")
    paths = {n: p for n, p in paths.items() if p.exists()}
    if not all(has_native_binary(p) for p in paths.values()):
        pytest.skip("the FMI 3 FMUs carry pythonfmu3's binary (no C compiler when they were built)")
    return paths


def serialized_state(guid: str, payload: bytes, last_time: float = 10 * 50e-6) -> bytes:
    """A serialized FMU state as the binary writes it (header, FNV-1a 64 checksum), made
    here independently: step mode, ``last_time``, ``payload`` as the model's bytes."""
    h = 1469598103934665603
    for byte in payload:
        h = ((h ^ byte) * 1099511628211) % 2 ** 64
    g = guid.encode()
    return (b"DEASTAT2" + struct.pack("<II", 1, len(g)) + g + struct.pack("<IId", 2, 0, last_time)
            + struct.pack("<QQ", len(payload), h) + payload)


def extract(fmu: Path, dest: Path) -> Path:
    dest.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    return dest


class _Host:
    """One FMU instance in fmpy; ``messages`` holds (status, category, text) of every
    logger call.  ``call(fn, *args)`` returns the status instead of raising; ``fn`` may be
    the FMI 2 name of a call (``setReal``, ``getFMUstate``, ...): an FMI 3 host calls its
    counterpart, so one test serves both versions."""

    FMI = 2
    REAL, INTEGER = "Real", "Integer"
    RENAME: dict = {}

    def __init__(self, fmu: Path, folder: Path, name: str):
        self.md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.dir = extract(fmu, folder)
        self.messages = []
        self.kwargs = dict(guid=self.md.guid, unzipDirectory=str(self.dir),
                           modelIdentifier=self.md.coSimulation.modelIdentifier,
                           instanceName=name)

    def _log(self, status, category, message):
        self.messages.append((status, (category or b"").decode(), message.decode()))

    def fn(self, name):
        """The fmpy method of this version for the FMI 2 call ``name``."""
        return getattr(self.fmu, self.RENAME.get(name, name))

    def call(self, fn, *args):
        try:
            self.fn(fn)(*args)
        except FMICallException as exc:
            return exc.status
        return OK

    def init(self, start_time=0.0, **params):
        for k, v in params.items():
            self.set(k, v)
        self.start(start_time)
        return self.call("exitInitializationMode")

    def set(self, name, value):
        if self.vars[name].type == self.INTEGER:
            self.fn("setInteger")([self.vr[name]], [int(value)])
        else:
            self.fn("setReal")([self.vr[name]], [float(value)])

    def get(self, *names):
        return self.fn("getReal")([self.vr[n] for n in names])

    def outputs(self):
        return self.get(*[v.name for v in self.md.modelVariables
                          if v.causality == "output" and v.type == self.REAL])

    def errors_since(self, n):
        return [m for s, _, m in self.messages[n:] if s >= ERROR]

    def close(self):
        try:
            self.call("terminate")
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self.dir, ignore_errors=True)


class Host(_Host):
    """One FMI 2 instance in fmpy's FMU2Slave (loggingOn=False unless asked)."""

    def __init__(self, fmu: Path, folder: Path, name="inst", logging_on=False):
        from fmpy import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
        super().__init__(fmu, folder, name)
        self._cb = fmi2CallbackFunctions()
        self._cb.logger = fmi2CallbackLoggerTYPE(
            lambda env, inst, status, category, message: self._log(status, category, message))
        self._cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(**self.kwargs)
        self.fmu.instantiate(callbacks=self._cb, loggingOn=logging_on)

    def start(self, start_time=0.0):
        """Setup experiment and enter initialization mode."""
        self.fmu.setupExperiment(startTime=start_time)
        self.fmu.enterInitializationMode()


class Host3(_Host):
    """One FMI 3 instance in fmpy's FMU3Slave (loggingOn=False unless asked)."""

    FMI = 3
    REAL, INTEGER = "Float64", "Int32"
    RENAME = {"setReal": "setFloat64", "getReal": "getFloat64", "setInteger": "setInt32",
              "getInteger": "getInt32", "getFMUstate": "getFMUState",
              "setFMUstate": "setFMUState", "freeFMUstate": "freeFMUState",
              "serializeFMUstate": "serializeFMUState",
              "deSerializeFMUstate": "deserializeFMUState"}

    def __init__(self, fmu: Path, folder: Path, name="inst", logging_on=False):
        from fmpy.fmi3 import FMU3Slave
        super().__init__(fmu, folder, name)
        self._logger = lambda env, status, category, message: self._log(status, category, message)
        self.fmu = FMU3Slave(**self.kwargs)
        self.fmu.instantiate(loggingOn=logging_on, logMessage=self._logger)

    def start(self, start_time=0.0):
        """Enter initialization mode (with the experiment's start time)."""
        self.fmu.enterInitializationMode(startTime=start_time)


def compile_c_host(out_dir: Path) -> Path | None:
    """tests/c_host/mini_host.c (FMI 2 and FMI 3) compiled with gcc (None without a compiler)."""
    from deasense.fmu.native.compile import find_compiler, fmi_headers
    cc = find_compiler()
    if not cc or fmi_headers(2) is None or fmi_headers(3) is None:
        return None
    exe = Path(out_dir) / "mini_host"
    if not exe.exists():
        subprocess.run([*cc, "-O1", "-Wall", f"-I{fmi_headers(2)}", f"-I{fmi_headers(3)}",
                        "-o", str(exe), str(HERE / "c_host" / "mini_host.c"), "-ldl",
                        "-lpthread"], check=True)
    return exe


def c_host_command(exe: Path, folder: Path, steps: int, reals=(), ints=(), outs=(), extra=()):
    """The mini_host command line for the FMU extracted in ``folder`` (FMI 2: a file URI of
    the resources; FMI 3: their native path, as the standards say)."""
    md = read_model_description(str(folder / "modelDescription.xml"))
    ident = md.coSimulation.modelIdentifier
    if md.fmiVersion.startswith("3"):
        cmd = [str(exe), str(folder / "binaries" / "x86_64-linux" / f"{ident}.so"), md.guid,
               str((folder / "resources").resolve()) + "/", str(steps), "--fmi3"]
    else:
        cmd = [str(exe), str(folder / "binaries" / "linux64" / f"{ident}.so"), md.guid,
               (folder / "resources").resolve().as_uri(), str(steps)]
    for vr, v in reals:
        cmd += ["--real", f"{vr}={v!r}"]
    for vr, v in ints:
        cmd += ["--int", f"{vr}={v}"]
    for vr in outs:
        cmd += ["--out", str(vr)]
    return cmd + list(extra)


def dll_instantiate(folder: Path, uri: str, guid: str, kind: int = 1):
    """fmi2Instantiate called directly (any URI); returns (component or None, messages, dll)."""
    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
    md = read_model_description(str(folder / "modelDescription.xml"))
    ident = md.coSimulation.modelIdentifier
    dll = ctypes.CDLL(str(folder / "binaries" / "linux64" / f"{ident}.so"))
    messages = []

    def log(env, inst, status, category, message):
        messages.append((status, message.decode()))

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    dll.fmi2Instantiate.restype = ctypes.c_void_p
    dll.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                                    ctypes.c_char_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_int]
    c = dll.fmi2Instantiate(b"direct", kind, guid.encode(), uri.encode("utf-8"),
                            ctypes.addressof(cb), 0, 0)
    return c, messages, dll, cb
