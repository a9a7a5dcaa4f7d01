#!/usr/bin/env python3
"""Parameter sweep on Dask: points per minute with 1 and 2 local workers, in one run.

The same 8-point grid (runner master, runs of a few seconds each) is run three times in
this process: the points one after the other without Dask (the baseline: what the points
cost by themselves), then ``run_sweep`` with a LocalCluster of 1 worker and of 2 workers,
each into a fresh folder (no resume).  Printed: points per minute, the speed-up of 2
workers over 1 (target >= 1.6 on 2 cores), and the overhead per point of the Dask path
(cluster start-up, shipping the .ssp, task round trips, writing the records) against the
baseline, and the same for 100 empty points (the cost of the sweep's bookkeeping alone).
On a shared machine the 2-worker figure is bounded by the cores the others
leave free: the load average is printed before and after, and the mean seconds a run took
on its worker with 1 and with 2 workers shows how much the two runs slowed each other.

Run: ``python benchmarks/bench_sweep.py [--short]`` (after build_fmus.py).  The short mode:
2 points of 0.1 s, neither the cluster start-up timed apart (so the overhead figures
include it) nor the empty points.
"""
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "benchmarks"))

from common import SHORT  # noqa: E402

from deasense.analysis.accuracy import SETTLE_TIME, sweep_figures  # noqa: E402
from deasense.cosim.parallel import local_client  # noqa: E402
from deasense.cosim.sweep import (file_digest, grid_points, parse_grid, run_point,  # noqa: E402
                                  run_sweep)

SSP = ROOT / "ssp" / "Sine0p5Hz.ssp"
STOP = 0.1 if SHORT else 3.0  # s simulated: about 2 s of wall time per run on the runner
GRIDS = ([parse_grid("estimator.mu=0.6,0.7")] if SHORT else
         [parse_grid("estimator.mu=0.6,0.7,0.8,0.9"), parse_grid("amplifier.seed=1,2")])
FIGS = ("mean", "rms", "peak", "stroke_mm")
EMPTY = 100


def empty_point(task):
    """A point that costs nothing: what remains is the sweep's own cost per point."""
    return {"status": "ok", "error": "", "mean": 0.0, "rms": 0.0, "peak": 0.0,
            "stroke_mm": 0.0, "wall_s": 0.0}


def main():
    if not SSP.exists():
        sys.exit("build first: deasense build (or python build_fmus.py)")
    points = grid_points(GRIDS)
    n = len(points)
    print(f"{n} points of {SSP.name}, {STOP:g} s each on the runner master; "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    digest = file_digest(SSP)
    t = time.perf_counter()
    base = [run_point({"ssp": str(SSP), "ssp_sha256": digest, "master": "runner",
                       "stop_time": STOP, "parameters": p, "core": None,
                       "metrics": sweep_figures}) for p in points]
    t_base = time.perf_counter() - t
    assert all(r["status"] == "ok" for r in base), base

    start = {1: 0.0, 2: 0.0}
    for w in () if SHORT else (1, 2):
        t = time.perf_counter()
        with local_client(w):
            pass
        start[w] = time.perf_counter() - t

    runs = {}
    for w in (1, 2):
        with tempfile.TemporaryDirectory() as out:
            t = time.perf_counter()
            s = run_sweep(SSP, GRIDS, out, metrics=sweep_figures, settle_time=SETTLE_TIME,
                          stop_time=STOP, master="runner", workers=w, progress=False)
            runs[w] = (time.perf_counter() - t, s.rows)
        assert all(r["status"] == "ok" for r in s.rows), s.failed
    assert [{k: r[k] for k in FIGS} for r in runs[1][1]] == \
        [{k: r[k] for k in FIGS} for r in runs[2][1]] == [{k: r[k] for k in FIGS} for r in base]

    t_empty = 0.0
    if not SHORT:                  # a third cluster: too slow for the short mode
        with tempfile.TemporaryDirectory() as out:
            t = time.perf_counter()
            run_sweep(SSP, [parse_grid(f"amplifier.seed=1:{EMPTY}:{EMPTY}")], out, stop_time=STOP,
                      master="runner", workers=1, progress=False, metrics=sweep_figures,
                      settle_time=SETTLE_TIME, point_function=empty_point)
            t_empty = time.perf_counter() - t - start[1]

    rate = lambda sec: 60.0 * n / sec  # noqa: E731
    mean_wall = lambda rows: sum(r["wall_s"] for r in rows) / len(rows)  # noqa: E731
    print(f"in-process, no Dask: {t_base:6.1f} s  {rate(t_base):5.1f} points/min  "
          f"(a run: {mean_wall(base):.2f} s)")
    for w in (1, 2):
        sec, rows = runs[w]
        started = "not timed (short mode)" if SHORT else f"{start[w]:.1f} s"
        print(f"Dask, {w} worker{'s' if w > 1 else ' '}:    {sec:6.1f} s  {rate(sec):5.1f} points/min  "
              f"(a run on its worker: {mean_wall(rows):.2f} s; cluster start-up alone {started})")
    t1, t2 = runs[1][0], runs[2][0]
    print(f"speed-up of 2 workers over 1: ratio {t1 / t2:.2f}x (target >= 1.6; "
          f"{t1 / t2 / 2 * 100:.0f} % parallel efficiency)")
    if SHORT:
        print(f"overhead per point, 1 worker against the baseline: {(t1 - t_base) / n:.2f} s "
              f"including the cluster start-up (short mode: no empty points)")
    else:
        print(f"overhead per point, 1 worker against the baseline: {(t1 - t_base) / n:.2f} s "
              f"including the cluster start-up, {(t1 - start[1] - t_base) / n:.3f} s without it "
              f"(the workers' first imports); {t_empty / EMPTY * 1e3:.1f} ms per point of "
              f"{EMPTY} empty points (submit, result, the point's record written and synced)")
    busy = {w: sum(r["wall_s"] for r in runs[w][1]) / (w * (runs[w][0] - start[w])) for w in (1, 2)}
    print(f"workers busy running points: {busy[1] * 100:.0f} % (1 worker), {busy[2] * 100:.0f} % "
          "(2 workers) of the sweep's time after the cluster start-up")
    print(f"2 runs at once take {mean_wall(runs[2][1]) / mean_wall(runs[1][1]):.2f}x the "
          f"seconds of one run alone (1.00 on two free cores); load average now "
          f"{os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
