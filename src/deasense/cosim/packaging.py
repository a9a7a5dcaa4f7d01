"""Pack the .ssp archives from the SSD/SSV sources (:mod:`deasense.cosim.project`).

For each experiment of :mod:`deasense.cosim.experiments` the base SSD gets the
experiment's stop time and, per component, one inline ParameterBinding holding the
base bindings overlaid with the calibration (validation runs) and the experiment's
parameter set; the archive holds that SSD and the FMUs it uses under resources/.
A flat ``ssp/<name>.ssv`` with ``component.variable`` names is written beside it for
the stock call ``fmpy.ssp.simulation.simulate_ssp(..., parameter_set=read_ssv(...))``.
"""
from __future__ import annotations

import copy
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from ..files import atomic_path, atomic_write
from . import project as projects
from ..fmu.table import BY_NAME
from . import ssp as sspfile
from .experiments import ACTUATOR, CLOSED_LOOP, DEFAULT, EXPERIMENTS, SYSTEMS
from .ssp import _q

DEFAULT_SSP = "DEASelfSensing"

#: parameter sets among the sources -> their copies in ssp/ (names of the interface)
SHIPPED_SETS = {"best.ssv": "Best.ssv", "paper_device.ssv": "PaperDevice.ssv",
                "paper_device_calibration.ssv": "PaperDeviceCalibration.ssv",
                "paper_device_best.ssv": "PaperDeviceBest.ssv"}

_SYSTEMS = {**SYSTEMS, **ACTUATOR}


def experiment_values(name: str, project: projects.Project | None = None) -> dict:
    """``{"component.variable": value}`` an experiment binds on top of the base SSD: the
    calibration (validation runs) overlaid with the experiment's own parameter set."""
    project = project or projects.current()
    exp = _SYSTEMS[name]
    values = {}
    calib = project.source("calibration.ssv")
    if exp.calibrated and calib.exists():
        values.update(sspfile.read_ssv(calib))
    values.update(sspfile.read_ssv(project.source(f"experiments/{name}.ssv")))
    return values


def _specs():
    from .system import core_classes
    return {ident: {p.name: p for p in cls.PARAMETERS} for ident, cls in core_classes().items()}


def compose_ssd(name: str, project: projects.Project | None = None) -> tuple[bytes, dict]:
    """The SSD text of experiment ``name`` and the flat parameter set it binds."""
    project = project or projects.current()
    exp = _SYSTEMS[name]
    base = ET.parse(project.source(f"{exp.ssd}.ssd")).getroot()
    root = copy.deepcopy(base)
    root.set("name", f"{exp.ssd}_{name}")
    de = root.find(_q("ssd:DefaultExperiment"))
    de.set("stopTime", repr(exp.stop_time))
    extra = experiment_values(name, project)
    specs = _specs()
    structure = sspfile.parse_ssd(ET.tostring(base))
    flat = {}
    system = root.find(_q("ssd:System"))
    for comp in system.find(_q("ssd:Elements")).findall(_q("ssd:Component")):
        cname = comp.get("name")
        ident = Path(comp.get("source")).stem
        values = dict(structure.components[cname].parameters)
        parts = BY_NAME[ident].parts if ident in BY_NAME else ()
        for full, v in extra.items():
            c, _, var = full.partition(".")
            if c == cname:
                values[var] = v
            elif c in parts and c not in structure.components:
                values[full] = v  # a part's parameter (estimator.calib_a0) on the FMU holding it
        unknown = [v for v in values if v not in specs[ident]]
        if unknown:
            raise ValueError(f"experiment {name}: {cname} has no parameter(s) {unknown}")
        old = comp.find(_q("ssd:ParameterBindings"))
        if old is not None:
            comp.remove(old)
        if values:
            pbs = ET.Element(_q("ssd:ParameterBindings"))
            pb = ET.SubElement(pbs, _q("ssd:ParameterBinding"))
            pv = ET.SubElement(pb, _q("ssd:ParameterValues"))
            pv.append(sspfile.parameter_set_element(f"{name}_{cname}", values, specs[ident]))
            # SSP 1.0 order inside a component: Connectors, ElementGeometry, ParameterBindings, Annotations
            children = list(comp)
            pos = len(children)
            for i, ch in enumerate(children):
                if ch.tag == _q("ssd:Annotations"):
                    pos = i
                    break
            comp.insert(pos, pbs)
        for var, v in values.items():
            flat[f"{cname}.{var}"] = (v, specs[ident][var])
    return sspfile.to_bytes(root), flat


def fmus_of(ssd: bytes) -> list[str]:
    """modelIdentifiers of the FMUs an SSD's components use, sorted."""
    structure = sspfile.parse_ssd(ssd)
    return sorted({Path(c.source).stem for c in structure.components.values()})


def write_flat_ssv(path: Path, name: str, flat: dict) -> None:
    """Write the flat parameter set of an experiment as an .ssv beside its .ssp."""
    specs = {k: spec for k, (v, spec) in flat.items()}
    values = {k: v for k, (v, spec) in flat.items()}
    atomic_write(path, sspfile.to_bytes(sspfile.parameter_set_element(name, values, specs)))


def pack(name: str, project: projects.Project | None = None, archive_name: str | None = None) -> Path:
    """Compose experiment ``name``'s SSD and pack it with the FMUs of ``project.fmu_dir`` it
    uses into ``project.ssp_dir/<name>.ssp`` (and the flat ``.ssv`` beside it)."""
    project = project or projects.current()
    fmu_dir, ssp_dir = project.fmu_dir, project.ssp_dir
    Path(ssp_dir).mkdir(parents=True, exist_ok=True)
    ssd, flat = compose_ssd(name, project)
    target = Path(ssp_dir) / f"{archive_name or name}.ssp"
    from fmpy.ssp.ssd import read_ssd
    with atomic_path(target) as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", ssd)
            for fmu in fmus_of(ssd):
                z.write(Path(fmu_dir) / f"{fmu}.fmu", f"resources/{fmu}.fmu")
        read_ssd(str(tmp), validate=True)  # SSP 1.0 schema, before it replaces the old one
    write_flat_ssv(Path(ssp_dir) / f"{archive_name or name}.ssv", name, flat)
    return target


def pack_all(project: projects.Project | None = None) -> list[Path]:
    """Pack every experiment's .ssp (and the default DEASelfSensing.ssp) into
    ``project.ssp_dir``, copy the best configuration's ``best.ssv`` to ``Best.ssv``; returns
    the paths."""
    project = project or projects.current()
    ssp_dir = project.ssp_dir
    out = [pack(name, project) for name in EXPERIMENTS]
    out.append(pack(DEFAULT, project, archive_name=DEFAULT_SSP))
    out += [pack(name, project) for name in CLOSED_LOOP]
    out += [pack(name, project) for name in ACTUATOR]
    # parameter sets that apply on top of the validation .ssp files: the best configuration
    # (estimator.* only, with its own calibration; `deasense calibrate --config best`), the
    # paper device (plant.* and amplifier.*) and its calibrations (`deasense calibrate
    # --device paper [--config best]`)
    for source, shipped in SHIPPED_SETS.items():
        src = project.source(source)
        if src.exists():
            target = Path(ssp_dir) / shipped
            atomic_write(target, src.read_bytes())
            out.append(target)
    return out
