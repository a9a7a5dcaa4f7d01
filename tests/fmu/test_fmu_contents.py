"""Each FMU carries only what runs in it: its own core's folder, the shared core modules,
the table, units, binding and the adapter of its FMI version (unzip -l of the archives)."""
from __future__ import annotations

import zipfile

import pytest

from deasense.fmu.build import package_name, runtime_files
from deasense.fmu.table import FMUS


def _package_files(path, package):
    with zipfile.ZipFile(path) as z:
        prefix = f"resources/{package}/"
        return sorted(n[len(prefix):] for n in z.namelist() if n.startswith(prefix) and not n.endswith("/"))


@pytest.mark.parametrize("spec", FMUS, ids=lambda s: s.name)
def test_fmi2_fmu_lists_only_its_runtime_modules(built, spec):
    files = _package_files(built["fmus"][spec.name], package_name(spec.name))
    assert files == sorted(p.as_posix() for p in runtime_files(spec))
    others = {s.core for s in FMUS} - set(spec.cores)
    for f in files:
        top = f.split("/")[0]
        assert top in ("__init__.py", "core", "fmu"), f
        assert not f.startswith("fmu/fmi3/") and "build" not in f, f
        assert not any(f.startswith(f"core/{o}/") for o in others), f


@pytest.mark.parametrize("spec", FMUS, ids=lambda s: s.name)
def test_fmi3_fmu_lists_only_its_runtime_modules(built, spec):
    path = built["fmus"][spec.name].parent / "fmi3" / f"{spec.name}.fmu"
    if not path.exists():
        pytest.skip("FMI 3 builds not present (build_fmus.py --no-fmi3)")
    files = _package_files(path, package_name(spec.name, fmi=3))
    assert files == sorted(p.as_posix() for p in runtime_files(spec, fmi=3))
    assert not any(f.startswith("fmu/fmi2/") for f in files)
