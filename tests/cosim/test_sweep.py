"""Parameter sweeps on Dask: same figures whatever the cluster, failures recorded, resume.

Short runs (0.4 s of the 0.5 Hz sine) on the cores master except where the FMU layer is the
point; the figures of such short runs are large percentages of a small stroke, which does
not matter here: what is tested is that they are the figures of plain runs, bit for bit.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from deasense.analysis.accuracy import SETTLE_TIME, error_figures
from deasense.analysis.sweep_plots import plot_sweep
from deasense.cosim import sweep as sweepmod
from deasense.cosim.parallel import imap
from deasense.cosim.runner import run_ssp
from deasense.cosim.sweep import (COLUMNS_AFTER, Grid, file_digest, grid_points, parse_grid,
                                  point_key, read_csv, run_point)
from deasense.cosim.system import run_system

STOP = 0.4
FIGS = ("mean", "rms", "peak", "stroke_mm")



def table_iv(result):
    """The Table IV figures as the sweep's metrics (what the command line passes)."""
    e = error_figures(result)
    return {"mean": e.mean, "rms": e.rms, "peak": abs(e.peak), "peak_signed": e.peak,
            "stroke_mm": e.stroke * 1e3, "samples": e.samples}


def run_sweep(*args, **kwargs):
    kwargs.setdefault("metrics", table_iv)
    kwargs.setdefault("settle_time", SETTLE_TIME)
    kwargs.setdefault("plot", plot_sweep)
    return sweepmod.run_sweep(*args, **kwargs)


@pytest.fixture(scope="module")
def sine(built):
    return built["ssp"] / "Sine0p5Hz.ssp"


def plain(path, params, master="cores", stop=STOP):
    run = run_system if master == "cores" else run_ssp
    e = error_figures(run(path, stop_time=stop, parameters=params))
    return {"mean": e.mean, "rms": e.rms, "peak": abs(e.peak), "stroke_mm": e.stroke * 1e3}


def without_wall(path):
    import csv
    rows = list(csv.reader(path.read_text().splitlines()))
    i = rows[0].index("wall_s")
    return [r[:i] + r[i + 1:] for r in rows]


def figures(rows):
    return [{k: r[k] for k in FIGS} for r in rows]


def test_grid_values_and_order():
    assert parse_grid("amplifier.seed=1,2, 3") == Grid("amplifier.seed", (1, 2, 3))
    assert parse_grid("estimator.tau_f=0,250e-6").values == (0, 250e-6)
    assert parse_grid("estimator.mu=0.5:0.9:5").values == (0.5, 0.6, 0.7, 0.8, 0.9)
    assert parse_grid("amplifier.seed=1:7:4").values == (1, 3, 5, 7)
    assert all(isinstance(v, int) for v in parse_grid("amplifier.seed=1:7:4").values)
    for bad in ("estimator.mu", "mu=0.5", "estimator.mu=a,b", "estimator.mu=0.5,0.5",
                "estimator.mu=0:1:0", "estimator.mu=nan", "estimator.mu="):
        with pytest.raises(ValueError):
            parse_grid(bad)
    pts = grid_points([parse_grid("a.x=1,2"), parse_grid("b.y=3,4,5")])
    assert pts[:4] == [{"a.x": 1, "b.y": 3}, {"a.x": 1, "b.y": 4}, {"a.x": 1, "b.y": 5},
                       {"a.x": 2, "b.y": 3}]
    with pytest.raises(ValueError, match="two --grid"):
        grid_points([parse_grid("a.x=1"), parse_grid("a.x=2")])


def test_plots_of_one_two_and_three_grids_mark_failed_points(tmp_path):
    grids = [parse_grid("estimator.mu=0.6,0.7"), parse_grid("estimator.tau_f=0,1e-4,2.5e-4"),
             parse_grid("amplifier.seed=1,2")]
    for k in (1, 2, 3):
        rows = [{**p, "status": "error" if i == 1 else "ok", "peak": None if i == 1 else 1 + i,
                 "rms": 0.5} for i, p in enumerate(grid_points(grids[:k]))]
        path = plot_sweep(grids[:k], rows, tmp_path / f"{k}.png", f"{k}-D")
        assert path.stat().st_size > 10_000


def test_names_are_checked_before_any_run(sine, tmp_path):
    for spec, msg in (("estimater.mu=0.7", "no component"), ("estimator.d_hat=1", "not a parameter"),
                      ("plant.v=100", "not a parameter")):
        with pytest.raises(ValueError, match=msg):
            run_sweep(sine, [parse_grid(spec)], tmp_path, stop_time=STOP, master="cores")
    with pytest.raises(ValueError, match="settling time"):
        run_sweep(sine, [parse_grid("estimator.mu=0.7")], tmp_path, stop_time=0.05)
    assert not list((tmp_path / "points").glob("*.json"))


def test_command_line_refusals_are_one_line_before_any_run(sine, tmp_path, capsys):
    from deasense.cli import main
    base = ["--stop-time", str(STOP), "--out", str(tmp_path)]
    for argv, msg in (
            ([str(sine.with_name("Sine0p5hz.ssp")), "--grid", "estimator.mu=0.7"],
             "did you mean"),
            ([str(sine), "--grid", "estimator.mu=a"], "'a' is not a number"),
            ([str(sine), "--grid", "estimator.mu=0.7", "--set", "plant.d=1"], "is an output"),
            ([str(sine), "--grid", "estimator.mu=0.7", "--set", "estimator.tau_f=-1"], "below"),
            ([str(sine), "--grid", "estimator.mu=0.7", "--workers", "0"], "at least 1")):
        assert main(["sweep", *argv, *base]) == 1, argv
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "points").exists()


def test_one_and_two_workers_give_the_figures_of_plain_runs(sine, tmp_path):
    import pyarrow.parquet as pq
    grids = [parse_grid("estimator.mu=0.6,0.8"), parse_grid("amplifier.seed=1,2")]
    one = run_sweep(sine, grids, tmp_path / "w1", stop_time=STOP, master="cores", workers=1,
                    progress=False)
    two = run_sweep(sine, grids, tmp_path / "w2", stop_time=STOP, master="cores", workers=2,
                    progress=False)
    points = grid_points(grids)
    assert [{k: r[k] for k in ("estimator.mu", "amplifier.seed")} for r in two.rows] == points
    assert all(r["status"] == "ok" for r in one.rows + two.rows)
    assert figures(one.rows) == figures(two.rows)
    assert figures(two.rows) == [plain(sine, p) for p in points]
    # the CSVs agree to the byte except for the seconds each run took
    assert without_wall(one.files["csv"]) == without_wall(two.files["csv"])
    header = (tmp_path / "w2" / "sweep.csv").read_text().splitlines()[0].split(",")
    assert header == ["estimator.mu", "amplifier.seed", *COLUMNS_AFTER]
    assert figures(read_csv(two.files["csv"])) == figures(two.rows)
    table = pq.read_table(two.files["parquet"]).to_pylist()
    assert figures(table) == figures(two.rows) and table[0]["amplifier.seed"] == 1
    meta = json.loads(two.files["json"].read_text())
    assert meta["grids"] == [{"name": "estimator.mu", "values": [0.6, 0.8]},
                             {"name": "amplifier.seed", "values": [1, 2]}]
    assert meta["ssp_sha256"] == file_digest(sine) and meta["counts"] == {"ok": 4}
    assert meta["versions"]["dask"] and meta["versions"]["deasense"]
    assert two.files["png"].stat().st_size > 10_000


def test_runner_master_point_is_the_plain_runs(sine, tmp_path):
    """Through the FMUs, shipped to the worker by the plugin, equal to a plain run and to
    the cores (the two masters are bit-identical)."""
    s = run_sweep(sine, [parse_grid("estimator.mu=0.8")], tmp_path, stop_time=STOP,
                  master="runner", workers=1, parameters={"amplifier.seed": 2}, progress=False)
    params = {"amplifier.seed": 2, "estimator.mu": 0.8}
    assert figures(s.rows) == [plain(sine, params, "runner")] == [plain(sine, params)]


def test_failed_point_is_recorded_resume_skips_done_points(sine, tmp_path, capsys):
    from deasense.cli import main
    argv = [str(sine), "--grid", "estimator.mu=0.7,5", "--stop-time", str(STOP),
            "--master", "cores", "--workers", "2", "--out", str(tmp_path), "--quiet"]
    assert main(["sweep", *argv]) == 1  # a failed point: the sweep completes, the exit says so
    out = capsys.readouterr().out
    assert "2 points: 1 ok, 1 failed" in out and "mu = 5 is above its maximum 1" in out
    rows = read_csv(tmp_path / "sweep.csv")
    assert [r["status"] for r in rows] == ["ok", "error"]
    assert "ParameterError" in rows[1]["error"] and rows[1]["peak"] is None
    assert figures(rows[:1]) == [plain(sine, {"estimator.mu": 0.7})]
    stored = {p: p.stat().st_mtime_ns for p in (tmp_path / "points").glob("*.json")}
    assert len(stored) == 2

    # the same command again: nothing runs (no cluster is even started), same table
    t = time.perf_counter()
    again = run_sweep(sine, [parse_grid("estimator.mu=0.7,5")], tmp_path, stop_time=STOP,
                      master="cores", progress=False)
    assert time.perf_counter() - t < 1.5
    assert (again.ran, again.reused) == (0, 2)
    assert figures(again.rows)[:1] == figures(rows[:1])
    assert {p: p.stat().st_mtime_ns for p in stored} == stored
    # a wider grid runs only its new point; a failed one again only on request
    wider = run_sweep(sine, [parse_grid("estimator.mu=0.7,0.8,5")], tmp_path, stop_time=STOP,
                      master="cores", workers=1, progress=False)
    assert (wider.ran, wider.reused) == (1, 2)
    assert [r["status"] for r in wider.rows] == ["ok", "ok", "error"]
    retried = run_sweep(sine, [parse_grid("estimator.mu=0.7,0.8,5")], tmp_path, stop_time=STOP,
                        master="cores", workers=1, progress=False, retry_failed=True)
    assert (retried.ran, retried.reused) == (1, 2) and retried.rows[2]["status"] == "error"
    # the stop time as given or as the SSD's default is the same point; another is another
    d = file_digest(sine)
    assert len({point_key(d, "cores", 10.0, {"estimator.mu": 0.7}),
                point_key(d, "cores", STOP, {"estimator.mu": 0.7}),
                point_key(d, "runner", STOP, {"estimator.mu": 0.7}),
                point_key(d, "runner", STOP, {"estimator.mu": 0.7}, metrics="other"),
                point_key(d, "runner", STOP, {"estimator.mu": 0.7}, settle_time=0.1)}) == 5
    default = run_sweep(sine, [parse_grid("estimator.mu=5")], tmp_path, master="cores",
                        progress=False)  # mu = 5 is recorded for 0.4 s, not for the default
    assert default.ran == 1 and default.rows[0]["status"] == "error"
    given = run_sweep(sine, [parse_grid("estimator.mu=5")], tmp_path, master="cores",
                      stop_time=10, progress=False)  # the SSD's stop time, given
    assert (given.ran, given.reused) == (0, 1)


def test_a_crashing_worker_is_recorded_and_the_sweep_goes_on(sine, tmp_path):
    def crash_at_mu_08(task):
        mu = task["parameters"]["estimator.mu"]
        if mu == 0.8:
            os._exit(3)  # what a segfault inside an FMU does to the worker process
        if mu == 0.95:
            raise RuntimeError("a point function that raises")
        return run_point(task)

    grids = [parse_grid("estimator.mu=0.6,0.8,0.9,0.95")]
    s = run_sweep(sine, grids, tmp_path, stop_time=STOP, master="cores", workers=2,
                  progress=False, point_function=crash_at_mu_08)
    assert [r["status"] for r in s.rows] == ["ok", "crashed", "ok", "error"]
    assert "worker process" in s.rows[1]["error"]
    assert s.rows[3]["error"] == "RuntimeError: a point function that raises"
    assert figures(s.rows[::2]) == [plain(sine, {"estimator.mu": v}) for v in (0.6, 0.9)]
    # a crash may be the machine's fault: the resume runs the crashed point again
    again = run_sweep(sine, grids, tmp_path, stop_time=STOP, master="cores", workers=1,
                      progress=False)
    assert (again.ran, again.reused) == (1, 3)
    assert [r["status"] for r in again.rows] == ["ok", "ok", "ok", "error"]


def test_imap_yields_in_item_order_and_raises_at_the_items_turn():
    assert list(imap(_slow_square, [3, 1, 2], jobs=2)) == [9, 1, 4]
    assert list(imap(_slow_square, [3, 1, 2], jobs=1)) == [9, 1, 4]
    gen = imap(_slow_square, [1, -1, 2], jobs=2)
    assert next(gen) == 1
    with pytest.raises(ValueError, match="negative"):
        next(gen)


def _slow_square(x):
    if x < 0:
        raise ValueError("negative")
    time.sleep(0.1 * x)
    return x * x


@pytest.fixture
def scheduler_and_two_workers(tmp_path):
    """`dask scheduler` and two `dask worker`s as separate processes, on 127.0.0.1 only."""
    # the workers import this file for its metrics function (Dask ships it by reference)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [os.path.dirname(os.path.abspath(__file__))] + sys.path))
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)]
    try:
        deadline = time.monotonic() + 30
        while not sched_file.exists():
            assert time.monotonic() < deadline, "the scheduler did not start"
            assert procs[0].poll() is None, "the scheduler exited"
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for i in range(2):
            local = tmp_path / f"worker{i}"
            local.mkdir()
            # cwd elsewhere: the workers must not rely on the client's relative paths
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", address, "--host",
                 "127.0.0.1", "--nthreads", "1", "--no-dashboard", "--local-directory",
                 str(local), "--name", f"w{i}"],
                cwd=local, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env))
        from distributed import Client
        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
        yield address, tmp_path
    finally:
        # the workers first, while the scheduler is there to see them go (quicker exits)
        for group in (procs[1:], procs[:1]):
            for p in group:
                p.terminate()
            for p in group:
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()


def test_external_scheduler_with_two_worker_processes(sine, scheduler_and_two_workers):
    address, tmp = scheduler_and_two_workers
    grids = [parse_grid("estimator.mu=0.6,0.8"), parse_grid("amplifier.seed=1,2")]
    s = run_sweep(sine, grids, tmp / "out", stop_time=STOP, master="cores", scheduler=address,
                  progress=False)
    assert [r["error"] for r in s.rows] == [""] * 4
    assert figures(s.rows) == [plain(sine, p) for p in grid_points(grids)]
    assert json.loads(s.files["json"].read_text())["cluster"] == {"scheduler": address}
    pids = {json.loads(p.read_text())["worker"]["pid"] for p in (tmp / "out" / "points").glob("*")}
    assert len(pids) == 2 and os.getpid() not in pids  # both workers ran points
    # the .ssp's bytes went to each worker's own scratch directory
    digest = file_digest(sine)
    for i in range(2):
        assert list((tmp / f"worker{i}").rglob(f"deasense-ssp/{digest}.ssp"))


def test_a_point_over_its_time_is_recorded_its_worker_replaced_the_rest_completes(sine,
                                                                                  tmp_path):
    """The square wave with a 10 us period costs the square of its length (6.6 s for 0.05 s
    simulated): over a 5 s point timeout it is stopped, its worker process killed and
    replaced, and the other points complete; retry_failed runs it again (and it times out
    again), a plain resume does not."""
    grids = [parse_grid("amplifier.square_period=2,1e-5,1")]
    kw = dict(stop_time=0.2, master="cores", workers=2, progress=False, point_timeout=5.0,
              parameters={"amplifier.waveform": 3})
    t = time.monotonic()
    s = run_sweep(sine, grids, tmp_path, **kw)
    assert time.monotonic() - t < 60
    assert [r["status"] for r in s.rows] == ["ok", "timeout", "ok"]
    assert s.rows[1]["error"] == ("over the point timeout of 5 s: stopped and its worker "
                                  "restarted") and s.rows[1]["peak"] is None
    assert figures([s.rows[0], s.rows[2]]) == [
        plain(sine, {"amplifier.waveform": 3, "amplifier.square_period": p}, stop=0.2)
        for p in (2, 1)]
    again = run_sweep(sine, grids, tmp_path, **kw)
    assert (again.ran, again.reused) == (0, 3)
    retried = run_sweep(sine, grids, tmp_path, retry_failed=True, **kw)
    assert (retried.ran, retried.reused) == (1, 2)
    assert [r["status"] for r in retried.rows] == ["ok", "timeout", "ok"]


def test_the_point_timeout_default_and_refusals(sine, tmp_path):
    assert sweepmod.default_point_timeout(10.0) == 360.0
    for bad in (0, -1.0, float("nan"), "abc"):
        with pytest.raises(ValueError, match="point timeout"):
            run_sweep(sine, [parse_grid("estimator.mu=0.7")], tmp_path, stop_time=STOP,
                      master="cores", point_timeout=bad)
    with pytest.raises(TypeError, match="metrics"):
        sweepmod.run_sweep(sine, [parse_grid("estimator.mu=0.7")], tmp_path, metrics=None)
