"""Command line: run an SSP, calibrate, print the paper's Table IV, list FMU variables, plot.

Usage::

    deasense run ssp/Sweep0to2Hz.ssp [--stop-time T] [--set amplifier.seed=3] [--master runner|stock|cores]
                                      # results in results/runs/<run name>/
    deasense calibrate                # runs ssp/Calibration.ssp, writes ssp/src/calibration.ssv
    deasense table                    # calibrate if needed, the four runs, Table IV; results/table/
    deasense variables fmus/DEAPlant.fmu   # the variable table of a model description
    deasense plot results/fmpy/plant_step.csv d C   # signals of a CSV/NPZ over time, into a PNG
"""
from __future__ import annotations

import argparse
import hashlib
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..fmu.table import FMUS
from .layout import (CALIBRATION_DIR, OUTPUT_INTERVAL, RUNS_DIR, TABLE_DIR, decimation, fresh_folder,
                     run_name, safe_name, save_result, size_text)
from .overrides import UsageError, check_overrides, check_ssp, parse_set


def project_root() -> Path:
    """The project folder (with ssp/ and fmus/): $DEASENSE_ROOT, else the checkout this
    package lives in (an editable install), else the current folder (an installed package)."""
    if os.environ.get("DEASENSE_ROOT"):
        return Path(os.environ["DEASENSE_ROOT"]).resolve()
    checkout = Path(__file__).resolve().parents[3]
    return checkout if (checkout / "build_fmus.py").exists() else Path.cwd()


ROOT = project_root()
SSP_DIR = ROOT / "ssp"
FMU_DIR = ROOT / "fmus"
CALIBRATION = SSP_DIR / "src" / "calibration.ssv"


def _progress(label, on=True):
    """A progress callback ``(k, n)`` for the cores and the stock master, drawn like the runner's bar."""
    if not on:
        return None
    from ..cosim.runner import _Progress
    state = {"bar": None}

    def report(k, n):
        if state["bar"] is None:
            state["bar"] = _Progress(n, label)
            state["next"] = state["bar"].every
        bar = state["bar"]
        if k >= n:
            bar.close()
        elif k >= state["next"]:
            bar.update(k)
            state["next"] = (k // bar.every + 1) * bar.every
    return report


def simulate(ssp_path, master="runner", progress=True, parameters=None, parameter_set=None, **kw):
    """Run with one of the three masters; all return a :class:`Result` in the runner's layout.

    ``parameters`` / ``parameter_set`` as for :func:`deasense.cosim.runner.run_ssp`; the CLI
    checks them first (:func:`deasense.cli.overrides.check_overrides`), so that every master
    gets the same values and refuses the same requests.
    """
    label = Path(ssp_path).name
    if master == "runner":
        from ..cosim.runner import run_ssp
        return run_ssp(ssp_path, progress=progress, parameters=parameters,
                       parameter_set=parameter_set, **kw)
    if master == "cores":
        from ..cosim.system import run_system
        return run_system(ssp_path, progress=_progress(label, progress), parameters=parameters,
                          parameter_set=parameter_set, **kw)
    if master == "stock":
        from ..cosim import ssp as sspfile
        from ..cosim.runner import experiment_of
        from ..cosim.stock import run_stock
        ssv = Path(ssp_path).with_suffix(".ssv")
        if not ssv.exists():
            raise UsageError(f"--master stock reads its parameters from {ssv}, which does not exist "
                             "(`python build_fmus.py` writes it beside the .ssp)")
        overrides = {}
        if parameter_set is not None:
            overrides.update(sspfile.read_ssv(parameter_set) if isinstance(parameter_set, (str, os.PathLike))
                             else parameter_set)
        overrides.update(parameters or {})
        t0, h, n = experiment_of(sspfile.read_ssp(ssp_path), kw.get("start_time"), kw.get("stop_time"),
                                 kw.get("step_size"))
        return run_stock(ssp_path, t0 + n * h, h, ssv, parameters=overrides,
                         progress=_progress(label, progress))
    raise UsageError(f"unknown master {master!r}")


def _steps(result):
    h = result.meta["step_size"]
    return h, result.meta.get("steps", len(result.time) - 1)


def error_lines(result, simulated=None) -> list[str]:
    """What a run's self-sensing error was, or why there is no meaningful percentage: a run not
    longer than the settling time, or one whose stroke hardly moves, gets a note and the error
    in micrometres instead of alarming percentages of a tiny stroke."""
    from ..analysis.accuracy import (LATE_FRACTION, SETTLE_TIME, SMALL_STROKE, error_figures,
                                     late_error_figures)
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


def _checked_request(args):
    """The .ssp, its structure and the checked overrides of a `deasense run`, or UsageError."""
    from ..cosim import ssp as sspfile
    ssp = check_ssp(args.ssp, SSP_DIR)
    structure = sspfile.read_ssp(ssp)
    values = {}
    if args.parameter_set:
        pset = Path(args.parameter_set)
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
    if not str(args.stream).endswith((".npz", ".csv")):
        raise UsageError(f"--stream {args.stream}: the file must end in .npz or .csv")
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
    """`deasense run`: one .ssp through the chosen master, errors printed, results in its own folder."""
    from ..cosim.runner import experiment_of
    ssp, structure, values, overrides = _checked_request(args)
    _, h, _ = experiment_of(structure, None, args.stop_time, args.step_size)
    every = decimation(OUTPUT_INTERVAL if args.output_interval is None else args.output_interval, h)
    if args.stream:
        return _run_streamed(args, ssp, values, every * h)
    name = safe_name(args.name) if args.name else run_name(
        ssp, stop_time=args.stop_time, step_size=args.step_size, master=args.master,
        parameter_set=args.parameter_set, overrides=overrides)
    folder = Path(args.out) / RUNS_DIR / name
    t = time.perf_counter()
    result = simulate(ssp, args.master, progress=not args.quiet, stop_time=args.stop_time,
                      step_size=args.step_size, parameters=values)
    wall = time.perf_counter() - t
    h, steps = _steps(result)
    sim = steps * h
    lines = [f"{name}: {steps} steps of {h * 1e6:.0f} us, {sim:.3f} s simulated in {wall:.1f} s "
             f"({sim / wall:.2f}x real time), {args.master} master"]
    lines += error_lines(result, sim)
    from ..analysis.tracking import TRACKING_FROM, is_closed_loop, tracking_figures
    if is_closed_loop(result) and sim > TRACKING_FROM:
        lines += str(tracking_figures(result)).splitlines()
    replaced = fresh_folder(folder)
    files = save_result(result, folder, ssp.stem, csv=args.csv, every=every)
    kept = (f"one row every {every} steps ({every * h * 1e3:g} ms; --output-interval)" if every > 1
            else "every step")
    if not args.no_plot and "plant.d" in result and "estimator.d_hat" in result:
        from ..analysis.plots import plot_run
        from ..cosim.experiments import EXPERIMENTS
        exp = EXPERIMENTS.get(ssp.stem)
        title = f"{exp.title} ({exp.figure}): {name}" if exp else name
        files.append(plot_run(result, folder / f"{ssp.stem}.png", title))
    if not args.no_plot and is_closed_loop(result):
        from ..analysis.control_plots import plot_closed_loop
        files.append(plot_closed_loop(result, folder / f"{ssp.stem}_control.png", name))
    written = (f"wrote {folder}/: " + ", ".join(f"{f.name} ({size_text([f])})" for f in files)
               + f"; data: {kept}" + (" (replaced the earlier run with the same settings)" if replaced else ""))
    (folder / "summary.txt").write_text("\n".join(["deasense " + " ".join(args.argv), *lines, written]) + "\n")
    for line in lines + [written]:
        print(line)
    return 0


# ---- calibration ------------------------------------------------------------------------
def _fmu_sources(name):
    """{path inside the private package: bytes} of the modules fmus/<name>.fmu carries."""
    import zipfile
    out = {}
    with zipfile.ZipFile(FMU_DIR / f"{name}.fmu") as z:
        for n in z.namelist():
            parts = n.split("/")
            if len(parts) >= 3 and parts[0] == "resources" and parts[1].startswith("_deasense_") \
                    and n.endswith(".py"):
                out["/".join(parts[2:])] = z.read(n)
    return out


def fmus_are_current() -> bool:
    """True when every FMU carries exactly the runtime modules of src/deasense it is built from."""
    from ..fmu.build import PACKAGE, runtime_files
    try:
        return all(_fmu_sources(spec.name) == {p.as_posix(): (PACKAGE / p).read_bytes()
                                               for p in runtime_files(spec)} for spec in FMUS)
    except FileNotFoundError:
        return False


def calibration_fingerprint() -> str:
    """Hash of what the calibration depends on: the calibration run (SSD with its bindings)
    and the modules the FMUs that run it carry (as built: editing a plot, the CLI or the
    runner changes nothing inside an FMU and so leaves the calibration current).  Only the
    FMUs the calibration SSD uses count: the position controller is not in that run."""
    from ..cosim.packaging import compose_ssd, fmus_of
    ssd = compose_ssd("Calibration", SSP_DIR)[0]
    h = hashlib.sha256(ssd)
    for name in fmus_of(ssd):
        for rel, data in sorted(_fmu_sources(name).items()):
            h.update(rel.encode())
            h.update(data)
    return h.hexdigest()[:16]


def _warn_if_fmus_stale():
    if not fmus_are_current():
        print("warning: fmus/*.fmu do not hold the current src/deasense; run `python build_fmus.py` "
              "(the runs below use the FMUs as built)", file=sys.stderr)


def calibration_state():
    """'missing', 'stale' or 'current'."""
    if not CALIBRATION.exists():
        return "missing"
    if not all((FMU_DIR / f"{spec.name}.fmu").exists() for spec in FMUS):
        return "stale"
    m = re.search(r"fingerprint: (\w+)", CALIBRATION.read_text())
    return "current" if m and m.group(1) == calibration_fingerprint() else "stale"


def calibrate(out: Path, progress=True, master="runner", every=None, csv=False):
    """Run the calibration experiment, fit d_hat(C_hat) against the plant's stroke, write the .ssv;
    ``out`` gets calibration_fit.png and the run's data (Calibration_uncalibrated.npz)."""
    import numpy as np
    from ..analysis.accuracy import SETTLE_TIME
    from ..analysis.calibration_fit import fit_calibration
    from ..cosim.packaging import pack
    from ..analysis.plots import plot_calibration
    from ..core.estimator.calibration import polynomial
    from ..cosim import ssp as sspfile

    pack("Calibration", FMU_DIR, SSP_DIR)
    result = simulate(SSP_DIR / "Calibration.ssp", master, progress=progress)
    keep = result.time >= result.time[0] + SETTLE_TIME
    c_hat, d = result["estimator.C_hat"][keep], result["plant.d"][keep]
    fit = fit_calibration(c_hat, d)
    values = {f"estimator.{k}": v for k, v in fit.items()}
    from ..core.estimator import SelfSensingEstimatorCore
    specs = {p.name: p for p in SelfSensingEstimatorCore.PARAMETERS}
    specs = {f"estimator.{k}": v for k, v in specs.items()}
    text = sspfile.to_bytes(sspfile.parameter_set_element("calibration", values, specs)).decode()
    resid = np.array([polynomial(c, fit["c_ref"], fit["calib_a0"], fit["calib_a1"], fit["calib_a2"],
                                 fit["calib_a3"]) for c in c_hat]) - d
    header = (f"<!-- Written by `deasense calibrate` from the Calibration run (0.5 Hz unipolar sine, "
              f"Sec. IV.B): third-order least-squares fit of the plant stroke d against C_hat, "
              f"{c_hat.size} samples after {SETTLE_TIME} s; fit residual RMS "
              f"{np.sqrt(np.mean(resid ** 2)) * 1e6:.2f} um, max {np.max(np.abs(resid)) * 1e6:.2f} um. "
              f"Do not edit by hand. fingerprint: {calibration_fingerprint()} -->\n")
    text = text.replace("?>\n", "?>\n" + header, 1)
    CALIBRATION.write_text(text)
    out.mkdir(parents=True, exist_ok=True)
    poly = np.vectorize(lambda c: polynomial(c, fit["c_ref"], fit["calib_a0"], fit["calib_a1"],
                                              fit["calib_a2"], fit["calib_a3"]))
    plot_calibration(c_hat, d, poly, out / "calibration_fit.png", fit["c_ref"], kind="fit",
                     run="Calibration")
    h = result.meta["step_size"]
    save_result(result, out, "Calibration_uncalibrated", csv=csv,
                every=decimation(OUTPUT_INTERVAL if every is None else every, h))
    return fit, result


def cmd_calibrate(args):
    """`deasense calibrate`: the calibration run, the fit, ssp/src/calibration.ssv, the SSPs repacked."""
    _warn_if_fmus_stale()
    if getattr(args, "config", "paper") == "best":
        # issue 16: the best configuration's own calibration, fitted on the calibration run
        from ..analysis.best import write_best
        from ..cosim.packaging import pack_all
        path, values = write_best()
        pack_all(FMU_DIR, SSP_DIR)
        print("best configuration: " + ", ".join(f"{k} = {v:.6g}" for k, v in values.items()))
        print(f"wrote {path} and repacked the SSPs (ssp/Best.ssv is its copy)")
        return 0
    out = Path(args.out) / CALIBRATION_DIR
    fit, _ = calibrate(out, progress=not args.quiet, every=args.output_interval, csv=args.csv)
    from ..cosim.packaging import pack_all
    pack_all(FMU_DIR, SSP_DIR)
    print("calibration: " + ", ".join(f"{k} = {v:.6g}" for k, v in fit.items()))
    print(f"wrote {CALIBRATION} and repacked the SSPs; {out}/: calibration_fit.png, "
          "Calibration_uncalibrated.npz")
    return 0


def _calibration_check(result, path):
    """The bound polynomial on a validation run: its d_hat against the plant's stroke, and the
    residual in bins of the stroke (calibration_check.png)."""
    import numpy as np
    from ..analysis.accuracy import SETTLE_TIME
    from ..core.estimator.calibration import polynomial
    from ..analysis.plots import plot_calibration
    p = result.meta["parameters"]["estimator"]
    coef = [p[k] for k in ("c_ref", "calib_a0", "calib_a1", "calib_a2", "calib_a3")]
    keep = result.time >= result.time[0] + SETTLE_TIME
    poly = np.vectorize(lambda c: polynomial(c, *coef))
    seed = result.meta["parameters"].get("amplifier", {}).get("seed")
    run = "0.5 Hz validation run" + (f" (Sine0p5Hz, noise seed {seed})" if seed is not None else "")
    return plot_calibration(result["estimator.C_hat"][keep], result["plant.d"][keep], poly, path,
                            coef[0], kind="check", run=run)


@dataclass
class TableRun:
    """What the main job keeps of one run (small: it may come back from another process)."""
    name: str
    title: str
    errors: object          # analysis.accuracy.Errors over the run after the settling time
    late: object            # the same over its last part (late_error_figures)
    simulated: float        # s
    wall: float             # s
    files: list = field(default_factory=list)


def table_run(name, out: Path, master="runner", progress=True, parameters=None, save=True,
              csv=False, every=None) -> TableRun:
    """One run of the main job: simulate experiment ``name``, its error figures and, with
    ``save``, its data (thinned), figure and (for Sine0p5Hz) calibration_check.png in ``out``."""
    from ..analysis.accuracy import error_figures, late_error_figures
    from ..cosim.experiments import EXPERIMENTS
    exp = EXPERIMENTS[name]
    t = time.perf_counter()
    result = simulate(SSP_DIR / f"{name}.ssp", master, progress=progress, parameters=parameters)
    wall = time.perf_counter() - t
    files = []
    if save:
        from ..analysis.plots import plot_run
        h = result.meta["step_size"]
        files = save_result(result, out, name, csv=csv,
                            every=decimation(OUTPUT_INTERVAL if every is None else every, h))
        files.append(plot_run(result, out / f"{name}.png", f"{exp.title} ({exp.figure})"))
        if name == "Sine0p5Hz":
            files.append(_calibration_check(result, out / "calibration_check.png"))
    h, steps = _steps(result)
    return TableRun(name, exp.title, error_figures(result), late_error_figures(result), steps * h,
                    wall, [str(f) for f in files])


#: The noise-free pass: the same runs with the measurement noise switched off (the calibration
#: kept), on the in-process cores (bit-identical to the FMUs, 4x faster): what is left is the
#: cubic calibration and the filter delay, i.e. the estimator's systematic error.
NOISE_FREE = {"amplifier.v_noise": 0.0, "amplifier.i_noise": 0.0}


def table_job(job) -> TableRun:
    """One independent run of the main job, as one picklable argument (for a parallel map):
    ``(name, kind, master, out, progress, csv, output_interval)`` with kind ``"validation"``
    (saved in ``out``) or ``"noise-free"`` (:data:`NOISE_FREE` on the cores, nothing saved)."""
    name, kind, master, out, progress, csv, every, *extra = job
    extra = extra[0] if extra else None    # issue 16: the best configuration's parameters
    if kind == "noise-free":
        return table_run(name, Path(out), "cores", progress=progress,
                         parameters={**(extra or {}), **NOISE_FREE}, save=False)
    if extra is not None:                  # figures only: the paper configuration's files stay
        return table_run(name, Path(out), master, progress=progress, parameters=extra, save=False)
    return table_run(name, Path(out), master, progress=progress, csv=csv, every=every)


def cmd_table(args):
    """`deasense table`: calibrate if needed, the validation runs (in parallel with --jobs), Table IV."""
    from ..analysis.accuracy import LATE_NOTE, TABLE_TITLE, format_table
    from ..cosim.experiments import EXPERIMENTS, VALIDATION
    from ..cosim.packaging import pack_all
    from ..cosim.parallel import default_jobs, imap
    if args.jobs is not None and args.jobs < 1:
        raise UsageError("--jobs must be at least 1")
    out = Path(args.out) / TABLE_DIR
    out.mkdir(parents=True, exist_ok=True)
    _warn_if_fmus_stale()
    state = calibration_state()
    if state != "current" or args.recalibrate:
        print(f"calibration is {state if not args.recalibrate else 'requested'}: running the calibration experiment")
        fit, _ = calibrate(out, progress=not args.quiet, every=args.output_interval, csv=args.csv)
        print("calibration: " + ", ".join(f"{k} = {v:.6g}" for k, v in fit.items()))
    pack_all(FMU_DIR, SSP_DIR)
    paper = {EXPERIMENTS[n].title: EXPERIMENTS[n].paper_errors for n in VALIDATION}
    n_jobs = default_jobs() if args.jobs is None else args.jobs
    bars = n_jobs == 1 and not args.quiet  # bars from parallel workers would interleave
    jobs = [(name, "validation", args.master, str(out.resolve()), bars, args.csv,
             args.output_interval) for name in VALIDATION]
    if not args.no_noise_free:
        jobs += [(name, "noise-free", "cores", str(out.resolve()), bars, False, None)
                 for name in VALIDATION]
    best = None
    if getattr(args, "config", "paper") == "best":
        from ..analysis.best import best_state, read_best
        if best_state() != "current":
            raise UsageError(f"ssp/src/best.ssv is {best_state()}: run `deasense calibrate --config "
                             "best` (or `python -m deasense.analysis.best --write`) first")
        best = read_best()
        jobs += [(name, "validation", args.master, str(out.resolve()), bars, False, None, best)
                 for name in VALIDATION]
        if not args.no_noise_free:
            jobs += [(name, "noise-free", "cores", str(out.resolve()), bars, False, None, best)
                     for name in VALIDATION]
    # the runs are independent: with --jobs > 1 on that many worker processes, all submitted
    # at once; either way each result comes back in this order, as soon as it is done
    if n_jobs > 1 and not args.quiet:
        print(f"{len(jobs)} independent runs on {min(n_jobs, len(jobs))} worker processes "
              "(--jobs 1: one after the other, with a progress bar each)", file=sys.stderr)
    done = imap(table_job, jobs, n_jobs)
    print(f"the {len(VALIDATION)} validation runs of Table IV ({', '.join(VALIDATION)}) on the "
          f"{args.master} master; results in {out}/")
    runs = []
    for name in VALIDATION:
        r = next(done)
        runs.append(r)
        print(f"{name}: {r.simulated:.1f} s simulated in {r.wall:.1f} s ({r.simulated / r.wall:.2f}x real "
              f"time), stroke {r.errors.stroke * 1e3:.2f} mm; wrote "
              f"{', '.join(Path(f).name for f in r.files)} ({size_text(r.files)})")

    def table(rs):
        return format_table([(r.title, r.errors) for r in rs], paper, {r.title: r.late for r in rs})
    text = TABLE_TITLE + ":\n" + table(runs) + "\n"
    if not args.no_noise_free:
        print(f"noise-free pass: the same {len(VALIDATION)} runs with v_noise = i_noise = 0 on the "
              "in-process cores (bit-identical to the FMUs, about 4x faster); only their error "
              "figures are kept")
        quiet_runs = []
        for name in VALIDATION:
            r = next(done)
            quiet_runs.append(r)
            print(f"{name} without noise: {r.simulated:.1f} s simulated in {r.wall:.1f} s")
        text += ("\nThe same runs without measurement noise (v_noise = i_noise = 0; "
                 "calibration, filters and delays unchanged):\n" + table(quiet_runs) + "\n")
    if best is not None:
        text += best_tables(done, runs, quiet_runs if not args.no_noise_free else None, table)
    text += "\n" + LATE_NOTE + ".\n"
    print("\n" + text, end="")
    (out / "table_iv.txt").write_text(text)
    files = [p for p in out.iterdir() if p.is_file()]
    interval = OUTPUT_INTERVAL if args.output_interval is None else args.output_interval
    print(f"\n{out}/ holds {len(files)} files, {size_text(files)} (data: "
          + (f"one row every {interval * 1e3:g} ms" if interval else "every step")
          + f", NPZ{' and CSV' if args.csv else ''}; figures from the full record)")
    return 0


def best_tables(done, runs, quiet_runs, table) -> str:
    """`deasense table --config best`: Table IV of the best configuration (ssp/Best.ssv, issue 16)
    beside the paper configuration's, and the ratios best / paper per run."""
    from ..cosim.experiments import VALIDATION
    from ..analysis.best import CONFIG
    best = [next(done) for _ in VALIDATION]
    opts = ", ".join(f"{k.split('.', 1)[1]} = {v!r}" for k, v in CONFIG.items())
    text = (f"\nThe best configuration (ssp/Best.ssv: {opts}; its own calibration, fitted on the "
            f"calibration run), same runs and noise seeds:\n" + table(best) + "\n")
    lines = ["best / paper configuration, per run: peak ratio, RMS ratio (issue 16's target: "
             "peak <= 0.5, RMS <= 1)"]
    for p, b in zip(runs, best):
        lines.append(f"  {p.name:14s} peak {abs(b.errors.peak) / abs(p.errors.peak):.2f}  "
                     f"RMS {b.errors.rms / p.errors.rms:.2f}")
    if quiet_runs is not None:
        quiet_best = [next(done) for _ in VALIDATION]
        text += "\nThe best configuration without measurement noise:\n" + table(quiet_best) + "\n"
        for p, b in zip(quiet_runs, quiet_best):
            lines.append(f"  {p.name + ' (no noise)':25s} peak "
                         f"{abs(b.errors.peak) / abs(p.errors.peak):.2f}  RMS {b.errors.rms / p.errors.rms:.2f}")
    return text + "\n" + "\n".join(lines) + "\n"


def _load_table(path: Path):
    """(time, {name: values}) of an fmpy CSV (`fmpy simulate --output-file`), a deasense CSV or NPZ."""
    import numpy as np
    if path.suffix == ".npz":
        from ..cosim.results import Result
        r = Result.load(path)
        return r.time, dict(r.signals)
    data = np.genfromtxt(path, delimiter=",", names=True, deletechars="", dtype=float)
    names = [n.strip('"') for n in data.dtype.names]
    cols = {n: np.asarray(data[raw], dtype=float) for n, raw in zip(names, data.dtype.names)}
    if "time" not in cols:
        raise UsageError(f"{path} has no 'time' column (columns: {', '.join(names)})")
    t = cols.pop("time")
    return t, cols


def cmd_plot(args):
    """`deasense plot`: a recorded CSV/NPZ as a PNG, with the units of the model descriptions."""
    from ..analysis.plots import signals_figure
    path = Path(args.file)
    if not path.is_file():
        raise UsageError(f"{path} does not exist")
    t, cols = _load_table(path)
    chosen = []
    for want in args.names or list(cols)[:8]:
        match = [n for n in cols if n == want] or [n for n in cols if n.split(".")[-1] == want]
        if not match:
            raise UsageError(f"{path} has no signal {want!r} (signals: {', '.join(cols)})")
        chosen += [m for m in match if m not in chosen]
    out = Path(args.out) if args.out else path.with_suffix(".png")
    fig = signals_figure(t, {n: cols[n] for n in chosen}, title=path.name)
    fig.savefig(out, dpi=110)
    more = (f" (the first 8 of {len(cols)} signals; name the ones you want)"
            if not args.names and len(cols) > 8 else "")
    print(f"wrote {out}: {', '.join(chosen)} over {t[0]:g}-{t[-1]:g} s{more}")
    return 0


def variable_table(fmu_path) -> str:
    """Markdown table of an FMU's variables, from its model description."""
    from fmpy import read_model_description
    md = read_model_description(str(fmu_path))
    fmt = lambda x: "" if x is None else str(x).replace("|", "/")  # noqa: E731
    order = {"input": 0, "output": 1, "parameter": 2}
    lines = ["| name | causality | type | unit | start | min | max | description |",
             "|---|---|---|---|---|---|---|---|"]
    for v in sorted(md.modelVariables, key=lambda v: (order.get(v.causality, 3), v.valueReference)):
        lines.append(f"| `{v.name}` | {v.causality} | {v.type} | {fmt(v.unit)} | {fmt(v.start)} | "
                     f"{fmt(v.min)} | {fmt(v.max)} | {fmt(v.description)} |")
    return "\n".join(lines)


BEGIN, END = "<!-- BEGIN VARIABLES (deasense variables --readme) -->", "<!-- END VARIABLES -->"


def readme_variables() -> str:
    """The README's generated variable tables of every FMU, between BEGIN and END."""
    parts = [BEGIN]
    from fmpy import read_model_description
    for name in (spec.name for spec in FMUS):
        md = read_model_description(str(FMU_DIR / f"{name}.fmu"))
        parts.append(f"\n#### {name}\n\n{md.description}\n\n{variable_table(FMU_DIR / f'{name}.fmu')}\n")
    parts.append(END)
    return "\n".join(parts)


def cmd_variables(args):
    """`deasense variables`: the variable table of an FMU, or rewrite the README's tables."""
    if not args.readme and not args.fmu:
        raise SystemExit("deasense variables: give an .fmu (or --readme)")
    if args.readme:
        readme = ROOT / "README.md"
        text = readme.read_text()
        if BEGIN not in text or END not in text:
            raise SystemExit(f"{readme} has no {BEGIN} ... {END} block")
        head, rest = text.split(BEGIN, 1)
        tail = rest.split(END, 1)[1]
        readme.write_text(head + readme_variables() + tail)
        print(f"updated the variable tables in {readme}")
        return 0
    print(variable_table(args.fmu))
    return 0


def main(argv=None):
    """The `deasense` command line; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="deasense", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    interval = dict(type=float, default=None, metavar="SECONDS",
                    help=f"time between the rows of the saved data, a multiple of the step "
                         f"(default {OUTPUT_INTERVAL * 1e3:g} ms; 0: every step)")
    r = sub.add_parser("run", help="run an .ssp; results in <out>/runs/<run name>/")
    r.add_argument("ssp", nargs="?", default=str(SSP_DIR / "DEASelfSensing.ssp"))
    r.add_argument("--stop-time", type=float)
    r.add_argument("--step-size", type=float)
    r.add_argument("--parameter-set", help=".ssv with component.variable names, applied on top")
    r.add_argument("--set", action="append", metavar="COMP.VAR=VALUE", help="override one parameter")
    r.add_argument("--master", choices=("runner", "stock", "cores"), default="runner",
                   help="runner: this project's Jacobi master over FMI (default); stock: "
                        "fmpy.ssp.simulation.simulate_ssp; cores: the same system without FMI")
    r.add_argument("--out", default="results", help="results folder (default results/)")
    r.add_argument("--name", help="the run's folder under <out>/runs/ (default: the run's name and "
                                  "its settings, e.g. Sweep0to2Hz+stop5+estimator.mu=0.8)")
    r.add_argument("--csv", action="store_true", help="write CSV beside the NPZ")
    r.add_argument("--output-interval", **interval)
    r.add_argument("--stream", metavar="FILE",
                   help="write the rows (one per output interval) to FILE.npz or FILE.csv while "
                        "running, memory flat whatever the length; no figures or plot")
    r.add_argument("--no-plot", action="store_true")
    r.add_argument("--quiet", action="store_true")
    r.set_defaults(func=cmd_run)
    c = sub.add_parser("calibrate", help="run the calibration experiment and write ssp/src/calibration.ssv")
    c.add_argument("--out", default="results", help="results folder; files in <out>/calibration/")
    c.add_argument("--csv", action="store_true")
    c.add_argument("--output-interval", **interval)
    c.add_argument("--quiet", action="store_true")
    c.add_argument("--config", choices=("paper", "best"), default="paper",
                   help="best: fit the best configuration's own calibration on the calibration "
                        "run and write ssp/src/best.ssv (issue 16) instead")
    c.set_defaults(func=cmd_calibrate)
    t = sub.add_parser("table", help="calibrate if needed, run the paper's runs, print Table IV; "
                                     "results in <out>/table/")
    t.add_argument("--out", default="results", help="results folder; files in <out>/table/")
    t.add_argument("--master", choices=("runner", "stock", "cores"), default="runner")
    t.add_argument("--recalibrate", action="store_true")
    t.add_argument("--no-noise-free", action="store_true",
                   help="skip the second table (the same runs without measurement noise)")
    t.add_argument("--csv", action="store_true", help="write CSV beside the NPZ")
    t.add_argument("--output-interval", **interval)
    t.add_argument("--jobs", type=int, metavar="N",
                   help="run the independent runs in N worker processes (default: all cores; "
                        "1: one after the other in this process); the output is the same")
    t.add_argument("--quiet", action="store_true")
    t.add_argument("--config", choices=("paper", "best"), default="paper",
                   help="best: also the best configuration (ssp/Best.ssv, issue 16) on the same "
                        "runs, its Table IV beside the paper configuration's and the ratios")
    t.set_defaults(func=cmd_table)
    from .sweep import add_parser as add_sweep
    add_sweep(sub)
    v = sub.add_parser("variables", help="print the variable table of an FMU (markdown)")
    v.add_argument("fmu", nargs="?")
    v.add_argument("--readme", action="store_true", help="rewrite the tables in README.md")
    v.set_defaults(func=cmd_variables)
    p = sub.add_parser("plot", help="plot signals of a CSV (fmpy simulate --output-file, --csv) or "
                                    ".npz over time into a PNG")
    p.add_argument("file")
    p.add_argument("names", nargs="*", help="signals to plot (default: the first 8); 'd' matches 'plant.d'")
    p.add_argument("--out", help="PNG to write (default: the file with .png)")
    p.set_defaults(func=cmd_plot)
    from .reproduce import add_parser as add_reproduce
    add_reproduce(sub)
    from ..analysis.error_budget import add_parser as add_budget
    add_budget(sub)
    args = ap.parse_args(argv)
    args.argv = argv
    try:
        return args.func(args)
    except UsageError as exc:
        print(f"deasense: {exc}", file=sys.stderr)
        return 1
    except FileNotFoundError as exc:
        print(f"deasense: {exc}; build the FMUs and SSPs first with `python build_fmus.py`",
              file=sys.stderr)
        return 2
    except Exception as exc:
        from ..cosim.runner import RunError
        from ..core.errors import DeasenseError
        if isinstance(exc, (RunError, DeasenseError, ValueError)):
            print(f"deasense: {exc}", file=sys.stderr)
            return 1
        raise


if __name__ == "__main__":
    sys.exit(main())
