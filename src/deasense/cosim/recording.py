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
* :class:`Recorder`: one row every ``stride`` steps, kept in memory or streamed to a
  .npz/.csv file in chunks (memory flat whatever the length of the run).
"""
from __future__ import annotations

import math
import os

import numpy as np

from . import ssp as sspfile
from .results import Result, RowWriter

#: Rows buffered before a streamed chunk is written (x ~20 signals x 8 bytes: ~1.6 MB).
CHUNK_ROWS = 10000


def merge_parameters(structure, parameter_set=None, parameters=None):
    """Component-level bindings overlaid with ``component.variable`` overrides: {comp: {var: value}}."""
    merged = {name: dict(c.parameters) for name, c in structure.components.items()}
    overrides = {}
    if parameter_set is not None:
        overrides.update(sspfile.read_ssv(parameter_set) if isinstance(parameter_set, (str, os.PathLike))
                         else dict(parameter_set))
    if parameters:
        overrides.update(parameters)
    for full, value in overrides.items():
        comp, _, var = full.partition(".")
        if comp not in merged or not var:
            raise ValueError(f"parameter {full!r}: no component {comp!r} in the system "
                             f"(components: {', '.join(merged)})")
        merged[comp][var] = value
    return merged


def experiment_of(structure, start_time=None, stop_time=None, step_size=None):
    """``(t0, h, n)``: start [s], fixed step [s] and number of steps of a run."""
    exp = structure.experiment
    t0 = exp.start_time if start_time is None else float(start_time)
    t1 = exp.stop_time if stop_time is None else float(stop_time)
    h = exp.step_size if step_size is None else float(step_size)
    if t1 is None or h is None:
        raise ValueError("stop time and step size are neither given nor in the SSD's DefaultExperiment")
    if not (h > 0 and t1 > t0):
        raise ValueError(f"invalid experiment: start {t0}, stop {t1}, step {h}")
    n = int(round((t1 - t0) / h))
    if n < 1 or abs(n * h - (t1 - t0)) > 1e-9 * max(1.0, abs(t1)):
        # fixed step only: the estimator cannot take a shorter last step
        raise ValueError(f"the run from {t0:g} s to {t1:g} s is not a whole number of "
                         f"{h:g} s communication steps")
    return t0, h, n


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
    dt = float(output_interval)
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"output interval {output_interval!r} must be a positive number of seconds")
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
    (a path ending in .npz or .csv) they go into a buffer of ``chunk_rows`` rows that
    is written to the file whenever it fills, so memory stays flat; :meth:`close`
    writes the rest and the metadata.

    A master calls :meth:`row` for each recorded point (the returned array is the row to
    fill in place) and :meth:`result` / :meth:`close` at the end.
    """

    def __init__(self, names, t0: float, h: float, n: int, stride: int = 1, stream_to=None,
                 chunk_rows: int = CHUNK_ROWS):
        self.names = list(names)
        self.t0, self.h, self.n, self.stride = t0, h, n, stride
        self.width = len(self.names)
        self.count = 0                   # rows recorded so far
        self.total = n // stride + 1
        self.path = None if stream_to is None else os.fspath(stream_to)
        if self.path is None:
            # column-major: the result's signals are contiguous views of this one buffer,
            # no copy at the end (a copy doubled the peak memory of long runs)
            self._buf = np.empty((self.total, self.width), order="F")
            self._writer = None
        else:
            self._buf = np.empty((min(chunk_rows, self.total), self.width))
            self._writer = RowWriter(self.path, ["time"] + self.names)
        self._fill = 0                   # rows in the buffer (streaming)

    def row(self) -> np.ndarray:
        """The next row to fill (its time is t0 + count * stride * h)."""
        if self.path is None:
            r = self._buf[self.count]
        else:
            if self._fill == self._buf.shape[0]:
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

    def result(self, meta: dict) -> Result:
        """The rows so far (in memory), or, streaming, an empty Result pointing at the file."""
        if self.path is None:
            data = self._buf[:self.count]
            return Result(self._times(0, self.count),
                          {nm: data[:, j] for j, nm in enumerate(self.names)}, meta)
        if self._writer is not None:
            self._flush()
        meta = dict(meta, stream={"path": self.path, "rows": self.count})
        return Result(np.empty(0), {nm: np.empty(0) for nm in self.names}, meta)

    def close(self, meta: dict) -> None:
        """Streaming: write the last rows and the metadata, close the file (idempotent)."""
        if self._writer is not None:
            self._flush()
            self._writer.close(dict(meta, stream={"path": self.path, "rows": self.count}))
            self._writer = None

    def abort(self) -> None:
        """Streaming: close the file without metadata (a failed setup)."""
        if self._writer is not None:
            self._writer.close(None)
            self._writer = None
