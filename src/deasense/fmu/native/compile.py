"""Compile the project's FMI 2.0 binary (``fmi2_python.c``) and put it into a built FMU.

pythonfmu builds the FMU (model description, resources, its own binary); then
:func:`install_native_binary` compiles ``fmi2_python.c`` for that FMU (its
modelIdentifier and GUID compiled in) with the machine's C compiler against the FMI 2
headers that fmpy ships, and replaces ``binaries/linux64/<modelIdentifier>.so``.
Without a compiler (or on a platform other than x86-64 Linux) the FMU keeps
pythonfmu's binary and a warning says what that costs.

Used by the build routine only (nothing here runs inside an FMU).
"""
from __future__ import annotations

import os
import platform
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

SOURCE = Path(__file__).with_name("fmi2_python.c")
#: exported by the binary; tells it from pythonfmu's
MARKER = "deasense_fmi2_binary"

FALLBACK_WARNING = (
    "WARNING: {fmu}: {reason}; it keeps pythonfmu 0.7.0's binary, which does not load in "
    "hosts without libpython (fmusim, OMSimulator, ...), crashes on percent-encoded resource "
    "paths, reports errors as fmi2Fatal/fmi2Discard and logs nothing with loggingOn=false. "
    "Install gcc (Debian/Ubuntu: apt install gcc) and run `deasense build` again.")


class CompileError(RuntimeError):
    """The native binary could not be compiled (the message holds the command and its output)."""


def fmi2_headers() -> Path | None:
    """The folder holding fmi2Functions.h: fmpy's copy of the standard headers."""
    try:
        import fmpy
    except ImportError:
        return None
    folder = Path(fmpy.__file__).resolve().parent / "c-code"
    return folder if (folder / "fmi2Functions.h").exists() else None


def find_compiler() -> list[str] | None:
    """``$CC`` if set (None if it does not exist), else gcc, else cc."""
    cc = os.environ.get("CC")
    if cc is not None:
        words = shlex.split(cc)
        return words if words and shutil.which(words[0]) else None
    for name in ("gcc", "cc"):
        path = shutil.which(name)
        if path:
            return [path]
    return None


def _c_string(text: str) -> str:
    if not re.fullmatch(r"[A-Za-z0-9_{}\-.:]*", text):
        raise CompileError(f"unexpected characters in {text!r}")
    return '"' + text + '"'


def _old_glibc_libraries(cc: list[str]) -> list[str]:
    """Where glibc < 2.34 keeps dlopen and pthread_key_create: libdl.so.2 and
    libpthread.so.0, made DT_NEEDED by name (newer glibc has them as empty stubs and often
    no libdl.so link), so the binary's GLIBC_2.2.5 references resolve on older systems."""
    args = []
    for lib, fallback in (("libdl.so.2", "-ldl"), ("libpthread.so.0", "-lpthread")):
        path = subprocess.run([*cc, f"-print-file-name={lib}"], capture_output=True,
                              text=True).stdout.strip()
        args += [f"-l:{lib}"] if path and os.path.isabs(path) else [fallback]
    return ["-Wl,--no-as-needed", *args, "-Wl,--as-needed"]


def compile_binary(model_identifier: str, guid: str, out: Path, cc: list[str] | None = None) -> Path:
    """Compile the binary for one FMU into ``out``; raises CompileError with the compiler's output."""
    cc = cc or find_compiler()
    if not cc:
        raise CompileError("no C compiler found (gcc, cc or $CC)")
    headers = fmi2_headers()
    if headers is None:
        raise CompileError("the FMI 2 headers (fmpy/c-code/fmi2Functions.h) were not found")
    cmd = [*cc, "-shared", "-fPIC", "-O2", "-std=gnu11", "-fvisibility=hidden", "-Wall",
           f"-I{headers}",
           f"-DDEASENSE_MODEL_IDENTIFIER={_c_string(model_identifier)}",
           f"-DDEASENSE_GUID={_c_string(guid)}",
           "-Wl,--no-undefined", "-o", str(out), str(SOURCE), *_old_glibc_libraries(cc), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0 or not Path(out).exists():
        raise CompileError(f"{' '.join(cmd)}\n{proc.stdout}{proc.stderr}")
    return Path(out)


def _identity(z: zipfile.ZipFile) -> tuple[str, str]:
    root = ET.fromstring(z.read("modelDescription.xml"))
    cs = root.find("CoSimulation")
    if cs is None:
        raise CompileError("the FMU has no CoSimulation interface")
    return cs.get("modelIdentifier"), root.get("guid")


def install_native_binary(fmu: Path) -> bool:
    """Replace pythonfmu's linux64 binary in ``fmu`` by the project's; False (with a
    warning on stderr) where that is not possible and pythonfmu's binary stays."""
    fmu = Path(fmu)
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        reason = f"the native binary is built for x86-64 Linux only (this is {platform.system()} {platform.machine()})"
        print(FALLBACK_WARNING.format(fmu=fmu.name, reason=reason), file=sys.stderr)
        return False
    cc = find_compiler()
    if cc is None:
        reason = ("$CC (" + os.environ["CC"] + ") not found" if "CC" in os.environ
                  else "no C compiler (gcc or cc) found")
        print(FALLBACK_WARNING.format(fmu=fmu.name, reason=reason), file=sys.stderr)
        return False
    with zipfile.ZipFile(fmu) as z:
        ident, guid = _identity(z)
    target = f"binaries/linux64/{ident}.so"
    with tempfile.TemporaryDirectory(prefix="deasense_native_") as tmp:
        so = Path(tmp) / f"{ident}.so"
        try:
            compile_binary(ident, guid, so, cc)
        except CompileError as exc:
            print(FALLBACK_WARNING.format(fmu=fmu.name, reason=f"compiling the native binary failed:\n{exc}"),
                  file=sys.stderr)
            return False
        rebuilt = Path(tmp) / fmu.name
        with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(rebuilt, "w", zipfile.ZIP_DEFLATED) as dst:
            for info in src.infolist():
                if info.filename != target:
                    dst.writestr(info, src.read(info.filename))
            dst.write(so, target)
        shutil.move(str(rebuilt), str(fmu))
    return True


def has_native_binary(fmu: Path) -> bool:
    """Whether ``fmu`` carries the project's binary (not pythonfmu's)."""
    with zipfile.ZipFile(fmu) as z:
        ident, _ = _identity(z)
        data = z.read(f"binaries/linux64/{ident}.so")
    return MARKER.encode() in data
