"""The project's co-simulation master for the .ssp files, on top of fmpy's FMU2Slave.

What it does, and how it differs from ``fmpy.ssp.simulation.simulate_ssp``:

* **Jacobi, fixed step** like the stock master: at every communication point
  ``t_k = t0 + k h`` each FMU gets the inputs copied from the outputs the others
  produced at ``t_k`` and steps to ``t_{k+1}``; every connection therefore carries one
  step of delay.  Time points are computed as ``t0 + k h`` (the stock master
  accumulates ``t += h``; the difference is round-off).
* **Start values**: connectors start at the producing FMU's output after
  initialization (the stock master starts every connector at 0.0).
* **Parameters**: applies the SSD's component-level ParameterBindings (inline or
  ``source`` .ssv), then an optional override parameter set with names
  ``component.variable`` (.ssv file or dict).  The stock master applies only its
  ``parameter_set=`` argument.
* **Experiment**: start, stop and step from the SSD's DefaultExperiment (step size
  from the ``osp:FixedStepAlgorithm baseStepSize`` annotation); explicit arguments
  override.  The stock master defaults to stop = 1 s and h = stop/100.
* **Recording**: row 0 is the state after initialization at ``t0``, row k the
  outputs at ``t_k``; it stops exactly at the stop time.  The stock master labels
  the outputs at ``t + h`` with ``t`` and steps once past the stop time.
* **Speed**: one fmi2SetReal, fmi2DoStep and fmi2GetReal per FMU and step, through
  the raw ctypes functions with preallocated buffers.
* **Errors**: an FMU that refuses a step stops the run with :class:`RunError`
  carrying the FMU's log messages and the partial result.
* **Output interval**: ``output_interval=dt`` records one row every ``dt`` (a whole
  number of steps; the FMUs still step every ``h``); ``stream_to=path`` (.f64, .npz
  or .csv) writes the rows to that file in chunks, so memory stays flat whatever the
  length of the run, and a kill leaves them readable (:mod:`.recording`).
* **Interrupts**: from construction to :meth:`CoSimulation.close`, SIGINT (Ctrl-C) and
  SIGTERM only set a flag (:mod:`.interrupt`), looked at once per step: the run stops at
  the next communication point, the FMUs are terminated and freed, the temporary folder
  removed, a stream closed (marked ``complete = false``), and
  :class:`~deasense.cosim.interrupt.Interrupted` is raised (never a model failure).
* **Untrusted archives**: the SSD is validated against the SSP schema, sources must
  stay inside the archive, sizes are limited, and every temporary file is named by
  a counter (``component0.fmu``, ``component0/``) inside one temporary folder that
  is removed when the run ends, whatever happens (:mod:`.ssp`).
"""
from __future__ import annotations

import contextlib
import math
import os
import shutil
import sys
import tempfile
import time as _time
import zipfile
from ctypes import byref, c_double, c_uint

import numpy as np

from . import ssp as sspfile
from .interrupt import FLAG, Interrupted, watch
from .recording import (Recorder, check_record, experiment_of, merge_parameters,  # noqa: F401
                        output_stride, recorded_outputs, result_meta)
from .progress import ProgressBar
from .results import Result

MASTER = "deasense runner (Jacobi, fmpy FMU2Slave)"


class RunError(RuntimeError):
    """A co-simulation stopped early; ``partial`` holds the rows up to the failure."""

    def __init__(self, message, partial=None, messages=()):
        super().__init__(message)
        self.partial = partial
        self.messages = list(messages)


def _looks_like_xml(path) -> bool:
    with open(path, "rb") as f:
        return f.read(64).lstrip().startswith(b"<")


class _Slave:
    """One FMU instance with preallocated buffers for the batched calls."""

    def __init__(self, name, fmu_path, unzipdir, log):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy import calloc, free
        from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE

        self.name = name
        self.unzipdir = sspfile.safe_extract(fmu_path, unzipdir, where=f"FMU of component {name}")
        md_path = os.path.join(self.unzipdir, "modelDescription.xml")
        if not os.path.isfile(md_path):
            raise sspfile.ArchiveError(f"FMU of component {name}: no modelDescription.xml")
        try:
            self.md = read_model_description(md_path)
        except Exception as exc:
            raise sspfile.ArchiveError(f"FMU of component {name}: invalid modelDescription.xml: "
                                       f"{' '.join(str(exc).split())}") from None
        if self.md.coSimulation is None:
            raise sspfile.ArchiveError(f"FMU of component {name}: not a co-simulation FMU")
        self.variables = {v.name: v for v in self.md.modelVariables}

        def _logger(env, instance, status, category, message):
            label = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"][status]
            log.append((name, label, message.decode("utf-8", "replace")))

        self._cb = fmi2CallbackFunctions()
        self._cb.logger = fmi2CallbackLoggerTYPE(_logger)
        self._cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(callbacks=self._cb, loggingOn=True)
        self.inputs = []   # variable names, in buffer order
        self.outputs = []

    def set_value(self, var, value):
        v = self.variables.get(var)
        if v is None:
            raise ValueError(f"{self.name} has no variable {var!r}")
        if v.type in ("Real", "Integer", "Enumeration"):
            try:
                x = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"{self.name}.{var}: {value!r} is not a number") from None
            if not math.isfinite(x):
                raise ValueError(f"{self.name}.{var}: {value!r} is not a finite number")
        if v.type == "Real":
            self.fmu.setReal([v.valueReference], [x])
        elif v.type in ("Integer", "Enumeration"):
            if x != int(x):
                raise ValueError(f"{self.name}.{var} is an Integer; got {value!r}")
            self.fmu.setInteger([v.valueReference], [int(x)])
        elif v.type == "Boolean":
            self.fmu.setBoolean([v.valueReference], [bool(value)])
        else:
            self.fmu.setString([v.valueReference], [str(value)])

    def prepare(self):
        f = self.fmu._functions
        self.c = self.fmu.component
        self._set = f["fmi2SetReal"]
        self._get = f["fmi2GetReal"]
        self._step = f["fmi2DoStep"]
        ni, no = len(self.inputs), len(self.outputs)
        self.in_vr = (c_uint * max(ni, 1))(*[self.variables[n].valueReference for n in self.inputs])
        self.out_vr = (c_uint * max(no, 1))(*[self.variables[n].valueReference for n in self.outputs])
        self.in_buf = (c_double * max(ni, 1))()
        self.out_buf = (c_double * max(no, 1))()
        self.n_in, self.n_out = ni, no
        self.in_view = np.frombuffer(self.in_buf, dtype=np.float64)[:ni]
        self.out_view = np.frombuffer(self.out_buf, dtype=np.float64)[:no]

    def read_outputs(self):
        if self.n_out:
            status = self._get(self.c, self.out_vr, self.n_out, self.out_buf)
            if status > 1:
                raise RunError(f"{self.name}: fmi2GetReal returned status {status}")

    def close(self):
        try:
            self.fmu.terminate()
        finally:
            self.fmu.freeInstance()


class CoSimulation:
    """One system of FMUs, stepped by the fixed-step Jacobi master of this module.

    Usable step by step (several systems can be interleaved in one process, a
    controller can act between steps)::

        with CoSimulation("ssp/Sweep0to2Hz.ssp", stop_time=1.0) as sim:
            while not sim.done:
                sim.advance(100)
            result = sim.result()

    Parameters
    ----------
    ssp_path : str or os.PathLike
        the .ssp archive (SSD + FMUs); read under the archive rules of
        :mod:`deasense.cosim.ssp` (schema, sources inside the archive, size limits).
    start_time, stop_time : float, optional
        [s] override the SSD's DefaultExperiment.
    step_size : float, optional
        [s] communication step h; default the SSD's ``osp:FixedStepAlgorithm`` step (50 us).
    parameter_set : str or dict, optional
        an .ssv path or ``{"component.variable": value}`` applied on top of the SSD's
        component-level bindings.
    parameters : dict, optional
        more overrides of the same form, applied last.
    record : iterable of str, optional
        extra ``"component.variable"`` outputs to record beside the SSD's output connectors.
    progress : bool, default False
        a progress bar on stderr.
    initial_connectors : {"outputs", "zero"}, default "outputs"
        connectors start at the producing FMU's output after initialization, or at 0.0 as
        fmpy's stock master does.
    output_interval : float, optional
        [s] record one row every that interval (a whole number of steps); default every step.
        The simulation itself still runs every step.
    stream_to : str or os.PathLike, optional
        a .f64 (raw stream + .f64.json header), .npz or .csv file the rows are written to
        in chunks instead of being kept, so memory stays flat whatever the length
        (``result()`` then holds no rows; read the file with :meth:`Result.load`).  Flushed
        at least every :data:`~deasense.cosim.recording.FLUSH_SECONDS` of wall time: a
        killed run leaves its rows readable, marked ``complete = false``.

    Attributes
    ----------
    t0, h : float
        [s] start time and communication step.
    n : int
        number of steps to the stop time.
    k : int
        steps taken so far; ``time`` = t0 + k h [s].
    done : bool
        True once the stop time is reached.

    Raises
    ------
    RunError
        an FMU refused a step; carries the FMUs' log messages and the partial result.
    ValueError
        a stop time, step or output interval that is not a finite positive number, or a
        record that would not fit in memory (stream it or record less often), before
        anything is unpacked.
    deasense.cosim.interrupt.Interrupted
        SIGINT or SIGTERM received (between construction and :meth:`close`, signals only
        set a flag that :meth:`advance` looks at every step); the FMUs are freed by
        :meth:`close` (the ``with`` block), ``partial`` holds the rows kept in memory.
    """

    def __init__(self, ssp_path, *, start_time=None, stop_time=None, step_size=None,
                 parameter_set=None, parameters=None, record=None, progress=False,
                 initial_connectors="outputs", output_interval=None, stream_to=None):
        self.path = os.fspath(ssp_path)
        if self.path.endswith(".ssd") or (os.path.isfile(self.path) and
                                          not zipfile.is_zipfile(self.path) and
                                          _looks_like_xml(self.path)):
            raise ValueError(f"{self.path} is not an .ssp archive (build one with `deasense build`; "
                             "a bare .ssd has no FMUs to run)")
        self.structure = structure = sspfile.read_ssp(self.path)
        self.t0, self.h, self.n = experiment_of(structure, start_time, stop_time, step_size)
        self.stride = output_stride(self.h, output_interval)
        self.values = merge_parameters(structure, parameter_set, parameters)
        # the record's width is known from the SSD: refuse what cannot fit before unpacking
        check_record(self.n, self.stride, len(recorded_outputs(structure, record)), stream_to,
                     self.h)
        self.log = []
        self.k = 0
        self._next = self.stride         # next step to record
        self._rec = None
        self._stream = None if stream_to is None else os.fspath(stream_to)
        self.slaves = {}
        self._bar = None
        self._signals = contextlib.ExitStack()
        self._signals.enter_context(watch())
        self._workdir = tempfile.mkdtemp(prefix="deasense_run_")
        try:
            self._setup(record, initial_connectors, stream_to)
        except BaseException:
            if self._rec is not None:
                self._rec.abort()
            signum = FLAG[0]
            self.close()
            if signum:     # a step of the setup refused because of the signal: say so
                raise Interrupted(signum, None, self.t0 + self.n * self.h,
                                  what="while setting up the FMUs") from None
            raise
        if FLAG[0]:
            signum = FLAG[0]
            self._rec.abort()
            self.close()
            raise Interrupted(signum, None, self.t0 + self.n * self.h,
                              what="while setting up the FMUs")
        self._bar = ProgressBar(self.n, os.path.basename(self.path)) if progress else None

    def _setup(self, record, initial_connectors, stream_to):
        from fmpy.fmi1 import FMICallException
        structure, slaves, log = self.structure, self.slaves, self.log
        with sspfile.open_zip(self.path) as z:
            # temporary names by a counter, never after the SSD's contents
            for k, (name, comp) in enumerate(structure.components.items()):
                fmu_path = os.path.join(self._workdir, f"component{k}.fmu")
                with open(fmu_path, "wb") as f:
                    f.write(sspfile.read_member(z, comp.source, self.path))
                slaves[name] = _Slave(name, fmu_path, os.path.join(self._workdir, f"component{k}"),
                                      log)
        for a, ac, b, bc in structure.connections:
            for comp, var in ((a, ac), (b, bc)):
                if comp not in slaves or var not in slaves[comp].variables:
                    raise sspfile.ArchiveError(f"{self.path}: connection to {comp}.{var}: no such "
                                               f"FMU variable")
            if ac not in slaves[a].outputs:
                slaves[a].outputs.append(ac)
            if bc not in slaves[b].inputs:
                slaves[b].inputs.append(bc)
        recorded = recorded_outputs(structure, record,
                                    lambda name, var: var in slaves[name].variables)
        for name, var in recorded:
            if var not in slaves[name].outputs:
                slaves[name].outputs.append(var)
        for s in slaves.values():
            s.prepare()
        for name, s in slaves.items():
            s.fmu.setupExperiment(startTime=self.t0)
            for var, value in self.values[name].items():
                s.set_value(var, value)
            s.fmu.enterInitializationMode()
            try:
                s.fmu.exitInitializationMode()
            except FMICallException:  # invalid parameters: the log says which
                log.append((name, "ERROR", f"{name}: fmi2ExitInitializationMode failed"))
        for s in slaves.values():
            s.read_outputs()
        errors = [m for m in log if m[1] in ("ERROR", "FATAL")]
        if errors:
            raise RunError("initialization failed: " + "; ".join(m[2] for m in errors), messages=log)
        self._links = []
        for a, ac, b, bc in structure.connections:
            sa, sb = slaves[a], slaves[b]
            self._links.append((sb.in_buf, sb.inputs.index(bc), sa.out_buf, sa.outputs.index(ac)))
        for dst, di, src, si in self._links:
            dst[di] = src[si] if initial_connectors == "outputs" else 0.0
        order = list(slaves.values())
        self._offsets, width = {}, 0
        for s in order:
            self._offsets[s.name] = width
            width += s.n_out
        # the recorder's columns are the recorded outputs; the slices copy each FMU's
        # output buffer into a full-width scratch row, then the columns are picked
        self._cols = np.array([self._offsets[name] + slaves[name].outputs.index(var)
                               for name, var in recorded], dtype=np.intp)
        self._names = [f"{name}.{var}" for name, var in recorded]
        self._scratch = np.empty(width)
        self._direct = len(self._cols) == width and bool(np.all(self._cols == np.arange(width)))
        self._slices = [(s.out_view, self._offsets[s.name], self._offsets[s.name] + s.n_out)
                        for s in order]
        self._rec = Recorder(self._names, self.t0, self.h, self.n, self.stride, stream_to,
                             meta=self._meta())
        self._record()
        self._calls = [(s.name, s.c, s._set, s._step, s._get, s.in_vr, s.in_buf, s.n_in,
                        s.out_vr, s.out_buf, s.n_out) for s in order]

    @property
    def done(self) -> bool:
        return self.k >= self.n

    @property
    def time(self) -> float:
        return self.t0 + self.k * self.h

    def outputs(self, name: str) -> dict:
        """Current values of the recorded/connected outputs of component ``name``."""
        s = self.slaves[name]
        return dict(zip(s.outputs, s.out_view.tolist()))

    def advance(self, steps: int | None = None) -> None:
        """Advance by ``steps`` communication steps (default: to the stop time)."""
        end = self.n if steps is None else min(self.n, self.k + steps)
        t0, h, calls, links = self.t0, self.h, self._calls, self._links
        record, stride, nxt = self._record, self.stride, self._next
        bar = self._bar
        every = bar.every if bar else self.n + 1
        k = self.k
        flag = FLAG
        try:
            while k < end:
                if flag[0]:
                    break
                t = t0 + k * h
                for name, c, fset, fstep, fget, ivr, ibuf, ni, ovr, obuf, no in calls:
                    if ni and fset(c, ivr, ni, ibuf) > 1:
                        raise RunError(f"{name}: fmi2SetReal failed at t = {t:.9g} s")
                    st = fstep(c, t, h, 1)
                    if st > 1:
                        raise RunError(f"{name}: fmi2DoStep refused the step at t = {t:.9g} s "
                                       f"(status {st})")
                    if no and fget(c, ovr, no, obuf) > 1:
                        raise RunError(f"{name}: fmi2GetReal failed at t = {t:.9g} s")
                for dst, di, src, si in links:
                    dst[di] = src[si]
                k += 1
                if k == nxt:
                    record()
                    nxt += stride
                if bar and k % every == 0:
                    bar.update(k)
        except RunError as exc:
            self.k = k
            self._next = nxt
            details = "; ".join(m[2] for m in self.log
                                if m[1] in ("ERROR", "FATAL", "DISCARD"))
            raise RunError(f"{exc}" + (f" -- {details}" if details else ""),
                           self.result(), self.log) from None
        self.k = k
        self._next = nxt
        if flag[0] and k < end:
            if bar:
                bar.abandon()
                self._bar = None
            raise Interrupted(flag[0], self.time, self.t0 + self.n * self.h,
                              kept=[self._stream] if self._stream else (),
                              partial=None if self._stream else self.result())
        if bar and self.done:
            bar.close()
            self._bar = None

    def _record(self) -> None:
        if self._direct:         # the recorded columns are the output buffers in order
            row = self._rec.row()
            for view, a, b in self._slices:
                row[a:b] = view
            return
        row = self._scratch
        for view, a, b in self._slices:
            row[a:b] = view
        np.take(row, self._cols, out=self._rec.row())

    def _meta(self) -> dict:
        return result_meta(MASTER, self.structure.name, self.t0, self.h, self.n, self.stride,
                           self.values, self.log)

    def result(self) -> Result:
        """The rows recorded so far (row 0: after initialization)."""
        return self._rec.result(self._meta())

    def close(self) -> None:
        """Close the stream (its meta says whether the stop time was reached), terminate and
        free the FMUs, remove the temporary folder, give SIGINT / SIGTERM back; idempotent."""
        try:
            if self._rec is not None:
                self._rec.close(self._meta())
        finally:
            for s in self.slaves.values():
                try:
                    s.close()
                except Exception:
                    pass
            self.slaves = {}
            shutil.rmtree(self._workdir, ignore_errors=True)
            self._signals.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def run_ssp(ssp_path, **kwargs) -> Result:
    """Run an .ssp to its stop time with :class:`CoSimulation`.

    Parameters
    ----------
    ssp_path : str or os.PathLike
        the .ssp archive.
    **kwargs
        the keyword arguments of :class:`CoSimulation` (``stop_time``, ``parameters``,
        ``output_interval``, ``stream_to``, ...).

    Returns
    -------
    Result
        every recorded output, row 0 after initialization, the last row at the stop time.
    """
    with CoSimulation(ssp_path, **kwargs) as sim:
        sim.advance()
        return sim.result()
