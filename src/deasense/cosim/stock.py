"""fmpy's own SSP master, called exactly as the README documents, with its output aligned.

The stock call that reproduces a run of this project::

    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssv
    rows = simulate_ssp("ssp/Sweep0to2Hz.ssp", stop_time=8.0, step_size=5e-5,
                        parameter_set=read_ssv("ssp/Sweep0to2Hz.ssv"))

It is needed because ``simulate_ssp`` ignores the SSD's ParameterBindings and
DefaultExperiment: ``ssp/<name>.ssv`` (written by ``deasense build``) holds the same
values with ``component.variable`` names.  Its rows differ from the project runner's
only in bookkeeping: row k is labelled with the step's start time ``t_k`` but holds
the outputs at ``t_k + h``; it steps once past the stop time (accumulated time
``t += h``); and connectors start at 0.0, so the first step differs whenever an
FMU's initial output is not 0 (ours are 0 for the paper's runs: the amplifier starts
from 0 V and the plant from rest, uncharged).

The archive is checked under the project's rules (:mod:`.ssp`) before fmpy sees it,
and fmpy's temporary folders (it unpacks the SSP and each FMU with
``tempfile.mkdtemp``; on an error it leaves them behind) are created inside one
folder of this run, removed at the end whatever happens.  ``output_interval``
thins the rows afterwards: ``simulate_ssp`` itself keeps every step (a list of
tuples, ~1 kB per step here), so a long stock run needs the memory of a full-rate
one, and there is no streaming; use the runner for long runs.
"""
from __future__ import annotations

import contextlib
import shutil
import tempfile

import numpy as np

from .recording import experiment_of, merge_parameters, output_stride, result_meta
from .results import Result
from .ssp import read_ssp

MASTER = "fmpy.ssp.simulation.simulate_ssp"


@contextlib.contextmanager
def private_tempdir(prefix="deasense_stock_"):
    """Make ``tempfile`` create everything inside a fresh folder, removed on exit.

    ``tempfile.tempdir`` is process-wide: do not run two stock runs in threads at once.
    """
    folder = tempfile.mkdtemp(prefix=prefix)
    saved = tempfile.tempdir
    tempfile.tempdir = folder
    try:
        yield folder
    finally:
        tempfile.tempdir = saved
        shutil.rmtree(folder, ignore_errors=True)


def stock_rows(ssp_path, stop_time, step_size, ssv_path, parameters=None, progress=None):
    """``parameters``: ``{"component.variable": value}`` replacing or adding to the .ssv's
    values; ``progress``: an optional callable ``progress(k, n)`` (every n/200 steps)."""
    from fmpy.ssp import simulation
    from fmpy.ssp.ssd import Parameter, read_ssv
    read_ssp(ssp_path)                       # the archive rules, before fmpy opens it
    pset = read_ssv(str(ssv_path))
    if parameters:
        pset.parameters = [p for p in pset.parameters if p.name not in parameters]
        pset.parameters += [Parameter(name=k, value=v) for k, v in parameters.items()]
    if progress is None:
        with private_tempdir():
            return simulation.simulate_ssp(str(ssp_path), stop_time=stop_time, step_size=step_size,
                                           parameter_set=pset)
    # simulate_ssp has no callback: count its do_step calls (one per component and step)
    n, per_step = int(round(stop_time / step_size)), len(read_ssp(ssp_path).components)
    every, calls, do_step = max(n // 200, 1) * per_step, [0], simulation.do_step

    def counted(component, time, h):
        do_step(component, time, h)
        calls[0] += 1
        if calls[0] % every == 0 and calls[0] // per_step < n:   # n itself once, at the end
            progress(calls[0] // per_step, n)

    simulation.do_step = counted
    try:
        with private_tempdir():
            rows = simulation.simulate_ssp(str(ssp_path), stop_time=stop_time, step_size=step_size,
                                           parameter_set=pset)
    finally:
        simulation.do_step = do_step
    progress(n, n)
    return rows


def run_stock(ssp_path, stop_time, step_size, ssv_path, parameters=None, progress=None,
              output_interval=None) -> Result:
    """The stock result re-labelled to the runner's layout (rows at t_k + h, n rows, no row 0).

    With ``output_interval`` (a whole number of steps, m) only the rows at multiples of
    m h are kept.
    """
    structure = read_ssp(ssp_path)
    t0, h, n = experiment_of(structure, 0.0, stop_time, step_size)
    stride = output_stride(h, output_interval)
    rows = stock_rows(ssp_path, stop_time, step_size, ssv_path, parameters, progress)[:n]
    keep = slice(stride - 1, n, stride)
    names = [nm for nm in rows.dtype.names if nm != "time"]
    time = step_size * np.arange(1, n + 1)[keep]
    values = merge_parameters(structure, ssv_path, parameters)
    return Result(time, {nm: np.asarray(rows[nm], dtype=float)[keep] for nm in names},
                  result_meta(MASTER, structure.name, 0.0, step_size, n, stride, values,
                              first_row="t0 + output interval (the stock master records no "
                                        "row after initialization)"))
