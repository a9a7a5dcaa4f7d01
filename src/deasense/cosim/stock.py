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

from .interrupt import FLAG, Interrupted, watch
from .recording import check_record, experiment_of, merge_parameters, output_stride, result_meta
from .results import Result
from .ssp import read_ssp

MASTER = "fmpy.ssp.simulation.simulate_ssp"

#: Memory ``simulate_ssp`` keeps per step (a tuple of Python floats over every connector).
STOCK_BYTES_PER_STEP = 1024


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
    values; ``progress``: an optional callable ``progress(k, n)`` (every n/200 steps).

    SIGINT / SIGTERM stop it at the next step (:mod:`.interrupt`): ``simulate_ssp`` has no
    callback, so its ``do_step`` is wrapped for the length of the call (also what counts
    the steps for ``progress``), and the FMUs it instantiated are freed here, since it
    would leave them behind on an exception.
    """
    from fmpy.ssp import simulation
    from fmpy.ssp.ssd import Parameter, read_ssv
    read_ssp(ssp_path)                       # the archive rules, before fmpy opens it
    pset = read_ssv(str(ssv_path))
    if parameters:
        pset.parameters = [p for p in pset.parameters if p.name not in parameters]
        pset.parameters += [Parameter(name=k, value=v) for k, v in parameters.items()]
    n, per_step = int(round(stop_time / step_size)), len(read_ssp(ssp_path).components)
    every = max(n // 200, 1) * per_step
    calls, do_step, instantiate = [0], simulation.do_step, simulation.instantiate_fmu
    components = []

    def counted(component, time, h):
        if FLAG[0]:
            raise Interrupted(FLAG[0], time, stop_time)
        do_step(component, time, h)
        calls[0] += 1
        if progress is not None and calls[0] % every == 0 and calls[0] // per_step < n:
            progress(calls[0] // per_step, n)     # n itself once, at the end

    def instantiated(component, *args, **kwargs):
        components.append(component)
        return instantiate(component, *args, **kwargs)

    simulation.do_step, simulation.instantiate_fmu = counted, instantiated
    try:
        with watch(), private_tempdir():
            try:
                rows = simulation.simulate_ssp(str(ssp_path), stop_time=stop_time,
                                               step_size=step_size, parameter_set=pset)
            except BaseException:
                for component in components:
                    with contextlib.suppress(Exception):
                        simulation.free_fmu(component)
                raise
    finally:
        simulation.do_step, simulation.instantiate_fmu = do_step, instantiate
    if progress is not None:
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
    # simulate_ssp keeps a tuple of every connector per step (~1 kB here): the memory of a
    # full-rate record whatever the output interval
    check_record(n, 1, max(STOCK_BYTES_PER_STEP // 8, 1), None, h)
    rows = stock_rows(ssp_path, stop_time, step_size, ssv_path, parameters, progress)[:n]
    keep = slice(stride - 1, n, stride)
    names = [nm for nm in rows.dtype.names if nm != "time"]
    time = step_size * np.arange(1, n + 1)[keep]
    values = merge_parameters(structure, ssv_path, parameters)
    return Result(time, {nm: np.asarray(rows[nm], dtype=float)[keep] for nm in names},
                  result_meta(MASTER, structure.name, 0.0, step_size, n, stride, values,
                              complete=True, time_reached=float(time[-1]) if len(time) else None,
                              first_row="t0 + output interval (the stock master records no "
                                        "row after initialization)"))
