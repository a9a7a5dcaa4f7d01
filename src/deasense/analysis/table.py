"""The main job: the paper's four validation runs and their Table IV (Sec. IV.B).

:func:`table_iv` calibrates when the project's calibration is not current, runs the four
validation runs (in parallel worker processes, each result back in Table IV order), runs them
again without measurement noise on the in-process cores (:data:`NOISE_FREE`: what is left is
the calibration map and the filter delay), and with ``config="best"`` the same runs with the
best configuration (``Best.ssv``) beside the paper configuration's, and the ratios.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from ..files import atomic_write
from ..cosim import project as projects
from ..cosim.experiments import EXPERIMENTS, NOISE_FREE, VALIDATION
from ..cosim.masters import simulate
from ..cosim.packaging import pack_all
from ..cosim.parallel import default_jobs, imap
from .accuracy import LATE_NOTE, TABLE_TITLE, error_figures, format_table, late_error_figures
from . import device as devices
from .best import CONFIG, best_state, read_best
from .calibration import calibrate, calibration_check, calibration_state
from .layout import OUTPUT_INTERVAL, TABLE_DIR, decimation, save_result, size_text
from .plots import plot_run


class ConfigurationError(ValueError):
    """A configuration the job needs is missing or stale (the message says how to refit it)."""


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
              csv=False, every=None, root=None) -> TableRun:
    """One run of the main job: simulate experiment ``name``, its error figures and, with
    ``save``, its data (thinned), figure and (for Sine0p5Hz) calibration_check.png in ``out``."""
    project = projects.Project(Path(root)) if root else projects.current()
    exp = EXPERIMENTS[name]
    t = time.perf_counter()
    result = simulate(project.ssp(name), master, progress=progress, parameters=parameters)
    wall = time.perf_counter() - t
    files = []
    if save:
        h = result.meta["step_size"]
        files = save_result(result, out, name, csv=csv,
                            every=decimation(OUTPUT_INTERVAL if every is None else every, h))
        files.append(plot_run(result, out / f"{name}.png", f"{exp.title} ({exp.figure})"))
        if name == "Sine0p5Hz":
            files.append(calibration_check(result, out / "calibration_check.png"))
    h = result.meta["step_size"]
    steps = result.meta.get("steps", len(result.time) - 1)
    return TableRun(name, exp.title, error_figures(result), late_error_figures(result), steps * h,
                    wall, [str(f) for f in files])


def table_job(job) -> TableRun:
    """One independent run of the main job, as one picklable argument (for a parallel map):
    ``(name, kind, master, out, progress, csv, output_interval[, parameters[, root[, base]]])``
    with kind ``"validation"`` (saved in ``out``) or ``"noise-free"`` (:data:`NOISE_FREE` on
    the cores, nothing saved); ``parameters``, when given, are the best configuration's (its
    runs keep figures only); ``base`` (the paper device with the paper configuration's
    calibration) applies under them."""
    name, kind, master, out, progress, csv, every, *extra = job
    params = extra[0] if extra else None
    root = extra[1] if len(extra) > 1 else None
    base = extra[2] if len(extra) > 2 else None
    merged = {**(base or {}), **(params or {})} or None
    if kind == "noise-free":
        return table_run(name, Path(out), "cores", progress=progress,
                         parameters={**(merged or {}), **NOISE_FREE}, save=False, root=root)
    if params is not None:                  # figures only: the paper configuration's files stay
        return table_run(name, Path(out), master, progress=progress, parameters=merged,
                         save=False, root=root)
    return table_run(name, Path(out), master, progress=progress, csv=csv, every=every, root=root,
                     parameters=merged)


def best_tables(done, runs, quiet_runs, table, device="ideal") -> str:
    """Table IV of the best configuration (``Best.ssv``, on the paper device
    ``PaperDeviceBest.ssv``) beside the paper configuration's, and the ratios best / paper per
    run (the target: peak <= 0.5 and RMS <= 1 on the ideal device, both <= 0.5 on the paper
    device)."""
    best = [next(done) for _ in VALIDATION]
    if device == "paper":
        opts = ", ".join(f"{k.split('.', 1)[1]} = {v!r}" for k, v in devices.BEST_CONFIG.items()
                         if k != "estimator.visco_tau")
        if devices.BEST_CONFIG.get("estimator.visco_tau", 0.0) > 0.0:
            opts += ", the viscoelastic-aware map (visco_k, visco_tau identified with the map)"
        text = (f"\nThe best configuration for the paper device (ssp/PaperDeviceBest.ssv: {opts}; "
                f"its own calibration, fitted on the paper device's calibration run), same runs "
                f"and noise seeds:\n" + table(best) + "\n")
        target = "peak <= 0.5, RMS <= 0.5"
    else:
        opts = ", ".join(f"{k.split('.', 1)[1]} = {v!r}" for k, v in CONFIG.items())
        text = (f"\nThe best configuration (ssp/Best.ssv: {opts}; its own calibration, fitted on the "
                f"calibration run), same runs and noise seeds:\n" + table(best) + "\n")
        target = "peak <= 0.5, RMS <= 1"
    lines = ["best / paper configuration, per run: peak ratio, RMS ratio (the best "
             f"configuration's target: {target})"]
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


def _device_calibration(config, project, recalibrate, echo):
    """The paper device's calibration of ``config``, refitted on its calibration run when it
    is not current (or ``recalibrate``); returns its estimator values."""
    state = devices.calibration_state(config, project)
    if state != "current" or recalibrate:
        echo(f"the {config} configuration's calibration on the paper device is "
             f"{state if not recalibrate else 'requested'}: running the calibration experiment "
             "on the paper device")
        path, values = devices.write_calibration(config, project)
        echo(f"wrote {project.display(path)}: " + ", ".join(
            f"{k.split('.', 1)[1]} = {v:.6g}" for k, v in values.items() if "calib" in k or "c_ref" in k))
    return devices.read_calibration(config, project)


def table_iv(out: Path, project: projects.Project | None = None, master="runner", jobs=None,
             recalibrate=False, noise_free=True, csv=False, output_interval=None, quiet=False,
             config="paper", echo=print, note=None, device="ideal") -> str:
    """Run the main job into ``out`` (``<results>/table``) and return Table IV's text (also
    written to ``out/table_iv.txt``); ``echo`` gets the progress lines, ``note`` (default
    ``echo``) the remarks meant for stderr.  ``device="paper"``: every run on the paper device
    (:mod:`deasense.analysis.device`), each configuration with its calibration on that device
    (refitted on the device's calibration run when it is not current)."""
    project = project or projects.current()
    note = note or echo
    if jobs is not None and jobs < 1:
        raise ValueError("--jobs must be at least 1")
    if device not in devices.DEVICES:
        raise ValueError(f"device = {device!r}: one of {', '.join(devices.DEVICES)}")
    best = base = None
    out.mkdir(parents=True, exist_ok=True)
    if device == "paper":
        dev = devices.read_device(project)
        base = {**dev, **_device_calibration("paper", project, recalibrate, echo)}
        if config == "best":
            best = {**dev, **_device_calibration("best", project, recalibrate, echo)}
    elif config == "best":
        state = best_state(project=project)
        if state != "current":
            raise ConfigurationError(f"{project.display(project.source('best.ssv'))} is {state}: "
                                     "run `deasense calibrate --config best` first")
        best = read_best(project=project)
    state = calibration_state(project)
    if device == "ideal" and (state != "current" or recalibrate):
        echo(f"calibration is {state if not recalibrate else 'requested'}: running the "
             "calibration experiment")
        fit, _ = calibrate(out, project, progress=not quiet, every=output_interval, csv=csv)
        echo("calibration: " + ", ".join(f"{k} = {v:.6g}" for k, v in fit.items()))
    pack_all(project)
    paper = {EXPERIMENTS[n].title: EXPERIMENTS[n].paper_errors for n in VALIDATION}
    n_jobs = default_jobs() if jobs is None else jobs
    bars = n_jobs == 1 and not quiet  # bars from parallel workers would interleave
    where, root = str(out.resolve()), str(project.root)
    todo = [(name, "validation", master, where, bars, csv, output_interval, None, root, base)
            for name in VALIDATION]
    if noise_free:
        todo += [(name, "noise-free", "cores", where, bars, False, None, None, root, base)
                 for name in VALIDATION]
    if best is not None:
        todo += [(name, "validation", master, where, bars, False, None, best, root, base)
                 for name in VALIDATION]
        if noise_free:
            todo += [(name, "noise-free", "cores", where, bars, False, None, best, root, base)
                     for name in VALIDATION]
    if n_jobs > 1 and not quiet:
        note(f"{len(todo)} independent runs on {min(n_jobs, len(todo))} worker processes "
             "(--jobs 1: one after the other, with a progress bar each)")
    done = imap(table_job, todo, n_jobs)
    echo(f"the {len(VALIDATION)} validation runs of Table IV ({', '.join(VALIDATION)}) on the "
         f"{master} master; results in {out}/")
    runs = []
    for name in VALIDATION:
        r = next(done)
        runs.append(r)
        echo(f"{name}: {r.simulated:.1f} s simulated in {r.wall:.1f} s ({r.simulated / r.wall:.2f}x "
             f"real time), stroke {r.errors.stroke * 1e3:.2f} mm; wrote "
             f"{', '.join(Path(f).name for f in r.files)} ({size_text(r.files)})")

    def table(rs):
        return format_table([(r.title, r.errors) for r in rs], paper, {r.title: r.late for r in rs})
    text = TABLE_TITLE + (" on the paper device (ssp/PaperDevice.ssv; the paper configuration "
                          "calibrated on that device's calibration run, ssp/PaperDeviceCalibration.ssv)"
                          if device == "paper" else "") + ":\n" + table(runs) + "\n"
    quiet_runs = None
    if noise_free:
        echo(f"noise-free pass: the same {len(VALIDATION)} runs with v_noise = i_noise = 0 on the "
             "in-process cores (bit-identical to the FMUs, about 4x faster); only their error "
             "figures are kept")
        quiet_runs = []
        for name in VALIDATION:
            r = next(done)
            quiet_runs.append(r)
            echo(f"{name} without noise: {r.simulated:.1f} s simulated in {r.wall:.1f} s")
        text += ("\nThe same runs without measurement noise (v_noise = i_noise = 0; "
                 "calibration, filters and delays unchanged):\n" + table(quiet_runs) + "\n")
    if best is not None:
        text += best_tables(done, runs, quiet_runs, table, device)
    text += "\n" + LATE_NOTE + ".\n"
    echo("\n" + text.rstrip("\n"))
    atomic_write(out / "table_iv.txt", text)
    files = [p for p in out.iterdir() if p.is_file()]
    interval = OUTPUT_INTERVAL if output_interval is None else output_interval
    echo(f"\n{out}/ holds {len(files)} files, {size_text(files)} (data: "
         + (f"one row every {interval * 1e3:g} ms" if interval else "every step")
         + f", NPZ{' and CSV' if csv else ''}; figures from the full record)")
    return text


__all__ = ["TABLE_DIR", "TableRun", "table_run", "table_job", "best_tables", "table_iv",
           "ConfigurationError", "NOISE_FREE"]
