"""The package's layers hold: ``core`` < ``fmu`` < ``cosim`` < ``analysis`` < ``cli``.

Every import statement is read from the source with :mod:`ast`, those inside functions and
classes included, so an import hidden in a function body is seen like one at the top of a
module.  A module may import its own layer or a lower one; nothing imports upwards, and no two
modules import each other, directly or through others.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "src" / "deasense"

#: the layers from the bottom up; the package's top-level modules are the base (the version,
#: the atomic file writer) or the documented shims of the API, which sit with the CLI
LAYERS = ["base", "core", "fmu", "cosim", "analysis", "cli"]
BASE = {"deasense", "deasense._version", "deasense.files"}


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def layer_of(module: str) -> str:
    if module in BASE:
        return "base"
    parts = module.split(".")
    if len(parts) >= 2 and parts[1] in LAYERS:
        return parts[1]
    return "cli"  # deasense.runner, deasense.system: shims for the documented API


def imports_of(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module) for every import of the deasense package in ``path``."""
    module = module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "deasense"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "deasense":
                continue
            modules = MODULES
            for alias in node.names:  # `from .x import y` may import the submodule y
                sub = f"{target}.{alias.name}"
                found.append((node.lineno, sub if sub in modules else target))
    return found


MODULES = {module_name(p) for p in PACKAGE.rglob("*.py")}
GRAPH = {module_name(p): imports_of(p) for p in sorted(PACKAGE.rglob("*.py"))}


def test_the_scan_sees_the_package():
    assert "deasense.core.plant.plant" in GRAPH and len(GRAPH) > 50
    # imports inside functions are seen: the scanner reads every node of the tree
    tree = ast.parse("def f():\n    from deasense.cli import main\n")
    assert any(isinstance(n, ast.ImportFrom) for n in ast.walk(tree))


def test_no_import_against_the_layers():
    upward = []
    for module, imports in GRAPH.items():
        mine = LAYERS.index(layer_of(module))
        for line, target in imports:
            if LAYERS.index(layer_of(target)) > mine:
                upward.append(f"{module}:{line} imports {target}")
    assert not upward, "imports against the layers:\n" + "\n".join(upward)


def _cycles():
    edges = {m: {t for _, t in imps if t in GRAPH and t != m} for m, imps in GRAPH.items()}
    # a package's __init__ importing its own submodules is not a cycle with them
    for m in edges:
        edges[m] = {t for t in edges[m] if not t.startswith(m + ".")}
    index, low, stack, on, out = {}, {}, [], set(), []

    def strong(v, counter=[0]):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in edges:
        if v not in index:
            strong(v)
    return out


def test_no_import_cycles():
    cycles = _cycles()
    assert not cycles, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


@pytest.mark.parametrize("layer", ["core", "fmu", "cosim", "analysis"])
def test_argparse_only_in_the_cli(layer):
    users = [module_name(p) for p in sorted((PACKAGE / layer).rglob("*.py"))
             if any(t == "argparse" for _, t in _stdlib_imports(p))]
    assert not users, f"argparse outside cli/: {users}"


def _stdlib_imports(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from ((node.lineno, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom) and not node.level:
            yield node.lineno, node.module
