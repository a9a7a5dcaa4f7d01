"""The folder rule: everything under deasense.core runs inside the FMUs, so it imports only
the standard library.  All of core/ is imported (and each core stepped) with numpy, scipy,
matplotlib, fmpy and pythonfmu blocked, in a fresh interpreter."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[2] / "src"

CODE = r"""
import importlib, pkgutil, sys
for blocked in ("numpy", "scipy", "matplotlib", "fmpy", "pythonfmu", "pythonfmu3", "lxml"):
    sys.modules[blocked] = None
import deasense.core as core
names = [m.name for m in pkgutil.walk_packages(core.__path__, "deasense.core.")]
for name in names:
    importlib.import_module(name)
from deasense.core.plant import DEAPlantCore
from deasense.core.amplifier import AmplifierCore
from deasense.core.estimator import SelfSensingEstimatorCore
p, a, e = DEAPlantCore(), AmplifierCore(), SelfSensingEstimatorCore(model=1, post_filter=2)
for c in (p, a, e):
    c.initialize(0.0)
for k in range(200):
    t = k * 50e-6
    p.step(t, 50e-6, a.v_out, 0.0)
    a.step(t, 50e-6, 0.0, p.v_dea, p.i)
    e.step(t, 50e-6, a.v_meas, a.i_meas)
loaded = sorted(m for m in sys.modules if m.startswith("deasense"))
outside = [m for m in loaded if not (m == "deasense" or m.startswith("deasense.core"))]
print(len(names), "modules;", "outside core:", outside)
"""


def test_all_of_core_imports_and_runs_with_the_standard_library_only():
    env = dict(os.environ, PYTHONPATH=str(SRC))
    proc = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    n = int(proc.stdout.split()[0])
    assert n >= 15  # core/{errors,params} + plant, amplifier, controller, estimator modules
    assert proc.stdout.strip().endswith("outside core: []"), proc.stdout


CODE_ESTIMATOR = r"""
import sys
from deasense.core.estimator import SelfSensingEstimatorCore
SelfSensingEstimatorCore()
print(" ".join(sorted(m.rsplit(".", 1)[1] for m in sys.modules
                      if m.startswith("deasense.core.estimator."))))
"""


def test_every_module_of_the_estimator_folder_is_one_the_estimator_imports():
    """The estimator FMU carries every .py of core/estimator (fmu/build.py runtime_files):
    each must be one the estimator runs on, and test references must live under tests/."""
    folder = SRC / "deasense" / "core" / "estimator"
    env = dict(os.environ, PYTHONPATH=str(SRC))
    proc = subprocess.run([sys.executable, "-c", CODE_ESTIMATOR], capture_output=True,
                          text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    imported = set(proc.stdout.split())
    files = {p.stem for p in folder.glob("*.py")} - {"__init__"}
    assert files == imported, (sorted(files - imported), sorted(imported - files))
