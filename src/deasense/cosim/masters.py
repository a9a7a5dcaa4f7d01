"""The choice of master: one call that runs an SSP on any of the project's three masters.

* ``runner``: the project's Jacobi master over FMI (:func:`deasense.cosim.runner.run_ssp`);
* ``cores``: the same system without FMI, the cores stepped in-process
  (:func:`deasense.cosim.system.run_system`, bit-identical to the FMUs);
* ``stock``: fmpy's own ``simulate_ssp`` (:func:`deasense.cosim.stock.run_stock`), which reads
  its parameters from the flat ``.ssv`` beside the ``.ssp``.

All return a :class:`deasense.cosim.results.Result` in the runner's layout.
"""
from __future__ import annotations

import os
from pathlib import Path

from . import ssp as sspfile
from .progress import step_callback
from .runner import experiment_of, run_ssp
from .stock import run_stock
from .system import run_system

MASTERS = ("runner", "stock", "cores")


class MasterError(ValueError):
    """A request no master can serve (unknown master, missing parameter file)."""


def simulate(ssp_path, master="runner", progress=True, parameters=None, parameter_set=None, **kw):
    """Run ``ssp_path`` on ``master`` and return its :class:`~deasense.cosim.results.Result`.

    Parameters
    ----------
    ssp_path : path
        The ``.ssp`` archive.
    master : {"runner", "cores", "stock"}
        Which master runs it.
    progress : bool
        Draw a progress bar on stderr.
    parameters, parameter_set
        As for :func:`deasense.cosim.runner.run_ssp`: ``{"component.variable": value}``
        overrides, and an ``.ssv`` path (or dict) applied before them.
    **kw
        ``stop_time``, ``step_size``, ``start_time``, ``output_interval``, ``stream_to`` as the
        master takes them.
    """
    label = Path(ssp_path).name
    if master == "runner":
        return run_ssp(ssp_path, progress=progress, parameters=parameters,
                       parameter_set=parameter_set, **kw)
    if master == "cores":
        return run_system(ssp_path, progress=step_callback(label, progress), parameters=parameters,
                          parameter_set=parameter_set, **kw)
    if master == "stock":
        ssv = Path(ssp_path).with_suffix(".ssv")
        if not ssv.exists():
            raise MasterError(f"--master stock reads its parameters from {ssv}, which does not "
                              "exist (`deasense build` writes it beside the .ssp)")
        overrides = {}
        if parameter_set is not None:
            overrides.update(sspfile.read_ssv(parameter_set)
                             if isinstance(parameter_set, (str, os.PathLike)) else parameter_set)
        overrides.update(parameters or {})
        t0, h, n = experiment_of(sspfile.read_ssp(ssp_path), kw.get("start_time"),
                                 kw.get("stop_time"), kw.get("step_size"))
        return run_stock(ssp_path, t0 + n * h, h, ssv, parameters=overrides,
                         progress=step_callback(label, progress))
    raise MasterError(f"unknown master {master!r} (one of {', '.join(MASTERS)})")
