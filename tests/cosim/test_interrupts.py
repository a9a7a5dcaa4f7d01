"""SIGINT and SIGTERM stop every master at the next communication point, cleanly.

Each case is a fresh Python process with the default SIGINT handler (as a user's shell
gives it), signalled once it is stepping; it must end within seconds with the exit code
of the signal (130 / 143, as a command line gives it from ``Interrupted.exit_code``), one
line, no traceback, no temporary folder left, and its stream (if any) closed and
readable, marked incomplete.  The rows kept are checked against an uninterrupted run.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from deasense.cosim.interrupt import EXIT_CODES, Interrupted, watch
from deasense.cosim.results import Result, ResultFileWarning
from deasense.cosim.system import run_system

SRC = Path(__file__).resolve().parents[2] / "src"

SCRIPT = r"""
import json, sys
from deasense.cosim.interrupt import Interrupted
master, ssp, stream = sys.argv[1], sys.argv[2], sys.argv[3] or None
kw = dict(stop_time=20.0, output_interval=1e-3, stream_to=stream)
try:
    if master == "runner":
        from deasense.cosim.runner import CoSimulation
        with CoSimulation(ssp, **kw) as sim:
            sim.advance(1)
            print("stepping", flush=True)
            sim.advance()
    elif master == "cores":
        from deasense.cosim.system import run_system
        run_system(ssp, progress=lambda k, n: k == n // 200 and print("stepping", flush=True),
                   **kw)
    else:
        from deasense.cosim.stock import run_stock
        run_stock(ssp, 20.0, 5e-5, ssp[:-4] + ".ssv",
                  progress=lambda k, n: k == n // 200 and print("stepping", flush=True))
except Interrupted as exc:
    rows = None if exc.partial is None else len(exc.partial.time)
    print(json.dumps({"line": str(exc), "time": exc.time, "rows": rows,
                      "first": None if exc.partial is None else
                      exc.partial["plant.d"][:50].tolist()}))
    sys.exit(exc.exit_code)
print(json.dumps({"line": "finished"}))
"""


def _signalled(tmp_path, master, ssp, sig, stream="", delay=0.3):
    """Run SCRIPT, send ``sig`` ``delay`` s after it reports stepping; (rc, report, stderr,
    seconds from the signal to the exit)."""
    tmp = tmp_path / "tmp"
    tmp.mkdir(exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(SRC), TMPDIR=str(tmp))
    p = subprocess.Popen([sys.executable, "-c", SCRIPT, master, str(ssp), str(stream)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert p.stdout.readline().strip() == "stepping", p.stderr.read()
        time.sleep(delay)
        t = time.monotonic()
        p.send_signal(sig)
        out, err = p.communicate(timeout=60)
        took = time.monotonic() - t
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert not list(tmp.iterdir()), f"temporary files left: {list(tmp.iterdir())}"
    return p.returncode, json.loads(out.strip().splitlines()[-1]), err, took


@pytest.fixture(scope="module")
def sine(built):
    return built["ssp"] / "Sine0p5Hz.ssp"


@pytest.fixture(scope="module")
def reference(sine):
    return run_system(sine, stop_time=0.05, output_interval=1e-3)


@pytest.mark.parametrize("master,sig", [("runner", signal.SIGINT), ("runner", signal.SIGTERM),
                                        ("cores", signal.SIGINT), ("cores", signal.SIGTERM)])
def test_a_signal_stops_the_run_at_a_communication_point(tmp_path, sine, reference, master, sig):
    rc, report, err, took = _signalled(tmp_path, master, sine, sig)
    assert rc == EXIT_CODES[sig] == 128 + sig
    assert err == "", err                                   # no traceback, no model failure
    line = report["line"]
    assert "\n" not in line and line.startswith(f"interrupted ({signal.Signals(sig).name}) at t = ")
    assert line.endswith("of 20 s; nothing written")
    assert 0 < report["time"] < 20.0 and took < 10.0
    # the rows kept in memory are the run's rows up to the time reached (one per ms)
    assert report["rows"] == int(round(report["time"] / 5e-5)) // 20 + 1
    np.testing.assert_array_equal(report["first"], reference["plant.d"][:50])


def test_the_stock_master_frees_its_fmus_and_folders(tmp_path, sine):
    rc, report, err, _ = _signalled(tmp_path, "stock", sine, signal.SIGINT, delay=0.1)
    assert rc == 130 and err == "", err
    assert report["line"].startswith("interrupted (SIGINT) at t = ")


@pytest.mark.parametrize("suffix", [".npz", ".csv", ".f64"])
def test_an_interrupted_stream_is_closed_and_marked_incomplete(tmp_path, sine, reference, suffix):
    out = tmp_path / f"run{suffix}"
    rc, report, err, _ = _signalled(tmp_path, "runner", sine, signal.SIGTERM, out, delay=0.5)
    assert rc == 143 and err == "", err
    assert report["line"].endswith(f"; kept {out}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResultFileWarning)
        back = Result.load(out)
    assert back.meta["complete"] is False and back.meta["steps"] == 400000
    assert back.meta["time_reached"] == back.time[-1] <= report["time"]
    assert len(back.time) == back.meta["stream"]["rows"] > 50
    np.testing.assert_array_equal(back.time[:51], reference.time)
    np.testing.assert_allclose(np.diff(back.time), 1e-3, rtol=1e-9)
    np.testing.assert_array_equal(back["plant.d"][:51], reference["plant.d"])
    if suffix == ".npz":          # a closed stream is a plain .npz, its raw stream removed
        assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz", "tmp"]


def test_sweep_stops_keeps_finished_points_and_ends_its_workers(tmp_path, sine):
    script = r"""
import sys, time
sys.path.insert(0, sys.argv[3])
from test_sweep import run_sweep
from deasense.cosim.interrupt import Interrupted
from deasense.cosim.sweep import parse_grid, run_point

def hang(task):
    if task["parameters"]["estimator.mu"] == 0.8:
        print("hanging", flush=True)
        time.sleep(1e6)
    return run_point(task)

if __name__ == "__main__":
    try:
        run_sweep(sys.argv[1], [parse_grid("estimator.mu=0.6,0.8,0.9")], sys.argv[2],
                  stop_time=0.2, master="cores", workers=2, progress=False,
                  point_function=hang)
    except Interrupted as exc:
        print(exc)
        sys.exit(exc.exit_code)
"""
    path = tmp_path / "sweep_script.py"
    path.write_text(script)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(SRC))
    # a session of its own: Ctrl-C in a terminal reaches the whole process group, the
    # cluster's worker processes too
    p = subprocess.Popen([sys.executable, str(path), str(sine), str(out),
                          str(Path(__file__).parent)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        while len(list((out / "points").glob("*.json"))) < 2:   # two points done, one hangs
            assert time.monotonic() < deadline and p.poll() is None
            time.sleep(0.2)
        t = time.monotonic()
        os.killpg(p.pid, signal.SIGINT)
        stdout, stderr = p.communicate(timeout=60)
        took = time.monotonic() - t
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130 and took < 20
    assert "Traceback" not in stderr, stderr
    assert stdout.strip().splitlines()[-1] == (
        f"interrupted (SIGINT) after 2 of 3 points; kept {out / 'points'}, "
        f"{out / 'sweep.csv'}, {out / 'sweep.json'}")
    rows = (out / "sweep.csv").read_text().splitlines()[1:]
    assert [r.split(",")[0] for r in rows] == ["0.6", "0.8", "0.9"]
    assert [r.rsplit(",", 2)[1] for r in rows] == ["ok", "pending", "ok"]
    # the workers that ran the points are gone
    pids = [json.loads(f.read_text())["worker"]["pid"] for f in (out / "points").glob("*.json")]
    time.sleep(1.0)
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_watch_restores_the_handlers_and_honours_an_ignored_signal():
    before = signal.getsignal(signal.SIGINT)
    with watch():
        with watch():                                   # nested: one flag, one install
            assert signal.getsignal(signal.SIGINT) is not before
        assert signal.getsignal(signal.SIGINT) is not before
    assert signal.getsignal(signal.SIGINT) is before
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        with watch():                                   # nohup / background job: left ignored
            assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def test_interrupted_is_not_an_exception_and_reads_in_one_line():
    exc = Interrupted(signal.SIGTERM, 4.9, 20.0, kept=["results/x/run.npz"])
    assert not isinstance(exc, Exception)                # `except Exception` lets it through
    assert str(exc) == "interrupted (SIGTERM) at t = 4.9 s of 20 s; kept results/x/run.npz"
    assert exc.exit_code == 143
    import pickle
    assert str(pickle.loads(pickle.dumps(exc))) == str(exc)


IMAP = r"""
import sys, time
from deasense.cosim.interrupt import Interrupted
from deasense.cosim.parallel import imap

def slow(x):
    time.sleep(0.5 if x == 0 else 600)
    return x

if __name__ == "__main__":
    try:
        for r in imap(slow, [0, 1, 2], jobs=2):
            print("got", r, flush=True)
    except Interrupted as exc:
        print(exc)
        sys.exit(exc.exit_code)
"""


def test_parallel_runs_stop_and_their_cluster_shuts_down(tmp_path):
    path = tmp_path / "imap_script.py"
    path.write_text(IMAP)
    p = subprocess.Popen([sys.executable, str(path)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True,
                         env=dict(os.environ, PYTHONPATH=str(SRC)))
    try:
        assert p.stdout.readline().strip() == "got 0"
        os.killpg(p.pid, signal.SIGTERM)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 143 and "Traceback" not in err, err
    assert out.strip() == "interrupted (SIGTERM) after 1 of 3 runs; nothing written"
