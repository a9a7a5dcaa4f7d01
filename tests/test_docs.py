"""The documentation's promises that can be checked without building the site.

The site itself is built by `make docs` (Sphinx with -n -W: a broken cross-reference fails);
here: the generated FMU pages say what the built model descriptions say, the README stays a
front door, and the docs name concepts, not tickets.
"""
from __future__ import annotations

import importlib.util
import math
import re
from pathlib import Path

import pytest

from deasense.fmu.table import FMUS

ROOT = Path(__file__).resolve().parents[1]


def _fmu_pages():
    """The docs' FMU page generator (docs/_ext/fmu_pages.py), imported from its file."""
    spec = importlib.util.spec_from_file_location("fmu_pages", ROOT / "docs" / "_ext" / "fmu_pages.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _same_number(page: str, md) -> bool:
    if md is None:
        return page == ""
    if page == "":
        return False
    return math.isclose(float(page), float(md), rel_tol=1e-12, abs_tol=0.0)


@pytest.mark.parametrize("spec", FMUS, ids=lambda s: s.name)
def test_each_fmu_page_lists_exactly_the_model_description_variables(built, spec):
    """Every variable of the built FMU's model description is on its page with the same
    causality, type, unit, start, min, max and description, and the page has no other."""
    from fmpy import read_model_description
    md = read_model_description(str(ROOT / "fmus" / f"{spec.name}.fmu"))
    mdvars = {v.name: v for v in md.modelVariables if v.causality in ("input", "output", "parameter")}
    rows = {r["name"]: r for r in _fmu_pages().variable_rows(spec)}
    assert set(rows) == set(mdvars), sorted(set(rows) ^ set(mdvars))
    for name, v in mdvars.items():
        r = rows[name]
        assert r["causality"] == v.causality, name
        assert r["type"] == v.type, name
        assert (r["unit"] or None) == v.unit, name
        assert r["description"] == v.description, name
        if v.causality != "output":
            assert _same_number(r["start"], v.start), (name, r["start"], v.start)
        assert _same_number(r["min"], v.min), (name, r["min"], v.min)
        assert _same_number(r["max"], v.max), (name, r["max"], v.max)
    assert md.description == spec.description


@pytest.mark.parametrize("spec", FMUS, ids=lambda s: s.name)
def test_an_fmu_page_has_one_table_row_per_variable(spec):
    """Each variable is one row of its causality's table, with as many cells as the header
    (a bar inside a description does not split its cell)."""
    pages = _fmu_pages()
    text = pages.fmu_page(spec)
    cells = lambda ln: len(re.split(r"(?<!\\)\|", ln.strip())[1:-1])  # noqa: E731
    rows, header = [], None
    for ln in text.splitlines():
        if ln.startswith("| name"):
            header = cells(ln)
        elif ln.startswith("| `"):
            assert cells(ln) == header, ln
            rows.append(ln.split("`")[1])
    assert rows == [r["name"] for r in pages.variable_rows(spec)]


def test_the_readme_is_a_front_door():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    assert "make run" in text and "make test" in text and "make docs" in text
    for f in ("LICENSE", "CHANGELOG.md", "CITATION.cff"):
        assert f in text and (ROOT / f).is_file(), f


TICKET = re.compile(r"\b[Ii]ssues? (?:#?\d+)|\B#\d+\b")


def _doc_sources():
    docs = ROOT / "docs"
    for p in sorted(docs.rglob("*")):
        if p.suffix not in (".md", ".rst", ".py") or not p.is_file():
            continue
        rel = p.relative_to(docs).parts
        if rel[0] in ("_build", "auto_examples", "api") or rel[:2] == ("fmus", "generated"):
            continue  # written by the build from the sources checked here
        yield p
    yield ROOT / "README.md"
    yield ROOT / "CHANGELOG.md"
    yield from sorted((ROOT / "examples").glob("*"))


def test_the_docs_name_concepts_not_tickets():
    hits = [f"{p.relative_to(ROOT)}: {m.group(0)}" for p in _doc_sources() if p.is_file()
            for m in TICKET.finditer(p.read_text())]
    assert not hits, hits


def test_the_docs_extra_and_target_exist():
    """`make docs` installs the pinned docs extra and builds with warnings as errors."""
    makefile = (ROOT / "Makefile").read_text()
    target = makefile.split("\ndocs:", 1)[1].split("\n\n", 1)[0]
    assert "fmus" in target.splitlines()[0]
    assert "-W" in target and "-n" in target and "docs/_build/html" in target
    pyproject = (ROOT / "pyproject.toml").read_text()
    extra = pyproject.split("\ndocs = [", 1)[1].split("]", 1)[0]
    for pkg in ("sphinx", "numpydoc", "myst-parser", "sphinx-gallery"):
        assert re.search(rf'"{pkg}==[\d.]+"', extra), pkg


@pytest.mark.parametrize("example", sorted(p.name for p in (ROOT / "examples").glob("plot_*.py")))
def test_each_example_runs_as_a_script(built, tmp_path, example):
    """The gallery examples (executed again by `make docs`) run as plain scripts from any
    folder, given where the FMUs and SSPs are, and print their result."""
    import os
    import subprocess
    import sys
    env = dict(os.environ, DEASENSE_ROOT=str(ROOT), MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / example)], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip(), "an example prints what it computed"


def test_citation_names_this_version_and_the_paper():
    """CITATION.cff cites the version the package reports, and the paper the project
    implements as its preferred citation (title and authors as in the paper's text)."""
    import deasense
    text = (ROOT / "CITATION.cff").read_text()
    assert re.search(rf"^version: {re.escape(deasense.__version__)}$", text, re.M)
    pref = text.split("preferred-citation:", 1)[1]
    assert ("A Self-Sensing Approach for Dielectric Elastomer Actuators Based on Online "
            "Estimation Algorithms") in pref
    for name in ("Rizzello", "Naso", "York", "Seelecke"):
        assert f"family-names: {name}" in pref, name
    assert "license: MIT" in text and "MIT License" in (ROOT / "LICENSE").read_text()
