"""The co-simulated system stepped without FMI: the reference for the FMU adapters.

The cores are created with the same parameters the runner binds, stepped in the
same order with the same one-step connection delays and the same time points
``t0 + k h`` (:mod:`deasense.cosim.runner`), so this run must give numbers identical to
the FMU run: any difference would be behaviour added by the adapters.
It is also the fastest way to run the bench in-process (no FMI call overhead).
The archive is read under the same rules as by the runner (:mod:`.ssp`); no FMU is
unpacked, the cores come from this package.
"""
from __future__ import annotations

import os

from . import ssp as sspfile
from .interrupt import FLAG, Interrupted, watch
from .recording import (Recorder, check_record, experiment_of, merge_parameters, output_stride,
                        recorded_outputs, result_meta)
from .results import Result

MASTER = "in-process cores"


def core_classes():
    """modelIdentifier -> core class, from the table of FMUs."""
    from ..fmu.table import FMUS
    return {spec.name: spec.load_core() for spec in FMUS}


def run_system(ssp_path, *, start_time=None, stop_time=None, step_size=None, parameter_set=None,
               parameters=None, record=None, initial_connectors="outputs", output_interval=None,
               stream_to=None, progress=None) -> Result:
    """The system of an .ssp stepped in-process on the cores, without FMI.

    The same master as :class:`deasense.cosim.runner.CoSimulation` (connections, time
    points t0 + k h, start values, bindings), so the numbers are identical to the FMU run
    (tested bit for bit); about 10x faster.

    Parameters
    ----------
    ssp_path : str or os.PathLike
        the .ssp archive (only its SSD is used; the cores come from the table of FMUs).
    start_time, stop_time, step_size, parameter_set, parameters, record, initial_connectors, \
output_interval, stream_to
        as for :class:`deasense.cosim.runner.CoSimulation`.
    progress : callable, optional
        ``progress(k, n)``, called every n/200 steps and at the end.

    Returns
    -------
    Result
        the same layout as :func:`deasense.cosim.runner.run_ssp`.

    Raises
    ------
    deasense.cosim.interrupt.Interrupted
        SIGINT or SIGTERM during the run: it stops at the next communication point, a
        stream is closed (``complete = false``); ``partial`` holds the rows kept in memory.
    """
    structure = sspfile.read_ssp(os.fspath(ssp_path))
    t0, h, n = experiment_of(structure, start_time, stop_time, step_size)
    stride = output_stride(h, output_interval)
    values = merge_parameters(structure, parameter_set, parameters)
    check_record(n, stride, len(recorded_outputs(structure, record)), stream_to, h)
    with watch():
        return _run(structure, ssp_path, t0, h, n, stride, values, record, initial_connectors,
                    stream_to, progress)


def _run(structure, ssp_path, t0, h, n, stride, values, record, initial_connectors, stream_to,
         progress):
    classes = core_classes()
    cores = {}
    for name, comp in structure.components.items():
        ident = os.path.splitext(os.path.basename(comp.source))[0]
        if ident not in classes:
            raise sspfile.ArchiveError(f"{ssp_path}: component {name}: {comp.source} is not one "
                                       f"of this project's FMUs ({', '.join(classes)})")
        core = classes[ident](**values[name])
        core.initialize(t0)
        cores[name] = core
    inputs = {name: {s.name: s.start for s in core.INPUTS} for name, core in cores.items()}
    for a, ac, b, bc in structure.connections:
        inputs[b][bc] = getattr(cores[a], ac) if initial_connectors == "outputs" else 0.0
    recorded = recorded_outputs(structure, record, lambda c, v: hasattr(cores[c], v))
    getters = [(cores[c], v) for c, v in recorded]
    meta = result_meta(MASTER, structure.name, t0, h, n, stride, values)
    rec = Recorder([f"{c}.{v}" for c, v in recorded], t0, h, n, stride, stream_to, meta=meta)
    flag = FLAG
    try:
        rec.row()[:] = [getattr(core, v) for core, v in getters]
        # inputs[name] holds the core's inputs in INPUTS order (built so above)
        order = [(cores[name].step, inputs[name]) for name in cores]
        links = [(inputs[b], bc, cores[a], ac) for a, ac, b, bc in structure.connections]
        nxt = stride
        every = max(n // 200, 1)
        for k in range(n):
            if progress is not None and k % every == 0 and k:
                progress(k, n)
            if flag[0]:
                rec.close(meta)
                raise Interrupted(flag[0], t0 + k * h, t0 + n * h,
                                  kept=[os.fspath(stream_to)] if stream_to is not None else (),
                                  partial=None if stream_to is not None else rec.result(meta))
            t = t0 + k * h
            for step, ins in order:
                step(t, h, *ins.values())
            for ins, bc, core, ac in links:
                ins[bc] = getattr(core, ac)
            if k + 1 == nxt:
                rec.row()[:] = [getattr(core, v) for core, v in getters]
                nxt += stride
        if progress is not None:
            progress(n, n)
        return rec.result(meta)
    finally:
        rec.close(meta)
