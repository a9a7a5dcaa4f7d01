"""Run an .ssp with libcosim (Open Simulation Platform), the second SSP host.

libcosim reads the SSD itself: component-level ParameterBindings, the
DefaultExperiment and the ``osp:FixedStepAlgorithm`` step size.  Its master is a
fixed-step Jacobi master like ours; time is an integer number of nanoseconds
(50 us is exact).  Values are read with a last-value observer after every recorded
step, so the result has the runner's layout (row 0 after initialization, row k at
t_k); ``output_interval`` / ``stream_to`` as in :func:`deasense.cosim.runner.run_ssp`.

The archive is checked under the project's rules (:mod:`.ssp`) before libcosim opens
it, and libcosim unpacks it into a temporary folder of its own (``TMPDIR`` points into
one folder of this run while it does, removed at the end).

After a refused step (an FMU returning fmi2Error from fmi2DoStep) libcosim's
``execution.step()`` returns False and the execution stays at the time before the
step; this host then raises, with the FMUs' messages in libcosim's log
(docs/ARCHITECTURE.md, "Time discipline").
"""
from __future__ import annotations

import os
import shutil
import tempfile

from . import ssp as sspfile
from .interrupt import FLAG, Interrupted, watch
from .recording import (Recorder, check_record, experiment_of, output_stride, recorded_outputs,
                        result_meta)
from .results import Result

MASTER = "libcosim"


def run_libcosim(ssp_path, stop_time=None, record=None, output_interval=None,
                 stream_to=None) -> Result:
    """The .ssp on libcosim (libcosimpy), its output aligned to the runner's :class:`Result`."""
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)  # its debug log prints every FMI library call

    ssp_path = os.fspath(ssp_path)
    structure = sspfile.read_ssp(ssp_path)
    t0, h, n = experiment_of(structure, stop_time=stop_time)
    stride = output_stride(h, output_interval)
    check_record(n, stride, len(recorded_outputs(structure, record)), stream_to, h)
    with watch():
        return _run(ssp_path, structure, t0, h, n, stride, record, stream_to)


def _run(ssp_path, structure, t0, h, n, stride, record, stream_to):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    folder = tempfile.mkdtemp(prefix="deasense_libcosim_")
    saved = os.environ.get("TMPDIR")
    os.environ["TMPDIR"] = folder
    try:
        execution = CosimExecution.from_ssp_file(ssp_path)
        observer = CosimObserver.create_last_value()
        execution.add_observer(observer)
        index = {info.name.decode(): info.index for info in execution.slave_infos()}
        refs = {name: {v.name.decode(): v.reference for v in execution.slave_variables(index[name])}
                for name in index}
        recorded = recorded_outputs(structure, record, lambda c, v: v in refs.get(c, {}))
        by_slave = {}
        for j, (c, v) in enumerate(recorded):
            by_slave.setdefault(c, []).append((j, refs[c][v]))
        meta = result_meta(MASTER, structure.name, t0, h, n, stride,
                           {c: dict(comp.parameters) for c, comp in structure.components.items()},
                           first_row="NaN: libcosim's observer has no sample before the first step")
        rec = Recorder([f"{c}.{v}" for c, v in recorded], t0, h, n, stride, stream_to, meta=meta)
        try:
            def sample(row):
                for c, items in by_slave.items():
                    vals = observer.last_real_values(index[c], [r for _, r in items])
                    for (j, _), val in zip(items, vals):
                        row[j] = val

            rec.row()[:] = float("nan")   # the observer has no sample before the first step
            # The first step() initializes the slaves; the values after it are at t0 + h.
            for k in range(n):
                if FLAG[0]:
                    rec.close(meta)
                    raise Interrupted(FLAG[0], t0 + k * h, t0 + n * h,
                                      kept=[os.fspath(stream_to)] if stream_to else (),
                                      partial=None if stream_to else rec.result(meta))
                if not execution.step():
                    raise RuntimeError(f"libcosim failed at step {k} (t = {t0 + k * h:.9g} s)")
                if (k + 1) % stride == 0:
                    sample(rec.row())
            return rec.result(meta)
        finally:
            rec.close(meta)
    finally:
        if saved is None:
            os.environ.pop("TMPDIR", None)
        else:
            os.environ["TMPDIR"] = saved
        shutil.rmtree(folder, ignore_errors=True)
