"""Build a project folder: the FMUs of the table (FMI 2.0 and FMI 3.0) and the packed SSPs.

``deasense build [--out DIR]`` and the checkout's ``build_fmus.py`` both call
:func:`build_project`; everything comes from the installed package (the runtime modules, the
C sources of the native binary, the SSD/SSV sources), so it works in any folder::

    DIR/fmus/*.fmu                  FMI 2.0, with the project's native binary
    DIR/fmus/fmi3/*.fmu             FMI 3.0
    DIR/fmus/SelfSensingEstimator_input.csv   input file for a standalone `fmpy simulate`
    DIR/ssp/*.ssp, *.ssv            the systems of the paper's runs, Best.ssv
"""
from __future__ import annotations

import cmath
import math
from pathlib import Path

from ..files import atomic_write
from ..fmu.build import build_fmu
from ..fmu.table import BY_NAME, FMUS
from . import project as projects
from .packaging import pack_all

#: the input file of the estimator's standalone example
ESTIMATOR_INPUT = "SelfSensingEstimator_input.csv"


def write_estimator_example(dest: Path, stop: float = 0.05, h: float = 50e-6) -> Path:
    """Input file for a standalone ``fmpy simulate`` of the estimator: the exact steady
    state of a series RC (C = 0.12 nF, Rs = 1.6 MOhm) under 300 V + 100 V at 1 kHz,
    sampled at the communication points (fmpy interpolates linearly between rows)."""
    w, C, Rs = 2 * math.pi * 1000.0, 0.12e-9, 1.6e6
    i1 = 100.0 / complex(Rs, -1.0 / (w * C))
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    path = dest / ESTIMATOR_INPUT
    lines = ["time,v,i"]
    for k in range(int(round(stop / h)) + 1):
        t = k * h
        v = 300.0 + 100.0 * math.sin(w * t)
        i = abs(i1) * math.sin(w * t + cmath.phase(i1))
        lines.append(f"{t!r},{v!r},{i!r}")
    atomic_write(path, "\n".join(lines) + "\n")
    return path


def build_project(root=None, fmus=True, ssp=True, fmi3=True, names=None, echo=print) -> list[Path]:
    """Build the FMUs (``names``: some of the table's, default all) into ``root/fmus`` and
    ``root/fmus/fmi3``, and pack the SSPs into ``root/ssp``; ``echo`` gets one line per file.
    Returns the paths written."""
    project = projects.Project(Path(root).resolve()) if root is not None else projects.current()
    unknown = [n for n in names or () if n not in BY_NAME]
    if unknown:
        raise ValueError(f"unknown FMU(s) {', '.join(unknown)}; known: {', '.join(BY_NAME)}")
    chosen = [spec.name for spec in FMUS if not names or spec.name in names]
    written = []

    def note(verb, path):
        written.append(path)
        echo(f"{verb} {project.display(path)}")
    if fmus:
        for name in chosen:
            note("built", build_fmu(name, project.fmu_dir))
        note("wrote", write_estimator_example(project.fmu_dir))
        if fmi3:
            for name in chosen:
                note("built", build_fmu(name, project.fmi3_dir, fmi=3))
    if ssp:
        missing = [s.name for s in FMUS if not (project.fmu_dir / f"{s.name}.fmu").is_file()]
        if missing:
            raise FileNotFoundError(f"{project.display(project.fmu_dir)} has no "
                                    f"{', '.join(m + '.fmu' for m in missing)} to pack the SSPs "
                                    "with: run `deasense build` without --ssp-only")
        for path in pack_all(project):
            note("packed", path)
    return written
