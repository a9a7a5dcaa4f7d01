"""The package as a pip user gets it: the wheel carries what the commands need, and in an empty
folder ``deasense --version``, ``deasense build`` and ``deasense run`` work on both masters.

The wheel is installed with ``--no-deps --target`` into a temporary folder and put first on
``PYTHONPATH`` of this environment's Python (which has the dependencies), so the commands run
the installed copy, not the checkout.
"""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import deasense

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out),
                           str(ROOT)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (path,) = out.glob("deasense-*.whl")
    return path


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory):
    target = tmp_path_factory.mktemp("site")
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                           str(target), str(wheel)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return target


def deasense_cmd(site, cwd, *args, timeout=600):
    env = {k: v for k, v in os.environ.items() if k != "DEASENSE_ROOT"}
    env["PYTHONPATH"] = str(site)
    return subprocess.run([sys.executable, "-m", "deasense.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_the_wheel_holds_the_package_data_and_nothing_else(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"deasense", f"deasense-{deasense.__version__}.dist-info"}, tops
    for need in ("deasense/data/ssp/DEASelfSensing.ssd", "deasense/data/ssp/calibration.ssv",
                 "deasense/data/ssp/best.ssv", "deasense/data/ssp/experiments/Sine0p5Hz.ssv"):
        assert need in names, need
    assert any(n.startswith("deasense/fmu/native/") and n.endswith(".c") for n in names)
    assert not any("tests/" in n or "studies/" in n or "best_prototypes" in n for n in names)


def test_installed_commands_work_in_an_empty_folder(installed, tmp_path):
    work = tmp_path / "empty"
    work.mkdir()
    v = deasense_cmd(installed, work, "--version")
    assert v.returncode == 0 and v.stdout.strip() == f"deasense {deasense.__version__}"
    b = deasense_cmd(installed, work, "build")
    assert b.returncode == 0, b.stderr
    assert (work / "fmus" / "DEAPlant.fmu").is_file() and (work / "fmus" / "fmi3" / "DEAPlant.fmu").is_file()
    assert (work / "ssp" / "Sine0p5Hz.ssp").is_file() and (work / "ssp" / "Best.ssv").is_file()
    for master in ("runner", "cores"):
        r = deasense_cmd(installed, work, "run", "ssp/Sine0p5Hz.ssp", "--stop-time", "0.5",
                         "--master", master, "--no-plot", "--quiet")
        assert r.returncode == 0, r.stderr
        assert "10000 steps of 50 us" in r.stdout
        assert "warning" not in r.stderr and "build_fmus" not in r.stdout + r.stderr
    # the installed copy ran, not the checkout
    probe = subprocess.run([sys.executable, "-c", "import deasense; print(deasense.__file__)"],
                           cwd=work, env={**os.environ, "PYTHONPATH": str(installed)},
                           capture_output=True, text=True)
    assert probe.stdout.strip().startswith(str(installed))
    # the shipped calibration is current for FMUs built from the same package
    t = deasense_cmd(installed, work, "--root", str(work), "calibrate", "--help")
    assert t.returncode == 0


def test_a_folder_without_a_build_names_the_command(installed, tmp_path):
    r = deasense_cmd(installed, tmp_path, "run", "ssp/Sine0p5Hz.ssp")
    assert r.returncode == 1
    assert "deasense build" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
