"""Compile the project's native FMI binary and put it into a built FMU.

pythonfmu (FMI 2.0) or pythonfmu3 (FMI 3.0) builds the FMU (model description,
resources, its own binary); then :func:`install_native_binary` compiles the C sources
beside this file for that FMU (its modelIdentifier and GUID / instantiation token
compiled in) with the machine's C compiler against the FMI headers that fmpy ships, and
replaces ``binaries/linux64/<modelIdentifier>.so`` (FMI 2) or
``binaries/x86_64-linux/<modelIdentifier>.so`` (FMI 3).  The sources are one code base:
the version-neutral parts (:data:`SHARED`) and a thin front end per FMI version
(:data:`FRONT_END`).  Without a compiler (or on a platform other than x86-64 Linux) the
FMU keeps pythonfmu's binary and a warning says what that costs.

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

HERE = Path(__file__).resolve().parent
#: the version-neutral parts, in every binary: Python start-up and libpython discovery,
#: resource locations, the registries of live pointers, the instance's life cycle,
#: values, FMU states, logging
SHARED = ("text.c", "python_runtime.c", "resources.c", "registry.c", "instance.c", "values.c",
          "state.c", "logging.c")
#: FMI version -> its front end (the exported fmiX functions)
FRONT_END = {2: "fmi2_frontend.c", 3: "fmi3_frontend.c"}
#: exported by the binary; tells it from pythonfmu's / pythonfmu3's
MARKERS = {2: "deasense_fmi2_binary", 3: "deasense_fmi3_binary"}
MARKER = MARKERS[2]
#: where the FMI version keeps the x86-64 Linux binary
BINARY_DIR = {2: "binaries/linux64", 3: "binaries/x86_64-linux"}
_HEADER = {2: "fmi2Functions.h", 3: "fmi3Functions.h"}
_EXPORTER = {2: "pythonfmu 0.7.0's binary", 3: "pythonfmu3's binary"}
_EXPORTER_COST = {
    2: "crashes on percent-encoded resource paths, reports errors as fmi2Fatal/fmi2Discard "
       "and logs nothing with loggingOn=false",
    3: "ignores the start time, reports an unknown value reference as fmi3OK, errors as "
       "fmi3Discard/fmi3Fatal and accepts invalid parameters until the first step",
}

FALLBACK_WARNING = (
    "WARNING: {fmu}: {reason}; it keeps {exporter}, which does not load in hosts without "
    "libpython (fmusim, OMSimulator, ...), {cost}. "
    "Install gcc (Debian/Ubuntu: apt install gcc) and run `deasense build` again.")


def sources(fmi: int) -> list[Path]:
    """The C files compiled into the binary of FMI version ``fmi``."""
    return [HERE / name for name in (*SHARED, FRONT_END[fmi])]


class CompileError(RuntimeError):
    """The native binary could not be compiled (the message holds the command and its output)."""


def fmi_headers(fmi: int) -> Path | None:
    """The folder holding fmi2Functions.h / fmi3Functions.h: fmpy's copy of the standard
    headers."""
    try:
        import fmpy
    except ImportError:
        return None
    folder = Path(fmpy.__file__).resolve().parent / "c-code"
    return folder if (folder / _HEADER[fmi]).exists() else None


def fmi2_headers() -> Path | None:
    """The folder holding fmi2Functions.h."""
    return fmi_headers(2)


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


def compile_binary(model_identifier: str, guid: str, out: Path, cc: list[str] | None = None,
                   fmi: int = 2) -> Path:
    """Compile the FMI ``fmi`` binary for one FMU into ``out``; raises CompileError with the
    compiler's output."""
    cc = cc or find_compiler()
    if not cc:
        raise CompileError("no C compiler found (gcc, cc or $CC)")
    headers = fmi_headers(fmi)
    if headers is None:
        raise CompileError(f"the FMI {fmi} headers (fmpy/c-code/{_HEADER[fmi]}) were not found")
    cmd = [*cc, "-shared", "-fPIC", "-O2", "-std=gnu11", "-fvisibility=hidden", "-Wall",
           f"-I{headers}", f"-I{HERE}",
           f"-DDEASENSE_MODEL_IDENTIFIER={_c_string(model_identifier)}",
           f"-DDEASENSE_GUID={_c_string(guid)}",
           "-Wl,--no-undefined", "-o", str(out), *map(str, sources(fmi)),
           *_old_glibc_libraries(cc), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0 or not Path(out).exists():
        raise CompileError(f"{' '.join(cmd)}\n{proc.stdout}{proc.stderr}")
    return Path(out)


def _identity(z: zipfile.ZipFile) -> tuple[int, str, str]:
    """(FMI major version, modelIdentifier, GUID or instantiation token) of a built FMU."""
    root = ET.fromstring(z.read("modelDescription.xml"))
    fmi = 3 if root.get("fmiVersion", "").startswith("3") else 2
    cs = root.find("CoSimulation")
    if cs is None:
        raise CompileError("the FMU has no CoSimulation interface")
    token = root.get("instantiationToken") if fmi == 3 else root.get("guid")
    return fmi, cs.get("modelIdentifier"), token


def _fallback(fmu: Path, fmi: int, reason: str) -> bool:
    print(FALLBACK_WARNING.format(fmu=fmu.name, reason=reason, exporter=_EXPORTER[fmi],
                                  cost=_EXPORTER_COST[fmi]), file=sys.stderr)
    return False


def _replace_member(fmu: Path, member: str, data_file: Path, tmp: Path) -> None:
    """Rewrites the zip ``fmu`` with ``member`` replaced by ``data_file`` (whole or not at all)."""
    rebuilt = tmp / fmu.name
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(rebuilt, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            if info.filename != member:
                dst.writestr(info, src.read(info.filename))
        dst.write(data_file, member)
    shutil.move(str(rebuilt), str(fmu))


def install_native_binary(fmu: Path) -> bool:
    """Replace pythonfmu's (FMI 2) or pythonfmu3's (FMI 3) x86-64 Linux binary in ``fmu``
    by the project's; False (with a warning on stderr) where that is not possible and the
    exporter's binary stays."""
    fmu = Path(fmu)
    with zipfile.ZipFile(fmu) as z:
        fmi, ident, guid = _identity(z)
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        return _fallback(fmu, fmi, "the native binary is built for x86-64 Linux only (this is "
                         f"{platform.system()} {platform.machine()})")
    cc = find_compiler()
    if cc is None:
        return _fallback(fmu, fmi, "$CC (" + os.environ["CC"] + ") not found" if "CC" in os.environ
                         else "no C compiler (gcc or cc) found")
    with tempfile.TemporaryDirectory(prefix="deasense_native_") as tmp:
        so = Path(tmp) / f"{ident}.so"
        try:
            compile_binary(ident, guid, so, cc, fmi)
        except CompileError as exc:
            return _fallback(fmu, fmi, f"compiling the native binary failed:\n{exc}")
        _replace_member(fmu, f"{BINARY_DIR[fmi]}/{ident}.so", so, Path(tmp))
    return True


def has_native_binary(fmu: Path) -> bool:
    """Whether ``fmu`` carries the project's binary (not pythonfmu's or pythonfmu3's)."""
    with zipfile.ZipFile(fmu) as z:
        fmi, ident, _ = _identity(z)
        data = z.read(f"{BINARY_DIR[fmi]}/{ident}.so")
    return MARKERS[fmi].encode() in data
