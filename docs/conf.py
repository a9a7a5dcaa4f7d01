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
               r"|Path|Mapping|Sequence|Iterable|Iterator|Callable|Any|Figure|ndarray"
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


def _resolve_unqualified(app, env, node, contnode):
    """A Python reference by a short name (``Result``, ``NOISE_FREE``) that the current module
    does not hold resolves to the one documented object whose full name ends with it; none
    or several: the reference stays broken and the build fails (nitpicky)."""
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "").lstrip(".~")
    if not target:
        return None
    domain = env.get_domain("py")
    hits = [name for name in domain.objects if name == target or name.endswith("." + target)]
    if len(hits) != 1:
        return None
    from sphinx.util.nodes import make_refnode
    obj = domain.objects[hits[0]]
    return make_refnode(app.builder, node["refdoc"], obj.docname, obj.node_id, contnode, hits[0])


def setup(app):
    app.connect("autodoc-process-docstring", _escape_absolute_values, priority=400)
    app.connect("missing-reference", _resolve_unqualified)
