"""Ctrl-C and SIGTERM on the command line: the command stops at the next communication point,
exits 130 / 143 with one line that says where it stopped and what it kept, no traceback, and
leaves no half-written or stray files (each case a fresh process with Python's default SIGINT
handler in place)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def start(args, cwd):
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), DEASENSE_ROOT=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "deasense.cli", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def signal_after(proc, sig, seconds, marker):
    """Send ``sig`` ``seconds`` after the glob ``marker`` (a file the command makes once it
    runs: its signal handling is in place from then on) first matches."""
    t0, seen = time.monotonic(), None
    while time.monotonic() - t0 < 120:
        if proc.poll() is not None:
            break
        if seen is None and marker():
            seen = time.monotonic()
        if seen is not None and time.monotonic() - seen >= seconds:
            proc.send_signal(sig)
            break
        time.sleep(0.05)
    out, err = proc.communicate(timeout=120)
    return proc.returncode, out, err


@pytest.mark.parametrize("sig,code,name", [(signal.SIGINT, 130, "SIGINT"),
                                           (signal.SIGTERM, 143, "SIGTERM")])
def test_run_stops_with_one_line_and_writes_nothing(built, tmp_path, sig, code, name):
    # 60 s simulated: far longer than the wait, whatever the machine's speed
    proc = start(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--master", "cores", "--quiet",
                  "--stop-time", "60", "--out", str(tmp_path / "results")], tmp_path)
    rc, out, err = signal_after(proc, sig, 1.0,
                                lambda: list((tmp_path / "results").glob("runs/*/.lock")))
    assert rc == code, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"deasense: interrupted ({name}) at t = ") and "of 60 s" in lines[0]
    assert lines[0].endswith("nothing written")
    assert not (tmp_path / "results").exists() or not any(
        p.is_file() for p in (tmp_path / "results").rglob("*")), list((tmp_path / "results").rglob("*"))


def test_an_interrupted_stream_reads_back_marked_incomplete(built, tmp_path):
    from deasense.cosim.results import Result
    stream = tmp_path / "long.npz"
    proc = start(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--master", "cores", "--quiet",
                  "--stop-time", "60", "--stream", str(stream), "--output-interval", "0.001"],
                 tmp_path)
    rc, out, err = signal_after(proc, signal.SIGINT, 2.0, lambda: list(tmp_path.glob("long.npz*")))
    assert rc == 130 and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1 and "kept" in err, err
    r = Result.load(stream)
    assert "at t = " in err and "of 60 s" in err, err
    assert r.meta["complete"] is False and 0 < r.time[-1] < 60.0
    assert r.time[-1] == pytest.approx(r.meta["time_reached"], abs=2e-3)


def test_absurd_times_are_refused_in_one_line_before_running(built, tmp_path):
    for extra in (["--stop-time", "inf"], ["--stop-time", "1e12"], ["--output-interval", "nan"],
                  ["--output-interval", "inf"], ["--set", "amplifier.seed=nan"]):
        proc = start(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--quiet", "--no-plot",
                      "--out", str(tmp_path), *extra], tmp_path)
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 1, (extra, out, err)
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, (extra, err)
        assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").rglob("*.npz"))
