"""Sphinx extension: one page per FMU, generated from the cores' declarations.

The model descriptions are generated from the same declarations (``deasense.fmu.table.FMUS``
and each core's ``PARAMETERS``, ``INPUTS``, ``OUTPUTS``), so a page can never disagree with
the FMU it documents; ``tests/test_docs.py`` compares the two.  The pages are written into
``docs/fmus/generated/`` when the builder starts (the folder is not committed).
"""
from __future__ import annotations

import re
from pathlib import Path

GENERATED = Path(__file__).resolve().parents[1] / "fmus" / "generated"


def _fmt(x) -> str:
    """A number as short as it stays exact to 12 digits (``1e+12``, ``0.00025``, ``5``)."""
    if x is None:
        return ""
    if isinstance(x, bool):
        return str(int(x))
    if isinstance(x, int) and abs(x) < 10**6:
        return str(x)
    short = f"{float(x):g}"
    return short if float(short) == x else f"{float(x):.12g}"


_ROLE = re.compile(r":[\w:]+:`([^`]+)`")


def _cell(text: str) -> str:
    """Text safe inside one cell of a Markdown pipe table (an RST role becomes code)."""
    return _ROLE.sub(r"`\1`", str(text)).replace("|", "\\|").replace("\n", " ")


def variable_rows(spec):
    """The FMU's variables as dicts: name, causality, type, unit, start, min, max, description.

    Inputs first, then outputs, then parameters, each in declaration order (the order of the
    model description's value references).  An integer parameter's description ends with the
    meaning of each allowed value, as the model description's does.
    """
    core = spec.load_core()
    rows = []
    for s in getattr(core, "INPUTS", ()):
        rows.append(dict(name=s.name, causality="input", type="Real", unit=s.unit,
                         start=_fmt(float(s.start)), min="", max="", description=s.description))
    for s in getattr(core, "OUTPUTS", ()):
        rows.append(dict(name=s.name, causality="output", type="Real", unit=s.unit,
                         start="", min="", max="", description=s.description))
    for p in getattr(core, "PARAMETERS", ()):
        desc = p.description
        if p.choices:
            desc += " (" + "; ".join(f"{k}: {v}" for k, v in p.choices.items()) + ")"
        rows.append(dict(name=p.name, causality="parameter",
                         type="Integer" if p.integer else "Real", unit=p.unit,
                         start=_fmt(p.default), min=_fmt(p.minimum), max=_fmt(p.maximum),
                         description=desc))
    return rows


#: the page's tables: causality -> (heading, columns)
TABLES = {
    "input": ("Inputs", ("name", "unit", "start", "description")),
    "output": ("Outputs", ("name", "unit", "description")),
    "parameter": ("Parameters", ("name", "type", "unit", "start", "min", "max", "description")),
}
_HEAD = {"start": "default"}


def fmu_page(spec) -> str:
    """The Markdown page of one FMU: what it is, where it sits, a table per causality."""
    rows = variable_rows(spec)
    core = spec.load_core()
    count = {c: sum(r["causality"] == c for r in rows) for c in TABLES}
    lines = [
        f"# {spec.name}", "",
        spec.description, "",
        f"- file: `fmus/{spec.name}.fmu` (FMI 2.0 co-simulation), `fmus/fmi3/{spec.name}.fmu` "
        "(FMI 3.0)",
        f"- component name in the project's SSP systems: `{spec.component}`",
        f"- model: {{py:class}}`{core.__module__}.{core.__qualname__}`",
        f"- {count['input']} inputs, {count['output']} outputs, {count['parameter']} parameters; "
        "SI units; the ranges are inclusive and checked when the FMU leaves initialization "
        "(an out-of-range value is `fmi2Error` naming the parameter)", "",
        "Change a parameter of a system run with `--set "
        f"{spec.component}.NAME=VALUE` (`deasense run`, `deasense sweep`) or "
        f"`parameters={{\"{spec.component}.NAME\": value}}` (`run_ssp`). Every output is "
        "valid after initialization and after each step, at the step's end time.", "",
    ]
    for causality, (heading, columns) in TABLES.items():
        mine = [r for r in rows if r["causality"] == causality]
        if not mine:
            continue
        lines += [f"## {heading}", "", "```{rst-class} fmu-variables", "```", "",
                  "| " + " | ".join(_HEAD.get(c, c) if causality == "parameter" else c
                                    for c in columns) + " |",
                  "|" + "---|" * len(columns)]
        for r in mine:
            cells = [f"`{r['name']}`"] + [_cell(r[c]) for c in columns[1:]]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def write_pages(app=None) -> list[Path]:
    """Write ``docs/fmus/generated/<name>.md`` for every FMU; an unchanged page is not touched
    (so Sphinx does not rebuild it)."""
    from deasense.fmu.table import FMUS
    GENERATED.mkdir(parents=True, exist_ok=True)
    written = []
    for spec in FMUS:
        path = GENERATED / f"{spec.name}.md"
        text = fmu_page(spec)
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
        written.append(path)
    for stale in set(GENERATED.glob("*.md")) - set(written):
        stale.unlink()
    return written


def setup(app):
    """Register the page generator at the start of every build."""
    app.connect("builder-inited", write_pages)
    return {"parallel_read_safe": True, "parallel_write_safe": True, "version": "1"}
