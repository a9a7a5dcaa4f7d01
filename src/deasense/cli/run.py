"""``deasense run``: one .ssp through the chosen master, its self-sensing error printed, the
results in their own folder ``<out>/runs/<run name>/``.

    deasense run ssp/Sweep0to2Hz.ssp [--stop-time T] [--set amplifier.seed=3] [--master cores]
"""
from __future__ import annotations

import shutil
import time
from pathlib import Path

from ..analysis.accuracy import (LATE_FRACTION, SETTLE_TIME, SMALL_STROKE, error_figures,
                                 late_error_figures)
from ..analysis.control_plots import plot_closed_loop
from ..analysis.layout import (RUNS_DIR, decimation, default_decimation, fresh_folder, run_name,
                               safe_name, save_result, size_text)
from ..analysis.plots import plot_run
from ..analysis.tracking import TRACKING_FROM, is_closed_loop, tracking_figures
from ..cosim import ssp as sspfile
from ..cosim.experiments import EXPERIMENTS
from ..cosim.masters import MASTERS, simulate
from ..cosim.runner import experiment_of
from ..files import LOCK_NAME, atomic_write, lock_folder
from .common import interval_option, project
from .overrides import UsageError, check_overrides, check_ssp, parse_set


def add_parser(sub):
    """Register ``deasense run``."""
    r = sub.add_parser("run", help="run an .ssp; results in <out>/runs/<run name>/")
    r.add_argument("ssp", nargs="?", default=None,
                   help="the system (default: the project's ssp/DEASelfSensing.ssp)")
    r.add_argument("--stop-time", type=float)
    r.add_argument("--step-size", type=float)
    r.add_argument("--parameter-set", action="append", metavar="SSV",
                   help=".ssv with component.variable names, applied on top; repeatable, applied "
                        "in order (e.g. ssp/PaperDevice.ssv, then ssp/PaperDeviceCalibration.ssv)")
    r.add_argument("--set", action="append", metavar="COMP.VAR=VALUE", help="override one parameter")
    r.add_argument("--master", choices=MASTERS, default="runner",
                   help="runner: this project's Jacobi master over FMI (default); stock: "
                        "fmpy.ssp.simulation.simulate_ssp; cores: the same system without FMI")
    r.add_argument("--out", default="results", help="results folder (default results/)")
    r.add_argument("--name", help="the run's folder under <out>/runs/ (default: the run's name and "
                                  "its settings, e.g. Sweep0to2Hz+stop5+estimator.mu=0.8)")
    r.add_argument("--csv", action="store_true", help="write CSV beside the NPZ")
    interval_option(r)
    r.add_argument("--stream", metavar="FILE",
                   help="write the rows (one per output interval) to FILE.npz, FILE.csv or FILE.f64 "
                        "while running, memory flat whatever the length, readable up to the last "
                        "flush if the run is killed; no figures or plot")
    r.add_argument("--no-plot", action="store_true")
    r.add_argument("--quiet", action="store_true")
    r.set_defaults(func=cmd_run)
    return r


def _steps(result):
    h = result.meta["step_size"]
    return h, result.meta.get("steps", len(result.time) - 1)


def error_lines(result, simulated=None) -> list[str]:
    """What a run's self-sensing error was, or why there is no meaningful percentage: a run not
    longer than the settling time, or one whose stroke hardly moves, gets a note and the error
    in micrometres instead of alarming percentages of a tiny stroke."""
    if "plant.d" not in result or "estimator.d_hat" not in result:
        return []
    settle = f"{SETTLE_TIME * 1e3:.0f} ms settling time"
    if simulated is None:
        simulated = result.time[-1] - result.time[0]
    if simulated <= SETTLE_TIME:
        return [f"no error figures: the run ({simulated:g} s) is not longer than the {settle} they "
                "leave out (run longer with --stop-time)"]
    try:
        e = error_figures(result)
    except ValueError as exc:
        return [f"no error figures: {exc}"]
    um = e.stroke * 1e6 / 100.0
    if e.stroke < SMALL_STROKE:
        return [f"note: after the {settle} the stroke moves only {e.stroke * 1e6:.1f} um (the paper's "
                f"runs move 2-3 mm), too little to give the error in % of it; run longer (--stop-time) "
                f"to cover the waveform. Self-sensing error d_hat - d: mean {e.mean * um:+.1f} um, RMS "
                f"{e.rms * um:.1f} um, peak {abs(e.peak) * um:.1f} um"]
    lines = [f"self-sensing error d_hat - d after the {settle}, in % of the {e.stroke * 1e3:.3f} mm "
             f"stroke range: mean {e.mean:+.2f} %, RMS {e.rms:.2f} %, peak {abs(e.peak):.2f} % (mean "
             f"{e.mean * um:+.1f} um, RMS {e.rms * um:.1f} um, peak {abs(e.peak) * um:.1f} um)"]
    t0, t1 = result.time[0], result.time[-1]
    start = t1 - LATE_FRACTION * (t1 - t0)
    if start > t0 + SETTLE_TIME:
        late = late_error_figures(result)
        lum = late.stroke * 1e6 / 100.0
        where = f"in the last {LATE_FRACTION * 100:.0f} % of the run ({start:.3g}-{t1:.3g} s)"
        if late.stroke < SMALL_STROKE:
            lines.append(f"{where} the stroke moves only {late.stroke * 1e6:.1f} um; peak error "
                         f"{abs(late.peak) * lum:.1f} um")
        else:
            lines.append(f"{where}: RMS {late.rms:.2f} %, peak {abs(late.peak):.2f} % of the "
                         f"{late.stroke * 1e3:.3f} mm stroke range there (peak {abs(late.peak) * lum:.1f} um)")
    return lines


def checked_request(args):
    """The .ssp, its structure and the checked overrides of a `deasense run`, or UsageError."""
    proj = project()
    ssp = check_ssp(args.ssp if args.ssp else proj.ssp("DEASelfSensing"), proj.ssp_dir)
    structure = sspfile.read_ssp(ssp)
    values = {}
    for pset in map(Path, args.parameter_set or ()):
        if not pset.is_file():
            raise UsageError(f"--parameter-set {pset} does not exist")
        values.update(check_overrides(structure, sspfile.read_ssv(pset), source=str(pset)))
    overrides = check_overrides(structure, parse_set(args.set))
    values.update(overrides)
    return ssp, structure, values, overrides


def _run_streamed(args, ssp, values, interval):
    """`deasense run --stream FILE`: the master writes one row per output interval to FILE in
    chunks while it runs (memory stays flat); no figures, no plot (read FILE with
    deasense.cosim.results.Result.load)."""
    if args.master == "stock":
        raise UsageError("--master stock cannot stream (fmpy's simulate_ssp keeps every step)")
    if not str(args.stream).endswith((".npz", ".csv", ".f64")):
        raise UsageError(f"--stream {args.stream}: the file must end in .npz, .csv or .f64")
    t = time.perf_counter()
    result = simulate(ssp, args.master, progress=not args.quiet, stop_time=args.stop_time,
                      step_size=args.step_size, parameters=values, output_interval=interval,
                      stream_to=args.stream)
    wall = time.perf_counter() - t
    h, steps = _steps(result)
    print(f"{ssp.stem}: {steps} steps of {h * 1e6:.0f} us, {steps * h:.3f} s simulated in {wall:.1f} s, "
          f"{args.master} master; {result.meta['stream']['rows']} rows (one every "
          f"{interval * 1e3:g} ms) streamed to {args.stream}")
    return 0


def cmd_run(args):
    """Run one .ssp, print its errors, write its data, figure and summary."""
    ssp, structure, values, overrides = checked_request(args)
    _, h, _ = experiment_of(structure, None, args.stop_time, args.step_size)
    every = (default_decimation(h) if args.output_interval is None
             else decimation(args.output_interval, h))
    if args.stream:
        return _run_streamed(args, ssp, values, every * h)
    name = safe_name(args.name) if args.name else run_name(
        ssp, stop_time=args.stop_time, step_size=args.step_size, master=args.master,
        parameter_set=args.parameter_set, overrides=overrides)
    folder = Path(args.out) / RUNS_DIR / name
    # held from before the run to the last file: a second run into the same folder is refused
    # at once instead of mixing its files with this one's
    fresh = not folder.exists()
    try:
        with lock_folder(folder, "deasense run"):
            return _run_into(args, ssp, values, name, folder, every)
    finally:
        # a run stopped before writing leaves no folder behind that it made for itself
        if fresh and folder.is_dir() and {p.name for p in folder.iterdir()} <= {LOCK_NAME}:
            shutil.rmtree(folder, ignore_errors=True)


def _run_into(args, ssp, values, name, folder, every):
    t = time.perf_counter()
    result = simulate(ssp, args.master, progress=not args.quiet, stop_time=args.stop_time,
                      step_size=args.step_size, parameters=values)
    wall = time.perf_counter() - t
    h, steps = _steps(result)
    sim = steps * h
    lines = [f"{name}: {steps} steps of {h * 1e6:.0f} us, {sim:.3f} s simulated in {wall:.1f} s "
             f"({sim / wall:.2f}x real time), {args.master} master"]
    lines += error_lines(result, sim)
    if is_closed_loop(result) and sim > TRACKING_FROM:
        lines += str(tracking_figures(result)).splitlines()
    replaced = fresh_folder(folder)
    files = save_result(result, folder, ssp.stem, csv=args.csv, every=every)
    kept = (f"one row every {every} steps ({every * h * 1e3:g} ms; --output-interval)" if every > 1
            else "every step")
    if not args.no_plot and "plant.d" in result and "estimator.d_hat" in result:
        exp = EXPERIMENTS.get(ssp.stem)
        title = f"{exp.title} ({exp.figure}): {name}" if exp else name
        files.append(plot_run(result, folder / f"{ssp.stem}.png", title))
    if not args.no_plot and is_closed_loop(result):
        files.append(plot_closed_loop(result, folder / f"{ssp.stem}_control.png", name))
    written = (f"wrote {folder}/: " + ", ".join(f"{f.name} ({size_text([f])})" for f in files)
               + f"; data: {kept}" + (" (replaced the earlier run with the same settings)" if replaced else ""))
    atomic_write(folder / "summary.txt",
                 "\n".join(["deasense " + " ".join(args.argv), *lines, written]) + "\n")
    for line in lines + [written]:
        print(line)
    return 0
