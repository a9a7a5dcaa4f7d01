"""Shared fixtures: the built FMUs and SSPs (built once per session if missing or stale)."""
from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FMU_DIR = ROOT / "fmus"
SSP_DIR = ROOT / "ssp"
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from deasense.fmu.table import FMUS  # noqa: E402

FMU_NAMES = tuple(spec.name for spec in FMUS)

# A suite started as a background job of a non-interactive shell (`cmd &`, nohup) inherits
# SIGINT ignored, and so would every run it starts: the signal tests check what a user at a
# terminal gets, so the suite takes Python's own SIGINT handler back (its children then start
# with the default disposition).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def _stale() -> bool:
    sources = [p for p in (ROOT / "src" / "deasense").rglob("*") if p.suffix in (".py", ".c", ".h")]
    sources += list((ROOT / "src" / "deasense" / "data").rglob("*"))
    sources.append(ROOT / "build_fmus.py")
    newest = max(p.stat().st_mtime for p in sources if p.is_file())
    outputs = [FMU_DIR / f"{n}.fmu" for n in FMU_NAMES] + [SSP_DIR / "DEASelfSensing.ssp"]
    if not all(p.exists() for p in outputs):
        return True
    return min(p.stat().st_mtime for p in outputs) < newest


@pytest.fixture(scope="session")
def built():
    """Paths of the FMUs and the SSP folder, rebuilding them if any source is newer."""
    if _stale():
        subprocess.run([sys.executable, str(ROOT / "build_fmus.py")], check=True, cwd=ROOT)
    return {"fmus": {n: FMU_DIR / f"{n}.fmu" for n in FMU_NAMES}, "ssp": SSP_DIR}
