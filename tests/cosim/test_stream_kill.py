"""A streamed run killed with SIGKILL at random moments reads back every row up to its last flush.

Each trial is a fresh process streaming a cores-master run at every step, killed with
SIGKILL at a random moment of its life (set-up, stepping, closing included).  What it
leaves must load with :meth:`Result.load`, its rows must be the first rows of the same
run uninterrupted, bit for bit, and its meta must say whether it was complete.  The
flush interval bounds what a kill loses: a run that stepped for more than a second has
rows on disk.
"""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from deasense.cosim.recording import FLUSH_SECONDS
from deasense.cosim.results import Result, ResultFileError, ResultFileWarning
from deasense.cosim.system import run_system

SRC = Path(__file__).resolve().parents[2] / "src"
STOP = 1.5
SCRIPT = r"""
import sys
from deasense.cosim.system import run_system
print("start", flush=True)
run_system(sys.argv[1], stop_time=float(sys.argv[2]), stream_to=sys.argv[3],
           progress=lambda k, n: k == n // 200 and print("stepping", flush=True))
print("done", flush=True)
"""


@pytest.fixture(scope="module")
def reference(built):
    path = built["ssp"] / "Sine0p5Hz.ssp"
    return path, run_system(path, stop_time=STOP)


def _killed_run(path, target, delay):
    env = dict(os.environ, PYTHONPATH=str(SRC))
    p = subprocess.Popen([sys.executable, "-c", SCRIPT, str(path), str(STOP), str(target)],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    assert p.stdout.readline().strip() == "start"
    t = time.monotonic()
    stepping = None
    os.set_blocking(p.stdout.fileno(), False)
    while time.monotonic() - t < delay and p.poll() is None:
        line = p.stdout.readline()
        if "stepping" in line and stepping is None:
            stepping = time.monotonic()
        time.sleep(0.005)
    p.send_signal(signal.SIGKILL)
    p.wait()
    stepped = 0.0 if stepping is None else time.monotonic() - stepping
    return p.returncode, stepped


@pytest.mark.parametrize("suffix", [".npz", ".f64", ".csv"])
def test_sigkill_at_random_moments_leaves_a_readable_prefix(tmp_path, reference, suffix):
    path, ref = reference
    rng = random.Random(20261220 + len(suffix))
    outcomes = []
    for trial in range(5):
        target = tmp_path / f"run{trial}{suffix}"
        rc, stepped = _killed_run(path, target, rng.uniform(0.0, 2.5))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ResultFileWarning)
            try:
                back = Result.load(target)
            except ResultFileError as exc:
                # killed before the stream existed, or a CSV before its first row: one line
                assert "\n" not in str(exc)
                assert stepped <= FLUSH_SECONDS + 0.5, (trial, stepped, str(exc))
                outcomes.append("nothing")
                continue
        n = len(back.time)
        assert back.names == ref.names
        np.testing.assert_array_equal(back.time, ref.time[:n])
        for name in ref.names:
            np.testing.assert_array_equal(back[name], ref[name][:n], err_msg=name)
        complete = back.meta.get("complete")
        if rc == 0 or complete:                   # finished (or closed) before the kill
            assert n == len(ref.time) and complete is True
            outcomes.append("complete")
        else:
            assert complete is False or suffix == ".csv"
            assert caught or suffix == ".csv"     # an incomplete stream says so
            # a kill loses at most the last flush interval of stepping
            if stepped > FLUSH_SECONDS + 0.5:
                assert n > 0, (trial, stepped)
            outcomes.append(f"{n} rows")
    # nothing but the streams (and at most their hidden temporary files) is left
    assert all(p.name.lstrip(".").startswith("run") for p in tmp_path.iterdir())
    print(suffix, outcomes)
