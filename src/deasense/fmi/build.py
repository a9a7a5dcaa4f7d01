"""Building one FMU with pythonfmu or pythonfmu3 (used by build_fmus.py and deasense.fmi3.build).

The FMU gets a private copy of the ``deasense`` package under ``package`` and an entry
script ``<package>_entry.py`` (both names unique per FMU and version, so FMUs loaded in
one process cannot collide in ``sys.modules``), and is built in its own subprocess so
that nothing of one build leaks into the next.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

SRC = Path(__file__).resolve().parents[1]  # the deasense package


def build_fmu_with(tool: str, name: str, package: str, entry: str, dest: Path) -> Path:
    """``python -m <tool> build`` of ``entry`` into ``dest/<name>.fmu``; returns its path."""
    dest = Path(dest)
    with tempfile.TemporaryDirectory(prefix=f"build_{name}_") as tmp:
        tmp = Path(tmp)
        shutil.copytree(SRC, tmp / package, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        script = tmp / f"{package}_entry.py"
        script.write_text(entry)
        out = tmp / "out"
        cmd = [sys.executable, "-m", tool, "build", "-f", str(script), "-d", str(out),
               "--handle-state", "--serialize-state", str(tmp / package)]
        proc = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True)
        built = out / f"{name}.fmu"
        if proc.returncode != 0 or not built.exists():
            sys.stderr.write(proc.stdout + proc.stderr)
            raise RuntimeError(f"building {name}.fmu with {tool} failed")
        dest.mkdir(parents=True, exist_ok=True)
        target = dest / f"{name}.fmu"
        shutil.move(str(built), str(target))
    return target
