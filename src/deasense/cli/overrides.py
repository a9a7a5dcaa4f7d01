"""Checking what the command line asks for before any master runs.

The three masters would each fail differently on a bad request (the runner with an
``FMICallException`` traceback when an output is set, silently when a connected input is
set; the cores with "unknown parameter"; the stock master somewhere inside fmpy), so the
CLI answers every one of them here, in one line, before running: a missing or mistyped
.ssp, and ``--set`` / ``--parameter-set`` entries that are not parameters.  Values are
converted with the parameter's declared type and checked against its declared range (the
cores' :class:`~deasense.core.params.Param`, the same declarations the FMUs are built from).
"""
from __future__ import annotations

import difflib
import os
import zipfile
from pathlib import Path

from ..core.errors import ParameterError
from ..fmu.table import BY_NAME


class UsageError(Exception):
    """A request the CLI refuses before running; the message is one line for the user."""


def _close(word, choices, n=1):
    lower = {c.lower(): c for c in choices}
    if word.lower() in lower:
        return [lower[word.lower()]]
    return [lower[m] for m in difflib.get_close_matches(word.lower(), list(lower), n=n, cutoff=0.6)]


def check_ssp(path, ssp_dir: Path) -> Path:
    """``path`` if it is an .ssp archive; else a UsageError naming what exists."""
    path = Path(path)
    if path.is_file():
        if not zipfile.is_zipfile(path):
            raise UsageError(f"{path} is not an .ssp archive (a bare .ssd has no FMUs to run; "
                             "`deasense build` packs the runs into ssp/)")
        return path
    if path.is_dir():
        raise UsageError(f"{path} is a folder; give one of its .ssp files "
                         f"({', '.join(sorted(p.name for p in path.glob('*.ssp'))) or 'it holds none'})")
    folder = path.parent if path.parent.is_dir() and any(path.parent.glob("*.ssp")) else ssp_dir
    runs = sorted(p.stem for p in folder.glob("*.ssp"))
    shown = os.path.relpath(folder) if folder.is_absolute() else str(folder)
    if not runs:
        raise UsageError(f"{path} does not exist, and {shown}/ holds no .ssp files: build them with "
                         "`deasense build` (or give --root DIR)")
    hint = _close(path.stem, runs)
    guess = f"; did you mean {os.path.join(shown, hint[0] + '.ssp')}?" if hint else ""
    raise UsageError(f"{path} does not exist{guess} (the runs in {shown}/: {', '.join(runs)})")


def _component_core(structure, comp):
    ident = os.path.splitext(os.path.basename(structure.components[comp].source))[0]
    spec = BY_NAME.get(ident)
    if spec is None:
        raise UsageError(f"component {comp!r} is an FMU ({ident}) that this project does not know")
    return spec, spec.load_core()


def convert(param, raw):
    """A command-line string (or a number) as the parameter's declared type, range-checked."""
    value = raw
    if isinstance(raw, str):
        text = raw.strip()
        try:
            value = int(text) if param.integer else float(text)
        except ValueError:
            try:
                value = float(text)   # "2.0" for an integer: Param.check accepts whole numbers
            except ValueError:
                kind = "an integer" if param.integer else "a real number"
                raise ParameterError(f"{raw!r} is not {kind}") from None
    return param.check(value)


def check_overrides(structure, overrides: dict, source: str = "--set") -> dict:
    """``{"component.variable": value}`` with every value of the parameter's declared type.

    Refuses, in one line each: an unknown component or variable (with the close match), an
    output, an input (a connected one gets its value from the connection at every step; an
    unconnected one is not a parameter either), a value of the wrong type or out of range.
    """
    out = {}
    components = list(structure.components)
    for full, raw in overrides.items():
        comp, _, var = str(full).strip().partition(".")
        shown = f"{source} {full}={raw}" if source == "--set" else f"{source}: {full} = {raw}"
        if comp not in structure.components or not var:
            hint = _close(comp, components)
            guess = f"; did you mean {hint[0]}?" if hint and var else ""
            raise UsageError(f"{shown}: the system has no component {comp!r}{guess} (write "
                             f"component.variable; components: {', '.join(components)})")
        spec, core = _component_core(structure, comp)
        params = {p.name: p for p in core.PARAMETERS}
        if var in params:
            try:
                out[f"{comp}.{var}"] = convert(params[var], raw)
            except ParameterError as exc:
                raise UsageError(f"{shown}: {exc}") from None
            continue
        only = f"{source} changes parameters only (`deasense variables fmus/{spec.name}.fmu` lists them)"
        if var in {s.name for s in core.OUTPUTS}:
            raise UsageError(f"{shown}: {comp}.{var} is an output of {spec.name}, computed by the "
                             f"FMU; {only}")
        if var in {s.name for s in core.INPUTS}:
            src = [f"{a}.{ac}" for a, ac, b, bc in structure.connections if (b, bc) == (comp, var)]
            how = (f"connected to {src[0]}, which sets it at every step" if src
                   else "not connected in this system")
            raise UsageError(f"{shown}: {comp}.{var} is an input of {spec.name}, {how}; {only}")
        hint = _close(var, list(params))
        guess = f"; did you mean {hint[0]}?" if hint else ""
        raise UsageError(f"{shown}: {comp} ({spec.name}) has no variable {var!r}{guess} "
                         f"(`deasense variables fmus/{spec.name}.fmu` lists them)")
    return out


def parse_set(items) -> dict:
    """``["comp.var=value", ...]`` -> ``{"comp.var": "value"}`` (strings; see check_overrides)."""
    out = {}
    for item in items or ():
        if "=" not in item:
            raise UsageError(f"--set expects component.variable=value, got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    return out
