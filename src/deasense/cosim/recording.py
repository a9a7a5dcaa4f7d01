"""What every master shares: parameters, experiment, recorded outputs, output interval, metadata.

The four masters (:mod:`~deasense.cosim.runner` through fmpy, :mod:`~deasense.cosim.system` on the cores,
:mod:`.stock` through fmpy's ``simulate_ssp``, :mod:`.libcosim_host`) read these
facts from here, so they agree on them by construction:

* :func:`merge_parameters`: the SSD's component-level bindings overlaid with
  ``component.variable`` overrides (an .ssv or a dict);
* :func:`experiment_of`: start, step and number of steps (a whole number of fixed steps);
* :func:`recorded_outputs`: the SSD's Real output connectors, then the extra ``record`` names;
* :func:`output_stride`: the output interval as a whole number of steps;
* :func:`result_meta`: the one layout of ``Result.meta``;
* :func:`check_record`: a record that would not fit in memory (or on the disk it streams
  to) refused before anything runs, naming the way out;
* :class:`Recorder`: one row every ``stride`` steps, kept in memory or streamed to a
  raw .f64, .npz or .csv file (memory flat whatever the length of the run; flushed at
  least once per second of wall time, so a killed run leaves its rows readable).
"""
from __future__ import annotations

import math
import os
import shutil
import time as _time

import numpy as np

from . import ssp as sspfile
from .results import Result, RowWriter

#: Rows buffered before a streamed chunk is written (x ~20 signals x 8 bytes: ~1.6 MB).
CHUNK_ROWS = 10000

#: [s] of wall time between two flushes of a stream at most (what a kill can lose).
FLUSH_SECONDS = 0.5

#: Fraction of the available memory a record kept in memory may take.
MEMORY_FRACTION = 0.8


def _number(value, what: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} {value!r} is not a number") from None
    if not math.isfinite(x):
        raise ValueError(f"{what} {value!r} is not a finite number of seconds")
    return x


def merge_parameters(structure, parameter_set=None, parameters=None):
    """Component-level bindings overlaid with ``component.variable`` overrides: {comp: {var: value}}."""
    merged = {name: dict(c.parameters) for name, c in structure.components.items()}
    overrides = {}
    if parameter_set is not None:
        source = (os.fspath(parameter_set) if isinstance(parameter_set, (str, os.PathLike))
                  else "parameter_set")
        items = (sspfile.read_ssv(parameter_set) if isinstance(parameter_set, (str, os.PathLike))
                 else dict(parameter_set))
        overrides.update({k: (v, source) for k, v in items.items()})
    if parameters:
        overrides.update({k: (v, "parameters") for k, v in parameters.items()})
    for full, (value, source) in overrides.items():
        comp, _, var = full.partition(".")
        if comp not in merged or not var:
            raise ValueError(f"{source}: parameter {full!r}: no component {comp!r} in the "
                             f"system (components: {', '.join(merged)})")
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{source}: parameter {full}: {value!r} is not a finite number")
        merged[comp][var] = value
    return merged


def experiment_of(structure, start_time=None, stop_time=None, step_size=None):
    """``(t0, h, n)``: start [s], fixed step [s] and number of steps of a run."""
    exp = structure.experiment
    if (stop_time if stop_time is not None else exp.stop_time) is None or \
            (step_size if step_size is not None else exp.step_size) is None:
        raise ValueError("stop time and step size are neither given nor in the SSD's DefaultExperiment")
    t0 = _number(exp.start_time if start_time is None else start_time, "start time")
    t1 = _number(exp.stop_time if stop_time is None else stop_time, "stop time")
    h = _number(exp.step_size if step_size is None else step_size, "step size")
    if not h > 0:
        raise ValueError(f"step size {h!r} must be a positive number of seconds")
    if not t1 > t0:
        raise ValueError(f"stop time {t1:g} s must be after the start time {t0:g} s")
    if (t1 - t0) / h > MAX_STEPS:
        raise ValueError(f"stop time {t1:g} s: {(t1 - t0) / h:.3g} steps of {h:g} s, more than "
                         f"the {MAX_STEPS:.3g} a run can count exactly")
    n = int(round((t1 - t0) / h))
    if n < 1 or abs(n * h - (t1 - t0)) > 1e-9 * max(1.0, abs(t1)):
        # fixed step only: the estimator cannot take a shorter last step
        raise ValueError(f"the run from {t0:g} s to {t1:g} s is not a whole number of "
                         f"{h:g} s communication steps")
    return t0, h, n


#: Steps a run may take: time t0 + k h stays exact in float64 far below 2**53.
MAX_STEPS = 2.0 ** 48


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux: MemAvailable), None if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _size(nbytes: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if nbytes < 1000 or unit == "PB":
            return f"{nbytes:.3g} {unit}"
        nbytes /= 1000.0
    return f"{nbytes:.3g} PB"


def check_record(n: int, stride: int, width: int, stream_to=None, h: float | None = None,
                 memory: int | None = None) -> None:
    """Refuse a record that would not fit: in memory (kept) or on the disk (streamed).

    ``n`` steps, one row every ``stride`` steps of ``width`` signals plus time, 8 bytes a
    value.  Kept in memory it may take :data:`MEMORY_FRACTION` of :func:`available_memory`
    (or ``memory`` bytes); the message names the alternatives (``stream_to`` /
    ``--stream``, ``output_interval`` / ``--output-interval``).  Streamed, it must fit on
    the free space of the target's file system (CSV counted at 25 bytes a value).
    """
    rows = n // stride + 1
    if stream_to is None:
        need = rows * width * 8.0
        have = available_memory() if memory is None else memory
        if have is not None and need > MEMORY_FRACTION * have:
            every = f"{stride * h:g} s" if h else f"{stride} steps"
            raise ValueError(f"the run's record ({rows:.4g} rows of {width} signals, one every "
                             f"{every}: {_size(need)}) would not fit in memory ({_size(have)} "
                             f"available): stream it to a file (stream_to=, --stream FILE) or "
                             f"record less often (output_interval=, --output-interval SECONDS)")
        return
    path = os.path.abspath(os.fspath(stream_to))
    need = rows * (width + 1) * (25.0 if path.endswith(".csv") else 8.0)
    folder = os.path.dirname(path)
    while folder and not os.path.isdir(folder):
        folder = os.path.dirname(folder)
    try:
        free = shutil.disk_usage(folder or ".").free
    except OSError:
        return
    if path.endswith(".npz"):
        need *= 1.5                 # the raw stream, then the archive made from it
    if need > free:
        raise ValueError(f"the streamed record ({rows:.4g} rows of {width} signals: "
                         f"{_size(need)}) would not fit on the disk of {path} ({_size(free)} "
                         f"free): record less often (output_interval=, --output-interval "
                         f"SECONDS) or a shorter run")


def recorded_outputs(structure, record=None, has_variable=None) -> list[tuple[str, str]]:
    """``[(component, variable)]``: every Real output connector of the SSD, then ``record``.

    ``has_variable(component, variable) -> bool`` checks the extra names (a master that can
    look into its FMUs passes one); an unknown one is a ValueError.
    """
    recorded = [(name, con.name) for name, comp in structure.components.items()
                for con in comp.connectors if con.kind == "output" and con.type == "Real"]
    for full in record or ():
        name, _, var = full.partition(".")
        if name not in structure.components or not var or \
                (has_variable is not None and not has_variable(name, var)):
            raise ValueError(f"cannot record {full!r}: no such FMU variable")
        if (name, var) not in recorded:
            recorded.append((name, var))
    return recorded


def output_stride(h: float, output_interval=None) -> int:
    """The output interval [s] as a whole number of steps of ``h`` (None: every step)."""
    if output_interval is None:
        return 1
    try:
        dt = float(output_interval)
    except (TypeError, ValueError):
        dt = math.nan
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"output interval {output_interval!r} must be a positive number of seconds")
    if dt / h > MAX_STEPS:
        raise ValueError(f"output interval {dt:g} s is longer than any run can be")
    m = int(round(dt / h))
    if m < 1 or abs(m * h - dt) > 1e-9 * dt:
        raise ValueError(f"output interval {dt:g} s is not a whole number of {h:g} s communication "
                         f"steps (use a multiple of the step, e.g. {max(m, 1) * h:g} s)")
    return m


def result_meta(master: str, system: str, t0: float, h: float, n: int, stride: int,
                parameters: dict, log=None, **extra) -> dict:
    """The one layout of ``Result.meta`` (every master, every file)."""
    meta = {"master": master, "system": system, "start_time": t0, "step_size": h, "steps": n,
            "output_interval": stride * h, "output_stride": stride,
            "parameters": {c: dict(p) for c, p in parameters.items()},
            "log": [list(m) for m in (log or ())]}
    meta.update(extra)
    return meta


class Recorder:
    """Rows of ``width`` signals at steps k = 0, stride, 2 stride, ... <= n, time t0 + k h.

    In memory (default) the rows go into one preallocated array.  With ``stream_to``
    (a path ending in .f64, .npz or .csv: :mod:`.results`) they go into a buffer of
    ``chunk_rows`` rows that is written to the file whenever it fills or
    :data:`FLUSH_SECONDS` of wall time have passed, so memory stays flat and a killed run
    loses at most that last second; :meth:`close` writes the rest and the metadata
    (``complete``: whether the stop time was reached, ``time_reached``).

    A master calls :meth:`row` for each recorded point (the returned array is the row to
    fill in place) and :meth:`result` / :meth:`close` at the end.  ``meta``: the run's
    metadata as known at the start, written into a raw stream's header at once (what a
    kill leaves).
    """

    def __init__(self, names, t0: float, h: float, n: int, stride: int = 1, stream_to=None,
                 chunk_rows: int = CHUNK_ROWS, meta: dict | None = None):
        self.names = list(names)
        self.t0, self.h, self.n, self.stride = t0, h, n, stride
        self.width = len(self.names)
        self.count = 0                   # rows recorded so far
        self.total = n // stride + 1
        self.path = None if stream_to is None else os.fspath(stream_to)
        check_record(n, stride, self.width, stream_to, h)
        if self.path is None:
            # column-major: the result's signals are contiguous views of this one buffer,
            # no copy at the end (a copy doubled the peak memory of long runs)
            self._buf = np.empty((self.total, self.width), order="F")
            self._writer = None
        else:
            self._buf = np.empty((min(chunk_rows, self.total), self.width))
            self._writer = RowWriter(self.path, ["time"] + self.names,
                                     self._stamp(meta or {}) if meta is not None else None)
        self._fill = 0                   # rows in the buffer (streaming)
        self._due = _time.monotonic() + FLUSH_SECONDS

    def row(self) -> np.ndarray:
        """The next row to fill (its time is t0 + count * stride * h)."""
        if self.path is None:
            r = self._buf[self.count]
        else:
            if self._fill == self._buf.shape[0] or _time.monotonic() >= self._due:
                self._flush()
            r = self._buf[self._fill]
            self._fill += 1
        self.count += 1
        return r

    def _times(self, first: int, rows: int) -> np.ndarray:
        return self.t0 + self.h * (self.stride * np.arange(first, first + rows))  # t0 + k h exactly

    def _flush(self) -> None:
        if self._fill:
            first = self.count - self._fill
            self._writer.write(np.column_stack([self._times(first, self._fill),
                                                self._buf[:self._fill]]))
            self._fill = 0
        self._writer.flush()
        self._due = _time.monotonic() + FLUSH_SECONDS

    @property
    def complete(self) -> bool:
        """True once the row at the stop time is recorded."""
        return self.count >= self.total

    @property
    def time_reached(self):
        """[s] time of the last recorded row (None before the first)."""
        return float(self._times(self.count - 1, 1)[0]) if self.count else None

    def _stamp(self, meta: dict) -> dict:
        return dict(meta, complete=self.complete, time_reached=self.time_reached)

    def result(self, meta: dict) -> Result:
        """The rows so far (in memory), or, streaming, an empty Result pointing at the file."""
        if self.path is None:
            data = self._buf[:self.count]
            return Result(self._times(0, self.count),
                          {nm: data[:, j] for j, nm in enumerate(self.names)}, self._stamp(meta))
        if self._writer is not None:
            self._flush()
        meta = dict(self._stamp(meta), stream={"path": self.path, "rows": self.count})
        return Result(np.empty(0), {nm: np.empty(0) for nm in self.names}, meta)

    def close(self, meta: dict) -> None:
        """Streaming: write the last rows and the metadata, close the file (idempotent)."""
        if self._writer is not None:
            self._flush()
            self._writer.close(dict(self._stamp(meta), stream={"path": self.path,
                                                               "rows": self.count}),
                               self.complete)
            self._writer = None

    def abort(self) -> None:
        """Streaming: close the file without metadata (a failed setup)."""
        if self._writer is not None:
            self._writer.close(None)
            self._writer = None
