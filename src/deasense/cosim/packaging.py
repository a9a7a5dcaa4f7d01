"""Pack the .ssp archives from the readable sources under ssp/src (used by build_fmus.py).

For each experiment of :mod:`deasense.cosim.experiments` the base SSD gets the
experiment's stop time and, per component, one inline ParameterBinding holding the
base bindings overlaid with the calibration (validation runs) and the experiment's
parameter set; the archive holds that SSD and the three FMUs under resources/.
A flat ``ssp/<name>.ssv`` with ``component.variable`` names is written beside it for
the stock call ``fmpy.ssp.simulation.simulate_ssp(..., parameter_set=read_ssv(...))``.
"""
from __future__ import annotations

import copy
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from . import ssp as sspfile
from .experiments import CLOSED_LOOP, DEFAULT, EXPERIMENTS, SYSTEMS
from .ssp import _q

DEFAULT_SSP = "DEASelfSensing"


def source_dir(ssp_dir: Path) -> Path:
    """The folder of the SSD sources (ssp/src)."""
    return Path(ssp_dir) / "src"


def experiment_values(name: str, ssp_dir: Path) -> dict:
    """``{"component.variable": value}`` an experiment binds on top of the base SSD."""
    exp = SYSTEMS[name]
    src = source_dir(ssp_dir)
    values = {}
    calib = src / "calibration.ssv"
    if exp.calibrated and calib.exists():
        values.update(sspfile.read_ssv(calib))
    values.update(sspfile.read_ssv(src / "experiments" / f"{name}.ssv"))
    return values


def _specs():
    from .system import core_classes
    return {ident: {p.name: p for p in cls.PARAMETERS} for ident, cls in core_classes().items()}


def compose_ssd(name: str, ssp_dir: Path) -> tuple[bytes, dict]:
    """The SSD text of experiment ``name`` and the flat parameter set it binds."""
    exp = SYSTEMS[name]
    base = ET.parse(source_dir(ssp_dir) / f"{exp.ssd}.ssd").getroot()
    root = copy.deepcopy(base)
    root.set("name", f"{exp.ssd}_{name}")
    de = root.find(_q("ssd:DefaultExperiment"))
    de.set("stopTime", repr(exp.stop_time))
    extra = experiment_values(name, ssp_dir)
    specs = _specs()
    structure = sspfile.parse_ssd(ET.tostring(base))
    flat = {}
    system = root.find(_q("ssd:System"))
    for comp in system.find(_q("ssd:Elements")).findall(_q("ssd:Component")):
        cname = comp.get("name")
        ident = Path(comp.get("source")).stem
        values = dict(structure.components[cname].parameters)
        for full, v in extra.items():
            c, _, var = full.partition(".")
            if c == cname:
                values[var] = v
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
    path.write_bytes(sspfile.to_bytes(sspfile.parameter_set_element(name, values, specs)))


def pack(name: str, fmu_dir: Path, ssp_dir: Path, archive_name: str | None = None) -> Path:
    """Compose experiment ``name``'s SSD and pack it with the FMUs it uses into ``ssp_dir/<name>.ssp``."""
    ssd, flat = compose_ssd(name, ssp_dir)
    target = Path(ssp_dir) / f"{archive_name or name}.ssp"
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ssd)
        for fmu in fmus_of(ssd):
            z.write(Path(fmu_dir) / f"{fmu}.fmu", f"resources/{fmu}.fmu")
    write_flat_ssv(Path(ssp_dir) / f"{archive_name or name}.ssv", name, flat)
    from fmpy.ssp.ssd import read_ssd
    read_ssd(str(target), validate=True)  # SSP 1.0 schema
    return target


def pack_all(fmu_dir: Path, ssp_dir: Path) -> list[Path]:
    """Pack every experiment's .ssp (and the default DEASelfSensing.ssp), copy ssp/src/best.ssv
    to ssp/Best.ssv; returns the paths."""
    out = [pack(name, fmu_dir, ssp_dir) for name in EXPERIMENTS]
    out.append(pack(DEFAULT, fmu_dir, ssp_dir, archive_name=DEFAULT_SSP))
    out += [pack(name, fmu_dir, ssp_dir) for name in CLOSED_LOOP]
    best = source_dir(ssp_dir) / "best.ssv"
    if best.exists():
        # issue 16: the best configuration (estimator.* only, its own calibration), to apply on
        # top of any validation .ssp; written by `python -m deasense.analysis.best --write`
        target = Path(ssp_dir) / "Best.ssv"
        target.write_bytes(best.read_bytes())
        out.append(target)
    return out
