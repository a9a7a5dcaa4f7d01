"""Where the commands write, and how much.

::

    results/                       (--out)
      table/                       the main job (`deasense table`, `make run`): one .npz and .png
                                   per run, calibration_check.png, table_iv.txt, and when it
                                   calibrates calibration_fit.png, Calibration_uncalibrated.npz
      calibration/                 `deasense calibrate`
      runs/<run name>/             one folder per `deasense run`, named after the run and what
                                   differs from its defaults (Sweep0to2Hz+stop5+estimator.mu=0.8)

Data files are NPZ (compressed); CSV only on request.  Both hold every k-th communication
point (the output interval, default :data:`OUTPUT_INTERVAL`): the full 50 us record of a
20 s run is 34 MB as NPZ and 120 MB as CSV.  The error figures and plots are computed from
the full record before it is thinned.
"""
from __future__ import annotations

import hashlib
import math
import re
from pathlib import Path

import numpy as np

#: Default output interval of the saved files [s]: 5 steps of 50 us, i.e. 4 samples per 1 kHz
#: sensing period, so that the injection stays visible in v_meas/i_meas (1 ms would alias it
#: to a constant); 6.9 MB of NPZ per 20 s run.
OUTPUT_INTERVAL = 250e-6

TABLE_DIR = "table"
CALIBRATION_DIR = "calibration"
RUNS_DIR = "runs"
_MAX_NAME = 100


def decimation(interval, step_size) -> int:
    """Rows to advance per saved row: ``interval`` in steps (0 or None: every step)."""
    if not interval:
        return 1
    if not math.isfinite(interval) or interval < 0:
        raise ValueError(f"the output interval {interval!r} s is not a finite, non-negative number")
    k = int(round(interval / step_size))
    if k < 1 or abs(k * step_size - interval) > 1e-6 * interval:
        raise ValueError(f"the output interval {interval:g} s is not a whole number of "
                         f"{step_size:g} s communication steps")
    return k


def default_decimation(step_size) -> int:
    """Rows to advance per saved row by default: :data:`OUTPUT_INTERVAL` in steps where it is a
    whole number of them, else every step (a system at a 1 ms step keeps all its rows)."""
    k = int(round(OUTPUT_INTERVAL / step_size))
    if k >= 1 and abs(k * step_size - OUTPUT_INTERVAL) <= 1e-6 * OUTPUT_INTERVAL:
        return k
    return 1


def thinned(result, every: int):
    """The rows of a Result at every ``every``-th communication point (t0, t0 + every h, ...;
    the stock master's rows start at t0 + h, so its first kept row is t0 + every h), with the
    output interval in ``meta`` (the keys of the masters' own output interval)."""
    from ..cosim.results import Result
    h = result.meta.get("step_size")
    base = int(result.meta.get("output_stride", 1))
    meta = dict(result.meta, output_stride=base * every,
                output_interval=(base * every * h if h else None))
    if every <= 1:
        return Result(result.time, result.signals, meta)
    if h:
        k = np.rint((np.asarray(result.time) - result.meta.get("start_time", result.time[0]))
                    / (base * h)).astype(np.int64)
        keep = np.flatnonzero(k % every == 0)
    else:
        keep = np.arange(0, len(result.time), every)
    return Result(result.time[keep], {n: v[keep] for n, v in result.signals.items()}, meta)


def save_result(result, folder: Path, stem: str, csv=False, every=1) -> list[Path]:
    """``folder/stem.npz`` (and ``.csv`` when asked) with every ``every``-th row."""
    folder.mkdir(parents=True, exist_ok=True)
    r = thinned(result, every)
    files = [folder / f"{stem}.npz"]
    r.save_npz(files[0])
    if csv:
        files.append(folder / f"{stem}.csv")
        r.save_csv(files[-1])
    return files


def _value_text(v) -> str:
    # 15 significant digits: distinct for any two values a user types, and 5.0 reads "5"
    return format(v, ".15g") if isinstance(v, float) else str(v)


def safe_name(name: str) -> str:
    """A folder name from any text: no separators, never hidden or '..'."""
    name = re.sub(r"[^A-Za-z0-9._=+-]", "_", name).lstrip(".")
    return name or "run"


def run_name(ssp, *, stop_time=None, step_size=None, master="runner", parameter_set=None,
             overrides=None) -> str:
    """The folder name of a `deasense run`: the run's name and whatever differs from its defaults,
    so that different runs never share a folder and the same run always gets the same one."""
    parts = [Path(ssp).stem]
    if stop_time is not None:
        parts.append(f"stop{_value_text(float(stop_time))}")
    if step_size is not None:
        parts.append(f"step{_value_text(float(step_size))}")
    if master != "runner":
        parts.append(master)
    if parameter_set:
        sets = [parameter_set] if isinstance(parameter_set, (str, Path)) else list(parameter_set)
        parts.extend(f"pset-{Path(p).stem}" for p in sets)
    for k, v in (overrides or {}).items():
        parts.append(f"{k}={_value_text(v)}")
    name = safe_name("+".join(parts))
    if len(name) > _MAX_NAME:
        name = name[:_MAX_NAME - 9] + "+" + hashlib.sha1(name.encode()).hexdigest()[:8]
    return name


#: What a run writes into its folder (and removes there before writing again).
RUN_FILES = ("*.npz", "*.csv", "*.png", "summary.txt")


def fresh_folder(folder: Path) -> bool:
    """Remove a previous run's files from ``folder`` (so none of them outlives its run);
    True if there were any.  Only the kinds of files a run writes are touched."""
    old = [p for pattern in RUN_FILES for p in folder.glob(pattern) if p.is_file()]
    for p in old:
        p.unlink()
    folder.mkdir(parents=True, exist_ok=True)
    return bool(old)


def size_text(paths) -> str:
    """A byte count as text (kB/MB)."""
    n = sum(Path(p).stat().st_size for p in paths if Path(p).exists())
    return f"{n / 1e6:.1f} MB" if n >= 1e5 else f"{n / 1e3:.0f} kB"


def folder_size(folder: Path) -> int:
    """Bytes of all files under a folder."""
    return sum(p.stat().st_size for p in Path(folder).rglob("*") if p.is_file())

