"""``deasense sweep``: a parameter grid of one .ssp on Dask (see :mod:`deasense.cosim.sweep`).

    deasense sweep ssp/Sine0p5Hz.ssp --grid estimator.mu=0.6,0.7,0.8 \\
        --grid estimator.tau_f=0,250e-6,500e-6 --stop-time 4 --workers 2 --out results/mu-tau
"""
from __future__ import annotations

import sys
from ..analysis.accuracy import SETTLE_TIME, sweep_figures
from ..analysis.sweep_plots import plot_sweep
from ..cosim import ssp as sspfile
from ..cosim.interrupt import Interrupted
from ..cosim.parallel import ClusterError
from ..cosim.sweep import parse_grid, run_sweep
from .common import project
from .overrides import UsageError, check_overrides, check_ssp, parse_set


def add_parser(sub):
    """Register `deasense sweep` on the CLI's subparsers."""
    s = sub.add_parser(
        "sweep", help="run a parameter grid of an .ssp on Dask; sweep.csv/.parquet/.json/.png",
        description="Each point of the Cartesian product of the --grid options is one run of "
                    "SSP with those overrides; OUT/sweep.csv gets one row per point (the grid's "
                    "columns, then mean, rms, peak in % of the run's stroke range as in Table IV, "
                    "wall_s, stroke_mm, status, error).  Running the same command again resumes.")
    s.add_argument("ssp", help="the system (.ssp, self-contained)")
    s.add_argument("--grid", action="append", required=True, metavar="COMP.VAR=V1,V2,...",
                   help="values of one parameter (or COMP.VAR=START:STOP:COUNT); repeat for more "
                        "dimensions, the first varies slowest")
    s.add_argument("--set", action="append", metavar="COMP.VAR=VALUE",
                   help="a parameter fixed for every point")
    s.add_argument("--stop-time", type=float, help="stop time of every run [s] (default: the SSD's)")
    s.add_argument("--master", choices=("runner", "cores"), default="runner",
                   help="runner: the FMUs over FMI (default); cores: the same system without FMI "
                        "(identical numbers, about 3x faster)")
    s.add_argument("--workers", type=int,
                   help="worker processes of the local Dask cluster (default: all cores)")
    s.add_argument("--scheduler", metavar="ADDRESS",
                   help="use the Dask scheduler at ADDRESS (tcp://host:8786) instead of a local "
                        "cluster; its workers need deasense installed (docs/SWEEPS.md)")
    s.add_argument("--retry-failed", action="store_true",
                   help="run again the points recorded with an error or a timeout (crashed points "
                        "always are)")
    s.add_argument("--point-timeout", type=float, metavar="SECONDS",
                   help="wall time one point may take before it is recorded with status timeout "
                        "and its worker replaced (default: 60 s + 30 s per simulated second; "
                        "inf: no limit)")
    s.add_argument("--out", required=True, help="folder of the results (and of the resume state)")
    s.add_argument("--no-plot", action="store_true")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_sweep)
    return s


def cmd_sweep(args):
    """`deasense sweep`: a parameter grid of an .ssp on Dask (see docs/SWEEPS.md)."""
    if args.workers is not None and args.workers < 1:
        raise UsageError("--workers must be at least 1")
    if args.workers is not None and args.scheduler:
        raise UsageError("--workers sizes the local cluster; with --scheduler the cluster's "
                         "workers are used")
    ssp = check_ssp(args.ssp, project().ssp_dir)
    # fixed values are checked here (type, range); swept ones by each run, so that one
    # refused value is one failed point
    fixed = check_overrides(sspfile.read_ssp(ssp), parse_set(args.set))
    try:
        grids = [parse_grid(g) for g in args.grid]
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    try:
        sweep = run_sweep(ssp, grids, args.out, metrics=sweep_figures, settle_time=SETTLE_TIME,
                          stop_time=args.stop_time, master=args.master, workers=args.workers,
                          scheduler=args.scheduler, parameters=fixed,
                          retry_failed=args.retry_failed, progress=not args.quiet,
                          plot=None if args.no_plot else plot_sweep,
                          point_timeout=args.point_timeout)
    except ClusterError as exc:
        print(f"deasense sweep: {exc}", file=sys.stderr)
        return 2
    except Interrupted as exc:
        print(f"deasense sweep: {exc}; run the same command again to go on", file=sys.stderr)
        return exc.exit_code
    n = len(sweep.rows)
    ok = [r for r in sweep.rows if r["status"] == "ok"]
    print(f"{n} points: {len(ok)} ok, {len(sweep.failed)} failed"
          + (f" ({sweep.reused} from an earlier run of this sweep)" if sweep.reused else ""))
    names = [g.name for g in grids]
    for r in sweep.failed:
        where = ", ".join(f"{k}={r[k]!r}" for k in names)
        print(f"  {r['status']}: {where}: {r['error']}")
    if ok:
        best = min(ok, key=lambda r: r["peak"])
        print("smallest peak error: " + f"{best['peak']:.2f} % (mean {best['mean']:+.2f} %, "
              f"RMS {best['rms']:.2f} % of the {best['stroke_mm']:.3f} mm stroke) at "
              + ", ".join(f"{k}={best[k]!r}" for k in names))
    for f in sweep.files.values():
        print(f"wrote {f}")
    return 1 if sweep.failed else 0
