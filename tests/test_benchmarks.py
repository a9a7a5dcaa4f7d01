"""Every benchmark of benchmarks/ runs: each bench_*.py in its short mode, in a subprocess.

The short mode (``--short`` / ``DEASENSE_BENCH_SHORT=1``, benchmarks/common.py) runs the same
measurements on a few thousand steps; the test checks that the script exits 0 and prints
its ratio lines (each benchmark reports ratios measured in one run), not the figures, which
belong to the benchmarks.  All of them are started at once and then awaited, so the suite
waits for the slowest rather than for their sum.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
SCRIPTS = sorted(p.name for p in BENCH.glob("bench_*.py"))
TIMEOUT = 240.0                    # s for all of them together, on a loaded machine
#: a line that reports a ratio: "ratio 1.23", "ratio 26.6x", "ratio stock / runner 4.09x"
RATIO = re.compile(r"\bratio\b.*\d")


def has_short_mode(script: str) -> bool:
    text = (BENCH / script).read_text()
    return "--short" in text or "DEASENSE_BENCH_SHORT" in text or "from common import SHORT" in text


@pytest.fixture(scope="module")
def runs(built):
    """{script: (returncode, stdout, stderr, seconds)} of every benchmark with a short mode."""
    env = dict(os.environ, DEASENSE_BENCH_SHORT="1")
    env.pop("PYTHONPATH", None)    # each benchmark finds src/ itself
    procs = {}
    for script in SCRIPTS:
        if has_short_mode(script):
            procs[script] = (subprocess.Popen([sys.executable, str(BENCH / script), "--short"],
                                              cwd=BENCH.parent, env=env, text=True,
                                              stdout=subprocess.PIPE, stderr=subprocess.PIPE),
                             time.perf_counter())
    out = {}
    deadline = time.perf_counter() + TIMEOUT
    for script, (proc, t0) in procs.items():
        try:
            stdout, stderr = proc.communicate(timeout=max(1.0, deadline - time.perf_counter()))
        except subprocess.TimeoutExpired:
            proc.kill()
            stdout, stderr = proc.communicate()
            stderr += f"\n(killed: the benchmarks together ran over {TIMEOUT:g} s)"
        out[script] = (proc.returncode, stdout, stderr, time.perf_counter() - t0)
    return out


def test_there_are_benchmarks():
    assert {"bench_amplifier.py", "bench_estimator.py", "bench_plant.py"} <= set(SCRIPTS)


@pytest.mark.parametrize("script", SCRIPTS)
def test_benchmark_runs_in_its_short_mode(script, request):
    if not has_short_mode(script):
        pytest.fail(f"{script} has no short mode (--short / DEASENSE_BENCH_SHORT=1): the suite "
                    "cannot run it")
    code, stdout, stderr, seconds = request.getfixturevalue("runs")[script]
    assert code == 0, f"{script} exited {code} after {seconds:.0f} s:\n{stdout}\n{stderr[-3000:]}"
    ratios = [line for line in stdout.splitlines() if RATIO.search(line)]
    assert ratios, f"{script} printed no ratio line:\n{stdout}"
