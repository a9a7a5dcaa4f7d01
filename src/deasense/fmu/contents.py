"""What a built FMU carries, and whether a folder of FMUs holds the current package.

An FMU of this project carries the runtime modules of :mod:`deasense` it was built from in
its private package under ``resources/`` (:func:`deasense.fmu.build.runtime_files`); comparing
them with the installed package tells whether the FMUs are current, and hashing them is what
the calibration's fingerprint depends on.
"""
from __future__ import annotations

import zipfile
from pathlib import Path

from .build import PACKAGE, runtime_files
from .table import FMUS


def fmu_sources(fmu: Path) -> dict[str, bytes]:
    """``{path inside the private package: bytes}`` of the Python modules ``fmu`` carries."""
    out = {}
    with zipfile.ZipFile(fmu) as z:
        for n in z.namelist():
            parts = n.split("/")
            if (len(parts) >= 3 and parts[0] == "resources" and parts[1].startswith("_deasense_")
                    and n.endswith(".py")):
                out["/".join(parts[2:])] = z.read(n)
    return out


def fmus_are_current(fmu_dir: Path) -> bool:
    """True when every FMU of the table in ``fmu_dir`` carries exactly the runtime modules of
    the installed package (False when one is missing or unreadable)."""
    try:
        return all(fmu_sources(Path(fmu_dir) / f"{spec.name}.fmu")
                   == {p.as_posix(): (PACKAGE / p).read_bytes() for p in runtime_files(spec)}
                   for spec in FMUS)
    except (OSError, zipfile.BadZipFile):
        return False
