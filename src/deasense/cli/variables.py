"""``deasense variables``: the variable table of an FMU's model description (Markdown)."""
from __future__ import annotations

from pathlib import Path

from fmpy import read_model_description

from ..cosim.ssp import open_zip, read_member
from .overrides import UsageError


def add_parser(sub):
    """Register ``deasense variables``."""
    v = sub.add_parser("variables", help="print the variable table of an FMU (markdown)")
    v.add_argument("fmu")
    v.set_defaults(func=cmd_variables)
    return v


def variable_table(fmu_path) -> str:
    """Markdown table of an FMU's variables, from its model description."""
    with open_zip(fmu_path) as z:       # one line for a file that is no FMU (ArchiveError)
        read_member(z, "modelDescription.xml", str(fmu_path))
    md = read_model_description(str(fmu_path))
    fmt = lambda x: "" if x is None else str(x).replace("|", "/")  # noqa: E731
    order = {"input": 0, "output": 1, "parameter": 2}
    lines = ["| name | causality | type | unit | start | min | max | description |",
             "|---|---|---|---|---|---|---|---|"]
    for v in sorted(md.modelVariables, key=lambda v: (order.get(v.causality, 3), v.valueReference)):
        lines.append(f"| `{v.name}` | {v.causality} | {v.type} | {fmt(v.unit)} | {fmt(v.start)} | "
                     f"{fmt(v.min)} | {fmt(v.max)} | {fmt(v.description)} |")
    return "\n".join(lines)


def cmd_variables(args):
    """Print the table."""
    if not Path(args.fmu).is_file():
        raise UsageError(f"{args.fmu} does not exist")
    print(variable_table(args.fmu))
    return 0
