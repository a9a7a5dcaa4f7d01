"""Reading and writing the SSP 1.0 files of the project (no FMI, no numpy).

fmpy's ``read_ssd`` validates the schema and lists components, connectors and
connections, but it neither applies ParameterBindings nor reads the
DefaultExperiment.  This module reads both, the way libcosim does:

* component-level ``ssd:ParameterBinding`` with inline ``ssd:ParameterValues`` or a
  ``source`` .ssv file (names relative to the component, no prefix);
* ``ssd:DefaultExperiment`` ``startTime``/``stopTime`` and the step size from the
  Open Simulation Platform annotation ``osp:FixedStepAlgorithm baseStepSize``
  (SSP 1.0 has no step-size attribute; libcosim reads this annotation).

Untrusted archives.  An .ssp is a zip file from anywhere; opening it (every master
does it through :func:`read_ssp` and :func:`safe_extract`) must not write outside the
run's temporary folder nor exhaust memory or disk.  The rules, the same for every
master (runner, cores, stock, libcosim):

* the archive must be a readable zip (a truncated download is an :class:`ArchiveError`);
* every member name is a relative path inside the archive (no absolute path, no drive,
  no ``..`` segment, no backslash), and its declared decompressed size is at most
  ``MAX_MEMBER_BYTES``; all members together at most ``MAX_TOTAL_BYTES`` (zipfile
  enforces the declared sizes while reading, so a lying header cannot exceed them);
* ``SystemStructure.ssd`` (at most ``MAX_SSD_BYTES``) is validated against the SSP 1.0
  schema (fmpy's copy of SystemStructureDescription.xsd) when it is read;
* component names are plain names (no path separator, not ``.``/``..``, no control
  character): the masters name temporary files by a counter, never after a name, and
  a name that looks like a path is refused rather than trusted downstream;
* every ``source`` (FMU, .ssv) is a relative path that stays inside the archive (or,
  for a bare .ssd, inside its folder) and names a member that exists.

Each violation raises :class:`ArchiveError` with a one-line message naming the archive.
So does every number read from an SSD or an .ssv that is not one (a Real that is not a
finite number, an Integer that is not whole: file, parameter and value named), and every
connection whose element or connector does not exist.
"""
from __future__ import annotations

import math
import os
import posixpath
import shutil
import zipfile
from dataclasses import dataclass, field
from xml.etree import ElementTree as ET

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)

OSP_ANNOTATION = "com.opensimulationplatform"

#: Limits on what an archive may unpack to (bytes).  Our FMUs are ~0.2 MB, an SSD ~10 kB.
MAX_MEMBER_BYTES = 256 * 2**20
MAX_TOTAL_BYTES = 1024 * 2**20
MAX_SSD_BYTES = 16 * 2**20
SSD_NAME = "SystemStructure.ssd"


class ArchiveError(ValueError):
    """An .ssp (or an FMU inside it) that is malformed or unsafe to open; one-line message."""


@dataclass
class Connector:
    name: str
    kind: str  # "input" | "output" | "parameter"
    type: str = "Real"
    unit: str | None = None


@dataclass
class Component:
    name: str
    source: str
    connectors: list[Connector] = field(default_factory=list)
    parameters: dict = field(default_factory=dict)  # name -> int | float | bool | str


@dataclass
class Experiment:
    start_time: float = 0.0
    stop_time: float | None = None
    step_size: float | None = None


@dataclass
class SystemStructure:
    name: str
    components: dict[str, Component]
    connections: list[tuple[str, str, str, str]]  # (start element, start connector, end element, end connector)
    experiment: Experiment


def _q(tag: str) -> str:
    prefix, local = tag.split(":")
    return f"{{{NS[prefix]}}}{local}"


_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")


def _real(raw, where: str, what: str) -> float:
    """A finite float from an attribute, or ArchiveError naming where it was read."""
    try:
        value = float(raw)
    except (TypeError, ValueError):
        raise ArchiveError(f"{where}: {what}: {raw!r} is not a number") from None
    if not math.isfinite(value):
        raise ArchiveError(f"{where}: {what}: {raw!r} is not a finite number")
    return value


def parse_parameter_set(root: ET.Element, where: str = "parameter set") -> dict:
    """``{name: value}`` of an ``ssv:ParameterSet`` element (Real, Integer, Boolean, String).

    Every value is checked: a Real that is not a finite number, an Integer that is not a
    whole number, a Boolean other than true/false/1/0, a parameter without a name, with
    no value or given twice is an :class:`ArchiveError` naming ``where`` (the file), the
    parameter and the value.
    """
    values = {}
    for par in root.iter(_q("ssv:Parameter")):
        name = par.get("name")
        if not name:
            raise ArchiveError(f"{where}: a parameter without a name")
        if name in values:
            raise ArchiveError(f"{where}: parameter {name!r} is given twice")
        typed = [child for child in par if child.tag.split("}")[-1] in _TYPES]
        if len(typed) != 1:
            raise ArchiveError(f"{where}: parameter {name!r} has {len(typed)} typed values "
                               f"(one of {', '.join(_TYPES)} expected)")
        child = typed[0]
        tag = child.tag.split("}")[-1]
        raw = child.get("value")
        if raw is None:
            raise ArchiveError(f"{where}: parameter {name!r}: its {tag} has no value")
        if tag == "Real":
            values[name] = _real(raw, where, f"parameter {name!r} (Real)")
        elif tag in ("Integer", "Enumeration"):
            try:
                values[name] = int(raw.strip())
            except ValueError:
                raise ArchiveError(f"{where}: parameter {name!r} ({tag}): {raw!r} is not a "
                                   f"whole number") from None
        elif tag == "Boolean":
            text = raw.strip().lower()
            if text not in ("true", "false", "1", "0"):
                raise ArchiveError(f"{where}: parameter {name!r} (Boolean): {raw!r} is not "
                                   f"true, false, 1 or 0")
            values[name] = text in ("true", "1")
        else:
            values[name] = raw
    return values


def _xml(text: bytes, where: str) -> ET.Element:
    try:
        return ET.fromstring(text)
    except ET.ParseError as exc:
        raise ArchiveError(f"{where}: not well-formed XML: {_one_line(exc)}") from None


def read_ssv(path_or_bytes, where: str | None = None) -> dict:
    """``{name: value}`` of an .ssv file (path or bytes); ArchiveError (naming the file,
    the parameter and the value) for anything that is not a valid SSV parameter set."""
    if isinstance(path_or_bytes, (bytes, bytearray)):
        where = where or "parameter set"
        text = bytes(path_or_bytes)
    else:
        where = where or os.fspath(path_or_bytes)
        try:
            with open(path_or_bytes, "rb") as f:
                text = f.read(MAX_SSD_BYTES + 1)
        except OSError as exc:
            raise ArchiveError(f"{where}: cannot be read: {_one_line(exc.strerror or exc)}") \
                from None
        if len(text) > MAX_SSD_BYTES:
            raise ArchiveError(f"{where}: larger than {MAX_SSD_BYTES} bytes")
    root = _xml(text, where)
    if root.tag != _q("ssv:ParameterSet"):
        raise ArchiveError(f"{where}: not an SSV parameter set (its root element is "
                           f"{root.tag.split('}')[-1]!r}, not ParameterSet)")
    return parse_parameter_set(root, where)


def _need(element, tag: str, where: str, inside: str):
    found = element.find(_q(tag)) if element is not None else None
    if found is None:
        raise ArchiveError(f"{where}: no {tag.split(':')[1]} element in {inside}")
    return found


def parse_ssd(text: bytes, read_resource=None, where: str = "SystemStructure.ssd") -> SystemStructure:
    """Parse SystemStructure.ssd; ``read_resource(relpath) -> bytes`` resolves ``source`` .ssv files.

    Every number (start and stop time, step size, parameter values) and every reference
    (a connection's elements and connectors) is checked; a violation is an
    :class:`ArchiveError` naming ``where``, the element and the value.
    """
    root = _xml(text, where)
    if root.tag != _q("ssd:SystemStructureDescription"):
        raise ArchiveError(f"{where}: not an SSP system structure (its root element is "
                           f"{root.tag.split('}')[-1]!r})")
    system = _need(root, "ssd:System", where, "SystemStructureDescription")
    components = {}
    for comp in _need(system, "ssd:Elements", where, "System").findall(_q("ssd:Component")):
        c = Component(name=comp.get("name"), source=comp.get("source"))
        if not c.name:
            raise ArchiveError(f"{where}: a component without a name")
        if c.name in components:
            raise ArchiveError(f"{where}: component {c.name!r} is declared twice")
        conns = comp.find(_q("ssd:Connectors"))
        if conns is not None:
            for con in conns.findall(_q("ssd:Connector")):
                typ, unit = "Real", None
                for child in con:
                    tag = child.tag.split("}")[-1]
                    if tag in _TYPES:
                        typ, unit = tag, child.get("unit")
                if not con.get("name"):
                    raise ArchiveError(f"{where}: component {c.name}: a connector without a name")
                c.connectors.append(Connector(con.get("name"), con.get("kind"), typ, unit))
        bindings = comp.find(_q("ssd:ParameterBindings"))
        if bindings is not None:
            for b in bindings.findall(_q("ssd:ParameterBinding")):
                prefix = b.get("prefix", "")
                if b.get("source"):
                    if read_resource is None:
                        raise ArchiveError(f"{where}: component {c.name}: binding source "
                                           f"{b.get('source')} cannot be resolved without the "
                                           "archive")
                    values = read_ssv(read_resource(b.get("source")),
                                      where=f"{where}: component {c.name}: {b.get('source')}")
                else:
                    pv = b.find(_q("ssd:ParameterValues"))
                    values = (parse_parameter_set(pv, f"{where}: component {c.name}: binding")
                              if pv is not None else {})
                for name, value in values.items():
                    if prefix and name.startswith(prefix):
                        name = name[len(prefix):]
                    c.parameters[name] = value
        components[c.name] = c
    connections = []
    conns = system.find(_q("ssd:Connections"))
    if conns is not None:
        for con in conns.findall(_q("ssd:Connection")):
            ends = (con.get("startElement"), con.get("startConnector"),
                    con.get("endElement"), con.get("endConnector"))
            for element, connector in (ends[:2], ends[2:]):
                comp = components.get(element)
                if comp is None:
                    raise ArchiveError(f"{where}: connection {_arrow(ends)}: no component "
                                       f"{element!r}")
                if not connector or (comp.connectors and
                                     connector not in {k.name for k in comp.connectors}):
                    raise ArchiveError(f"{where}: connection {_arrow(ends)}: component "
                                       f"{element} has no connector {connector!r}")
            connections.append(ends)
    exp = Experiment()
    de = root.find(_q("ssd:DefaultExperiment"))
    if de is not None:
        exp.start_time = _real(de.get("startTime", 0.0), where, "DefaultExperiment startTime")
        if de.get("stopTime") is not None:
            exp.stop_time = _real(de.get("stopTime"), where, "DefaultExperiment stopTime")
        for ann in de.iter(_q("ssc:Annotation")):
            if ann.get("type") == OSP_ANNOTATION:
                fixed = ann.find(f"{_q('osp:Algorithm')}/{_q('osp:FixedStepAlgorithm')}")
                if fixed is not None:
                    exp.step_size = _real(fixed.get("baseStepSize"), where,
                                          "osp:FixedStepAlgorithm baseStepSize")
    return SystemStructure(system.get("name"), components, connections, exp)


def _arrow(ends) -> str:
    return f"{ends[0]}.{ends[1]} -> {ends[2]}.{ends[3]}"


def _one_line(text) -> str:
    return " ".join(str(text).split())


def check_member_name(name: str, where: str) -> str:
    """``name`` normalised, or ArchiveError if it would leave the archive's folder."""
    if not name or "\\" in name or "\x00" in name or name.startswith("/") or \
            (len(name) > 1 and name[1] == ":"):
        raise ArchiveError(f"{where}: member {name!r} is not a relative path inside the archive")
    norm = posixpath.normpath(name)
    if norm == ".." or norm.startswith("../") or norm.startswith("/"):
        raise ArchiveError(f"{where}: member {name!r} leaves the archive")
    if any(part == ".." for part in name.split("/")):
        raise ArchiveError(f"{where}: member {name!r} contains '..'")
    return norm


def check_zip(z: zipfile.ZipFile, where: str, max_member: int | None = None,
              max_total: int | None = None) -> None:
    """Refuse unsafe member names and declared sizes above the limits (see the module doc)."""
    max_member = MAX_MEMBER_BYTES if max_member is None else max_member
    max_total = MAX_TOTAL_BYTES if max_total is None else max_total
    total = 0
    for info in z.infolist():
        check_member_name(info.filename, where)
        if info.file_size > max_member:
            raise ArchiveError(f"{where}: member {info.filename} unpacks to {info.file_size} bytes, "
                               f"above the limit of {max_member} bytes per member")
        total += info.file_size
        if total > max_total:
            raise ArchiveError(f"{where}: the members unpack to more than {max_total} bytes")


def open_zip(path, where: str | None = None) -> zipfile.ZipFile:
    """``zipfile.ZipFile(path)`` checked by :func:`check_zip`; ArchiveError if unreadable."""
    where = where or os.fspath(path)
    try:
        z = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError) as exc:
        raise ArchiveError(f"{where}: not a readable zip archive (truncated or corrupt?): "
                           f"{_one_line(exc)}") from None
    try:
        check_zip(z, where)
    except BaseException:
        z.close()
        raise
    return z


def read_member(z: zipfile.ZipFile, name: str, where: str, limit: int | None = None) -> bytes:
    """The bytes of one member, within ``limit``; ArchiveError for a missing or corrupt one."""
    limit = MAX_MEMBER_BYTES if limit is None else limit
    try:
        info = z.getinfo(name)
    except KeyError:
        raise ArchiveError(f"{where}: {name} is not in the archive") from None
    if info.file_size > limit:
        raise ArchiveError(f"{where}: member {name} unpacks to {info.file_size} bytes, above the "
                           f"limit of {limit} bytes")
    try:
        return z.read(info)
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as exc:
        raise ArchiveError(f"{where}: member {name} cannot be read (truncated or corrupt?): "
                           f"{_one_line(exc)}") from None


def safe_extract(archive, dest, where: str | None = None) -> str:
    """Extract a zip (path or file object, e.g. an FMU) into ``dest`` under the module's rules.

    Files are written only below ``dest``, each within the size limits (counted while
    copying, not only from the headers).  Returns ``dest``.
    """
    where = where or os.fspath(archive) if not hasattr(archive, "read") else (where or "archive")
    z = open_zip(archive, where)
    dest = os.path.abspath(os.fspath(dest))
    with z:
        for info in z.infolist():
            norm = check_member_name(info.filename, where)
            target = os.path.abspath(os.path.join(dest, *norm.split("/")))
            if os.path.commonpath([dest, target]) != dest:
                raise ArchiveError(f"{where}: member {info.filename!r} leaves the target folder")
            if info.is_dir():
                os.makedirs(target, exist_ok=True)
                continue
            os.makedirs(os.path.dirname(target), exist_ok=True)
            written = 0
            try:
                with z.open(info) as src, open(target, "wb") as out:
                    while True:
                        chunk = src.read(1 << 20)
                        if not chunk:
                            break
                        written += len(chunk)
                        if written > MAX_MEMBER_BYTES:
                            raise ArchiveError(f"{where}: member {info.filename} exceeds "
                                               f"{MAX_MEMBER_BYTES} bytes")
                        out.write(chunk)
            except (zipfile.BadZipFile, EOFError, ValueError) as exc:
                raise ArchiveError(f"{where}: member {info.filename} cannot be read (truncated "
                                   f"or corrupt?): {_one_line(exc)}") from None
    return dest


def validate_ssd(text: bytes, where: str) -> None:
    """Validate SystemStructure.ssd against the SSP 1.0 schema (fmpy's copy of the XSD)."""
    from lxml import etree
    from fmpy.ssp.ssd import validate_tree
    parser = etree.XMLParser(resolve_entities=False, no_network=True, huge_tree=False)
    try:
        root = etree.fromstring(text, parser)
    except etree.XMLSyntaxError as exc:
        raise ArchiveError(f"{where}: SystemStructure.ssd is not well-formed XML: "
                           f"{_one_line(exc)}") from None
    try:
        validate_tree(root, "SystemStructureDescription.xsd")
    except Exception as exc:
        lines = [ln for ln in str(exc).splitlines()[1:] if ln.strip()]
        first = lines[0] if lines else str(exc)
        more = f" (and {len(lines) - 1} more)" if len(lines) > 1 else ""
        raise ArchiveError(f"{where}: SystemStructure.ssd does not validate against the SSP "
                           f"schema: {_one_line(first)}{more}") from None


def check_component_name(name, where: str) -> None:
    """Refuse a component name that is not a plain name (no path, no control characters)."""
    if not name or name in (".", "..") or "/" in name or "\\" in name or \
            any(ord(ch) < 32 for ch in name):
        raise ArchiveError(f"{where}: component name {name!r} is not a plain name "
                           f"(no path separators, '.', '..' or control characters)")


def check_source(source, where: str, component: str) -> str:
    """A component's or binding's ``source``, normalised; ArchiveError if it leaves the archive."""
    if not source:
        raise ArchiveError(f"{where}: component {component} has no source")
    if "://" in source or source.startswith("file:"):
        raise ArchiveError(f"{where}: component {component}: source {source!r} is not inside "
                           f"the archive (URIs are not followed)")
    try:
        return check_member_name(source, where)
    except ArchiveError:
        raise ArchiveError(f"{where}: component {component}: source {source!r} leaves the "
                           f"archive") from None


def _checked(structure: SystemStructure, where: str, members=None) -> SystemStructure:
    for name, comp in structure.components.items():
        check_component_name(name, where)
        comp.source = check_source(comp.source, where, name)
        if members is not None and comp.source not in members:
            raise ArchiveError(f"{where}: component {name}: its FMU {comp.source} is not in the "
                               f"archive")
    return structure


def read_ssp(path: str | os.PathLike, validate: bool = True) -> SystemStructure:
    """Parse the SSD inside an .ssp archive (or a bare .ssd file), resolving .ssv sources.

    Applies the rules of the module docstring (schema validation unless ``validate`` is
    False); every violation is an :class:`ArchiveError`.
    """
    path = os.fspath(path)
    if path.endswith(".ssd"):
        base = os.path.dirname(os.path.abspath(path))
        try:
            with open(path, "rb") as f:
                text = f.read(MAX_SSD_BYTES + 1)
        except OSError as exc:
            raise ArchiveError(f"{path}: cannot be read: {_one_line(exc.strerror or exc)}") \
                from None
        if len(text) > MAX_SSD_BYTES:
            raise ArchiveError(f"{path}: larger than {MAX_SSD_BYTES} bytes")
        if validate:
            validate_ssd(text, path)

        def resource(rel):
            rel = check_source(rel, path, "binding")
            try:
                with open(os.path.join(base, *rel.split("/")), "rb") as f:
                    return f.read(MAX_SSD_BYTES)
            except OSError as exc:
                raise ArchiveError(f"{path}: binding source {rel}: cannot be read: "
                                   f"{_one_line(exc.strerror or exc)}") from None
        return _checked(parse_ssd(text, resource, where=path), path)
    with open_zip(path) as z:
        text = read_member(z, SSD_NAME, path, MAX_SSD_BYTES)
        if validate:
            validate_ssd(text, path)
        names = {check_member_name(n, path) for n in z.namelist()}
        structure = _checked(parse_ssd(text, lambda rel: read_member(
            z, check_source(rel, path, "binding"), path, MAX_SSD_BYTES), where=path), path,
            names)
        for name, comp in structure.components.items():
            # the FMUs under the same rules, for the hosts that unpack them themselves
            where = f"{path}: FMU {comp.source} of component {name}"
            with _nested(z, comp.source, where) as fmu:
                if "modelDescription.xml" not in fmu.namelist():
                    raise ArchiveError(f"{where}: no modelDescription.xml")
        return structure


def _nested(z: zipfile.ZipFile, member: str, where: str) -> zipfile.ZipFile:
    import io
    data = read_member(z, member, where)
    try:
        inner = zipfile.ZipFile(io.BytesIO(data))
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError) as exc:
        raise ArchiveError(f"{where}: not a readable zip archive: {_one_line(exc)}") from None
    try:
        check_zip(inner, where)
    except BaseException:
        inner.close()
        raise
    return inner


# ---- writing ----------------------------------------------------------------------------
def parameter_set_element(name: str, values: dict, specs: dict | None = None) -> ET.Element:
    """An ``ssv:ParameterSet`` element; ``specs`` (name -> Param) gives types and units."""
    ps = ET.Element(_q("ssv:ParameterSet"), version="1.0", name=name)
    pars = ET.SubElement(ps, _q("ssv:Parameters"))
    for pname, value in values.items():
        p = ET.SubElement(pars, _q("ssv:Parameter"), name=pname)
        local = pname.split(".")[-1]
        spec = specs.get(pname, specs.get(local)) if specs else None
        if isinstance(value, bool):
            ET.SubElement(p, _q("ssv:Boolean"), value=str(value).lower())
        elif (spec is not None and spec.integer) or (spec is None and isinstance(value, int)):
            ET.SubElement(p, _q("ssv:Integer"), value=str(int(value)))
        else:
            attrs = {"value": repr(float(value))}
            if spec is not None and spec.unit:
                attrs["unit"] = spec.unit
            ET.SubElement(p, _q("ssv:Real"), attrs)
    return ps


def to_bytes(element: ET.Element) -> bytes:
    """An ElementTree element as UTF-8 XML bytes with a declaration."""
    ET.indent(element, space="  ")
    return ET.tostring(element, encoding="utf-8", xml_declaration=True) + b"\n"
