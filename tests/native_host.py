"""Test helpers for the FMUs' native FMI 2 and FMI 3 binaries: fmpy hosts that record every
logger call, the minimal C host of tests/c_host compiled on demand, percent-encoding
folders."""
from __future__ import annotations

import ctypes
import shutil
import subprocess
import zipfile
from pathlib import Path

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


def extract(fmu: Path, dest: Path) -> Path:
    dest.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    return dest


class Host:
    """One FMU instance in fmpy's FMU2Slave; ``messages`` holds (status, category, text)
    of every logger call.  ``call(fn, *args)`` returns the status instead of raising."""

    def __init__(self, fmu: Path, folder: Path, name="inst", logging_on=False):
        from fmpy import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
        self.md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.dir = extract(fmu, folder)
        self.messages = []

        def log(env, inst, status, category, message):
            self.messages.append((status, (category or b"").decode(), message.decode()))

        self._cb = fmi2CallbackFunctions()
        self._cb.logger = fmi2CallbackLoggerTYPE(log)
        self._cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=str(self.dir),
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(callbacks=self._cb, loggingOn=logging_on)

    def call(self, fn, *args):
        try:
            getattr(self.fmu, fn)(*args)
        except FMICallException as exc:
            return exc.status
        return OK

    def init(self, **params):
        self.fmu.setupExperiment(startTime=0.0)
        for k, v in params.items():
            self.set(k, v)
        self.fmu.enterInitializationMode()
        return self.call("exitInitializationMode")

    def set(self, name, value):
        if self.vars[name].type == "Integer":
            self.fmu.setInteger([self.vr[name]], [int(value)])
        else:
            self.fmu.setReal([self.vr[name]], [float(value)])

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def outputs(self):
        return self.get(*[v.name for v in self.md.modelVariables
                          if v.causality == "output" and v.type == "Real"])

    def errors_since(self, n):
        return [m for s, _, m in self.messages[n:] if s >= ERROR]

    def close(self):
        try:
            self.call("terminate")
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self.dir, ignore_errors=True)


class Host3:
    """One FMI 3 instance in fmpy's FMU3Slave (loggingOn=False unless asked);
    ``messages`` holds (status, category, text) of every logger call; ``call(fn, *args)``
    returns the status instead of raising."""

    def __init__(self, fmu: Path, folder: Path, name="inst", logging_on=False):
        from fmpy.fmi3 import FMU3Slave
        self.md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.dir = extract(fmu, folder)
        self.messages = []

        def log(env, status, category, message):
            self.messages.append((status, (category or b"").decode(), message.decode()))

        self._log = log
        self.fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=str(self.dir),
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(loggingOn=logging_on, logMessage=log)

    def call(self, fn, *args):
        try:
            getattr(self.fmu, fn)(*args)
        except FMICallException as exc:
            return exc.status
        return OK

    def init(self, start_time=0.0, **params):
        for k, v in params.items():
            self.set(k, v)
        self.fmu.enterInitializationMode(startTime=start_time)
        return self.call("exitInitializationMode")

    def set(self, name, value):
        if self.vars[name].type == "Int32":
            self.fmu.setInt32([self.vr[name]], [int(value)])
        else:
            self.fmu.setFloat64([self.vr[name]], [float(value)])

    def get(self, *names):
        return self.fmu.getFloat64([self.vr[n] for n in names])

    def outputs(self):
        return self.get(*[v.name for v in self.md.modelVariables
                          if v.causality == "output" and v.type == "Float64"])

    def errors_since(self, n):
        return [m for s, _, m in self.messages[n:] if s >= ERROR]

    def close(self):
        try:
            self.call("terminate")
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self.dir, ignore_errors=True)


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
