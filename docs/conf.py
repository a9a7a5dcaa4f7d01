"""Sphinx configuration of the deasense documentation (`make docs`)."""
from __future__ import annotations

import logging
import os
import re
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(DOCS / "_ext"))

import types  # noqa: E402

import deasense  # noqa: E402  (the installed package: `make docs` installs it editable)

# `python -m deasense.cli` runs the CLI on import: the API scan must not run it
for _main in ("deasense.__main__", "deasense.cli.__main__"):
    sys.modules.setdefault(_main, types.ModuleType(_main))

project = "deasense"
author = "the deasense authors"
copyright = "2026, the deasense authors"
try:
    from importlib.metadata import version as _version
    release = _version("deasense")
except Exception:  # not installed as a distribution
    release = getattr(deasense, "__version__", "")
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
    "fmu_pages",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "**.ipynb_checkpoints", "auto_examples/*.ipynb",
                    "auto_examples/*.py", "auto_examples/*.zip", "auto_examples/*.md5",
                    "auto_examples/*.codeobj.json"]
templates_path = ["_templates"]


# ---- API reference ---------------------------------------------------------------------
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "member-order": "bysource"}
# the signatures carry the annotations; numpydoc's sections carry types and units
autodoc_typehints = "none"
autodoc_mock_imports = []
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks: set[str] = set()

# Nitpicky: a reference to something that is not documented fails the build. External and
# builtin names that the docstrings mention in roles are ignored here rather than edited.
nitpicky = True
nitpick_ignore_regex = [
    (r"py:.*", r"(numpy|np|fmpy|pythonfmu|pythonfmu3|dask|distributed|pyarrow|matplotlib"
               r"|scipy|libcosimpy|pathlib|typing|collections|concurrent|os|io|zipfile"
               r"|xml|argparse|dataclasses|enum|json)(\..*)?"),
    (r"py:.*", r"(str|int|float|bool|dict|list|tuple|set|bytes|object|callable|None"
               r"|Path|Mapping|Sequence|Iterable|Iterator|Callable|Any|Figure|ndarray|open|print"
               r"|optional|array_like|array-like|path-like|file-like)"),
]

# ---- Markdown ----------------------------------------------------------------------------
myst_enable_extensions = ["colon_fence", "dollarmath", "deflist"]
myst_heading_anchors = 3

# ---- examples (executed at every build; each runs in seconds) ----------------------------
sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": str(DOCS / "auto_examples"),
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "matplotlib_animations": False,
    "show_memory": False,
    "write_computation_times": False,
    "abort_on_example_error": True,
}
# the examples find fmus/ and ssp/ of the checkout whatever the working directory
os.environ.setdefault("DEASENSE_ROOT", str(ROOT))
# the sweep example's local Dask cluster logs every worker start at INFO
logging.getLogger("distributed").setLevel(logging.WARNING)
# ... and so do its worker processes, which read their logging level from the environment
os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "error")

# ---- HTML --------------------------------------------------------------------------------
html_theme = "furo"
html_title = f"deasense {release}"
html_static_path = ["_static"]
html_css_files = ["deasense.css"]
html_theme_options = {
    "source_repository": "",
    "navigation_with_keys": True,
}
html_show_sourcelink = False


# ---- docstrings: plain-text mathematics -----------------------------------------------------
_ABS = re.compile(r"(?<![\\`|])\|(?=[^\s|])([^|`\n]*?[^\s|\\])\|(?![|_`])")


def _is_table_row(line: str) -> bool:
    s = line.strip()
    return s.startswith(("+-", "+=")) or (s.startswith("|") and s.endswith("|") and s.count("|") >= 3)


def _escape_absolute_values(app, what, name, obj, options, lines):
    """``|dC/dt|`` in a docstring means an absolute value, not an RST substitution: escape
    the bars, except in table rows, literal blocks (after ``::``) and math directives."""
    block_indent = None  # indentation of the directive or paragraph that opened a block
    for k, line in enumerate(lines):
        indent = len(line) - len(line.lstrip())
        if block_indent is not None:
            if not line.strip() or indent > block_indent:
                continue
            block_indent = None
        if line.rstrip().endswith("::") or line.lstrip().startswith(".. math"):
            block_indent = indent
        if "|" not in line or _is_table_row(line):
            continue
        lines[k] = _ABS.sub(r"\\|\1\\|", line)


# The modules an FMU carries (core/, fmu/) are fingerprinted byte for byte by the shipped
# calibrations, so their docstrings are not edited for the site: references there that name
# a module by its former place resolve through this table, and a relative one (``.calibration``)
# against the docstring's own package first.
MOVED = {
    "deasense.params": "deasense.core.params",
    "deasense.waveforms": "deasense.core.amplifier.waveforms",
    "deasense.measurement": "deasense.core.amplifier.measurement",
    "deasense.membrane": "deasense.core.plant.membrane",
    "deasense.springs": "deasense.core.plant.springs",
    "deasense.electrodes": "deasense.core.plant.electrodes",
    "deasense.models": "deasense.core.estimator.models",
    "deasense.rls": "deasense.core.estimator.rls",
    "deasense.calibration": "deasense.core.estimator.calibration",
    "deasense.fmi.base": "deasense.fmu.fmi2.adapter",
    "deasense.fmi3.base": "deasense.fmu.fmi3.adapter",
    "deasense.experiments": "deasense.cosim.experiments",
}
#: names those docstrings give in roles that are no documented object (an attribute or method
#: of the instance, a waveform by its old name)
nitpick_ignore = [
    ("py:func", "constant"), ("py:attr", "excited"), ("py:attr", "e_drop"),
    ("py:meth", "step"), ("py:data", "OUTPUTS"), ("py:meth", "CoreAdapter3.setup_experiment"),
]
_ROLE_REF = re.compile(r"(:(?:py:)?(?:mod|class|func|meth|data|attr|obj):`)(~?)(\.[\w.]+)`")
_INDENTED_AFTER_COLON = re.compile(r"[^:]:$")


def _relative_to_own_package(app, what, name, obj, options, lines):
    """``:mod:`.calibration``` in a docstring of ``deasense.core.estimator.x`` means the
    sibling module: make it absolute when that module exists (else leave it to Sphinx)."""
    import importlib.util
    module = name if what == "module" else getattr(obj, "__module__", None) or name
    package = module.rsplit(".", 1)[0] if what != "module" or not hasattr(obj, "__path__") else module

    def absolute(m):
        target = package + m.group(3)
        try:
            found = importlib.util.find_spec(target) is not None
        except (ImportError, ValueError):
            found = False
        return f"{m.group(1)}~{target}`" if found else m.group(0)

    for k, line in enumerate(lines):
        if ":`." in line:
            lines[k] = _ROLE_REF.sub(absolute, line)


def _literal_after_colon(app, what, name, obj, options, lines):
    """A paragraph line ending in ``:`` followed by a more indented block (the formulas and
    commands of these docstrings) introduces a literal block, as ``::`` would."""
    for k in range(len(lines) - 2):
        line, blank, nxt = lines[k], lines[k + 1], lines[k + 2]
        if (_INDENTED_AFTER_COLON.search(line.rstrip()) and not blank.strip() and nxt.strip()
                and len(nxt) - len(nxt.lstrip()) > len(line) - len(line.lstrip())
                and not line.lstrip().startswith((":", "..", "-", "*"))):
            lines[k] = line.rstrip() + ":"


def _resolve_unqualified(app, env, node, contnode):
    """A Python reference by a short name (``Result``, ``NOISE_FREE``) that the current module
    does not hold resolves to the one documented object whose full name ends with it; none
    or several: the reference stays broken and the build fails (nitpicky)."""
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "").lstrip(".~")
    if not target:
        return None
    target = MOVED.get(target, target)
    for old_name, new_name in MOVED.items():  # deasense.rls.RLS -> deasense.core.estimator.rls.RLS
        if target.startswith(old_name + "."):
            target = new_name + target[len(old_name):]
    domain = env.get_domain("py")
    hits = [name for name in domain.objects if name == target or name.endswith("." + target)]
    if len(hits) != 1:
        return None
    from sphinx.util.nodes import make_refnode
    obj = domain.objects[hits[0]]
    return make_refnode(app.builder, node["refdoc"], obj.docname, obj.node_id, contnode, hits[0])


def setup(app):
    app.connect("autodoc-process-docstring", _relative_to_own_package, priority=390)
    app.connect("autodoc-process-docstring", _literal_after_colon, priority=395)
    app.connect("autodoc-process-docstring", _escape_absolute_values, priority=400)
    app.connect("missing-reference", _resolve_unqualified)
