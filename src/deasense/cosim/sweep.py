"""Parameter sweeps: a grid of runs of one .ssp on a Dask cluster, each scored by a metrics function.

For example::

    from deasense.cosim.sweep import parse_grid, run_sweep
    sweep = run_sweep("ssp/Sine0p5Hz.ssp",
                      [parse_grid("estimator.mu=0.6,0.7,0.8"),
                       parse_grid("estimator.tau_f=0,250e-6,500e-6")],
                      out="results/sweep-mu-tau", stop_time=4.0, workers=2,
                      metrics=figures, settle_time=0.05, plot=plot_sweep)
    sweep.rows        # one dict per point, in grid order
    sweep.files       # sweep.csv, sweep.parquet, sweep.json, sweep.png (with plot=)

Each point of the Cartesian product of the grids is one run of the ``.ssp`` with those
``component.variable`` overrides (``master="runner"``: :func:`deasense.cosim.runner.run_ssp`
over FMI; ``"cores"``: :func:`deasense.cosim.system.run_system`, the same numbers without
FMI), scored by the ``metrics`` function the caller passes (``metrics(result) -> dict``
with at least ``mean``, ``rms``, ``peak`` and ``stroke_mm``: the command line passes the
Table IV figures of :mod:`deasense.analysis.accuracy`; this layer computes none itself).
The figure is drawn by the ``plot`` function the caller passes
(:func:`deasense.analysis.sweep_plots.plot_sweep`).

Why the results do not depend on the cluster
    A point's record is a function of the ``.ssp``'s bytes, the master, the stop time and
    the point's parameters only (the noise seed is a parameter like any other); every point
    runs in a fresh FMU instance set (or fresh cores) in a worker process of its own, and
    the table is assembled in grid order from the stored records, never in completion order.
    Figures are written with Python's shortest round-trip ``repr``, so 1 worker and N
    workers give byte-identical figure columns.

Resume
    Each point's record is written, whole or not at all (:mod:`deasense.files`), to
    ``OUT/points/<key>.json`` as soon as it arrives, where ``key`` hashes everything its
    figures depend on (the ``.ssp``'s SHA-256, master, stop time, settling time, the
    metrics function's name, the parameters; for the cores master also the installed
    cores' source).  Running the same
    sweep again skips every point with a record; a changed ``.ssp`` or grid gives new keys
    and reuses what still applies.

Failures
    A run that raises (a refused parameter, a refused step, a figure that cannot be
    computed) is caught on the worker and recorded with ``status = "error"`` and its
    message.  A worker process that dies (a crash inside an FMU, the OOM killer) is
    detected by Dask; the point is tried once more on another worker and then recorded
    with ``status = "crashed"``.  A point that runs longer than ``point_timeout`` seconds
    (default :func:`default_point_timeout`: 60 s + 30 s per simulated second, some 25
    times what a point of the runner takes on a loaded machine) is recorded with
    ``status = "timeout"``, its task cancelled and its worker process restarted (a thread
    cannot be stopped; its process can).  The sweep goes on either way.  On resume,
    crashed points are run again (a crash may be the machine's fault); errors and
    timeouts only with ``retry_failed=True`` (they are deterministic).

Interrupts
    SIGINT (Ctrl-C) or SIGTERM on the client stops the sweep within a fraction of a
    second: no new point starts, the running ones are cancelled and the cluster (a
    LocalCluster) shut down, the finished points stay stored, the table is written with
    the rest ``pending``, and :class:`~deasense.cosim.interrupt.Interrupted` is raised;
    running the same sweep again goes on from there.

One sweep at a time per folder
    ``out`` is locked (:func:`deasense.files.lock_folder`) for the length of the sweep: a
    second sweep into the same folder is refused with :class:`deasense.files.FolderInUse`.

The ``.ssp`` reaches the workers as bytes (a worker plugin, also given to workers that join
later), so workers on other machines need the package installed but no copy of the
project's files.
"""
from __future__ import annotations

import contextlib
import csv
import datetime as _dt
import functools
import hashlib
import io
import itertools
import json
import math
import os
import platform
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from distributed.diagnostics.plugin import WorkerPlugin

from ..files import atomic_write, lock_folder
from .interrupt import FLAG, Interrupted, watch
from .progress import ProgressBar

#: Version of the point record; part of every key, so a change of layout re-runs points.
SCHEMA = 1

MASTERS = ("runner", "cores")

#: The table's figure columns, after the grid's ``component.variable`` columns.
FIGURES = ("mean", "rms", "peak")
COLUMNS_AFTER = FIGURES + ("wall_s", "stroke_mm", "status", "error")

#: The default per-point timeout: this many seconds, plus the next per simulated second.
POINT_TIMEOUT_BASE = 60.0
POINT_TIMEOUT_PER_SECOND = 30.0

#: [s] how often the client looks at the points (done, over their time, a signal).
POLL_SECONDS = 0.2

#: Statuses ``retry_failed`` runs again (crashed points are always run again).
RETRIED = ("error", "timeout")

VERSION_PACKAGES = ("deasense", "numpy", "fmpy", "pythonfmu", "dask", "distributed", "pyarrow")


# ---- the grid ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Grid:
    """The values one ``component.variable`` takes in a sweep, in the given order."""

    name: str
    values: tuple

    def __post_init__(self):
        comp, _, var = self.name.partition(".")
        if not comp or not var:
            raise ValueError(f"grid {self.name!r}: expected component.variable")
        if not self.values:
            raise ValueError(f"grid {self.name}: no values")
        if len(set(self.values)) != len(self.values):
            raise ValueError(f"grid {self.name}: a value is given twice")


def parse_value(text: str):
    """``"3"`` -> 3 (an int: Integer parameters such as seeds and models), ``"0.7"``,
    ``"250e-6"`` -> float; anything else is an error."""
    text = text.strip()
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{text!r} is not a finite number")
    return value


def parse_grid(spec: str) -> Grid:
    """``"comp.var=v1,v2,..."`` or ``"comp.var=start:stop:n"`` (n values, ends included;
    integers when start, stop and the step are whole numbers)."""
    if "=" not in spec:
        raise ValueError(f"--grid expects component.variable=v1,v2,..., got {spec!r}")
    name, _, text = spec.partition("=")
    name = name.strip()
    try:
        if ":" in text:
            parts = text.split(":")
            if len(parts) != 3:
                raise ValueError(f"{text!r}: a range is start:stop:count")
            start, stop, count = parse_value(parts[0]), parse_value(parts[1]), parse_value(parts[2])
            if not isinstance(count, int) or count < 1:
                raise ValueError(f"{text!r}: the count must be a whole number >= 1")
            if count == 1:
                values = (start,)
            else:
                step = (stop - start) / (count - 1)
                whole = isinstance(start, int) and isinstance(stop, int) and step == int(step)
                # start + k*step, not accumulated, rounded to 12 digits: 0.7, not
                # 0.7000000000000001, in the table and in the runs
                values = tuple(start + k * int(step) if whole else float(f"{start + k * step:.12g}")
                               for k in range(count - 1)) + (stop,)
        else:
            values = tuple(parse_value(v) for v in text.split(",") if v.strip())
    except ValueError as exc:
        raise ValueError(f"--grid {name}: {exc}") from None
    return Grid(name, values)


def grid_points(grids) -> list[dict]:
    """The Cartesian product in grid order: the first grid varies slowest."""
    grids = list(grids)
    names = [g.name for g in grids]
    if len(set(names)) != len(names):
        raise ValueError("a component.variable is swept by two --grid options")
    return [dict(zip(names, combo)) for combo in itertools.product(*(g.values for g in grids))]


# ---- identity of a point ------------------------------------------------------------------
def file_digest(path) -> str:
    """SHA-256 hex digest of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def core_fingerprint() -> str:
    """Hash of the installed cores' source (what the cores master computes with)."""
    root = Path(__file__).resolve().parents[1] / "core"
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def default_point_timeout(stop_time: float) -> float:
    """[s] of wall time a point may run by default: :data:`POINT_TIMEOUT_BASE` +
    ``POINT_TIMEOUT_PER_SECOND`` per simulated second (360 s for a 10 s run; the
    runner takes ~1.2 s per simulated second on a loaded 2-core machine, the cores
    master ~0.4 s)."""
    return POINT_TIMEOUT_BASE + POINT_TIMEOUT_PER_SECOND * float(stop_time)


def metrics_name(metrics) -> str:
    """The identity of a metrics function in the point keys: ``module.qualname``."""
    return f"{getattr(metrics, '__module__', '?')}.{getattr(metrics, '__qualname__', repr(metrics))}"


def point_key(ssp_digest: str, master: str, stop_time, parameters: dict, core=None,
              metrics: str = "", settle_time: float = 0.0) -> str:
    """What a point's figures depend on, hashed: the name of its record file."""
    ident = {"schema": SCHEMA, "ssp": ssp_digest, "master": master, "stop_time": stop_time,
             "settle_time": settle_time, "metrics": metrics, "core": core,
             "parameters": sorted([k, v] for k, v in parameters.items())}
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:24]


# ---- on the worker ------------------------------------------------------------------------
#: digest -> path of the .ssp a :class:`ShipSSP` plugin wrote in this (worker) process.
_SHIPPED: dict[str, str] = {}


class ShipSSP(WorkerPlugin):
    """Carries the .ssp's bytes to every worker, including workers that join or are
    restarted later, and writes them into the worker's own scratch directory."""

    def __init__(self, digest: str, data: bytes):
        self.digest = digest
        self.data = data

    def setup(self, worker):
        folder = Path(worker.local_directory) / "deasense-ssp"
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{self.digest}.ssp"
        if not path.exists():
            _write_atomic(path, self.data)
        _SHIPPED[self.digest] = str(path)


def _local_ssp(task) -> str:
    path = _SHIPPED.get(task["ssp_sha256"])
    if path and os.path.exists(path):
        return path
    # no plugin in this process (a worker on the client's machine or a shared file system)
    path = task["ssp"]
    if os.path.exists(path) and file_digest(path) == task["ssp_sha256"]:
        return path
    raise RuntimeError(f"the .ssp {os.path.basename(path)} (sha256 {task['ssp_sha256'][:12]}) "
                       "did not reach this worker")


def _one_line(exc: BaseException) -> str:
    return f"{type(exc).__name__}: " + " ".join(str(exc).split())


def run_point(task: dict) -> dict:
    """One point, on a worker: run, its figures, never raises (errors are recorded).

    ``task``: ``ssp`` (the client's absolute path), ``ssp_sha256``, ``master``,
    ``stop_time``, ``parameters`` ({``component.variable``: value}), ``core`` (the client's
    :func:`core_fingerprint` for the cores master), ``metrics`` (``metrics(result) ->
    dict`` of the figures, at least ``mean``, ``rms``, ``peak``, ``stroke_mm``).
    """
    t = time.perf_counter()
    record = {"status": "ok", "error": ""}
    try:
        path = _local_ssp(task)
        if task["master"] == "cores":
            if task.get("core") and task["core"] != core_fingerprint():
                raise RuntimeError(f"this worker's deasense cores (source {core_fingerprint()}) "
                                   f"differ from the client's ({task['core']}): install the "
                                   "same deasense on every worker")
            from .system import run_system
            result = run_system(path, stop_time=task["stop_time"], parameters=task["parameters"])
        elif task["master"] == "runner":
            from .runner import run_ssp
            result = run_ssp(path, stop_time=task["stop_time"], parameters=task["parameters"])
        else:
            raise ValueError(f"unknown master {task['master']!r} (one of {', '.join(MASTERS)})")
        figures = dict(task["metrics"](result))
        missing = [c for c in FIGURES + ("stroke_mm",) if c not in figures]
        if missing:
            raise ValueError(f"the metrics function returned no {', '.join(missing)}")
        record.update({k: v for k, v in figures.items() if k not in ("status", "error")})
    except Exception as exc:  # recorded, and the sweep goes on
        record.update(status="error", error=_one_line(exc))
    record["wall_s"] = time.perf_counter() - t
    record["worker"] = {"host": socket.gethostname(), "pid": os.getpid(),
                        "python": platform.python_version(), "deasense": _deasense_version()}
    return record


def _deasense_version():
    from .. import __version__
    return __version__


# ---- the store ----------------------------------------------------------------------------
def _write_atomic(path: Path, data: bytes) -> None:
    atomic_write(path, data)   # whole or not at all, mode from the umask


def _load_record(path: Path):
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return None  # missing, or not ours: run the point again
    return record if isinstance(record, dict) and record.get("status") else None


def _needs_run(record, retry_failed: bool) -> bool:
    if record is None or record["status"] == "crashed":
        return True
    return record["status"] in RETRIED and retry_failed


# ---- the sweep ----------------------------------------------------------------------------
@dataclass
class SweepResult:
    """What :func:`run_sweep` did: ``rows`` in grid order (the grid's ``component.variable``
    values, then ``COLUMNS_AFTER``), the files written, and how many points were run
    now and reused from an earlier run of the same sweep."""

    out: Path
    grids: list
    rows: list
    files: dict = field(default_factory=dict)
    ran: int = 0
    reused: int = 0

    @property
    def counts(self) -> dict:
        out = {}
        for r in self.rows:
            out[r["status"]] = out.get(r["status"], 0) + 1
        return out

    @property
    def failed(self) -> list:
        return [r for r in self.rows if r["status"] not in ("ok", "pending")]

    def column(self, name):
        """One column as a numpy array (NaN where a point has no figure)."""
        import numpy as np
        return np.array([math.nan if r[name] is None else r[name] for r in self.rows])


def _versions() -> dict:
    from importlib import metadata
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for name in VERSION_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _validate(structure, names):
    """Fail before any run when a name cannot be right: an unknown component, or a variable
    that is not a parameter of that component's core (an output, an input, a typo)."""
    from ..fmu.table import BY_NAME
    for full in names:
        comp, _, var = full.partition(".")
        if comp not in structure.components:
            raise ValueError(f"{full}: no component {comp!r} in {structure.name} "
                             f"(components: {', '.join(structure.components)})")
        ident = os.path.splitext(os.path.basename(structure.components[comp].source))[0]
        spec = BY_NAME.get(ident)
        if spec is None:
            continue  # not one of this project's FMUs: the run will tell
        params = [p.name for p in spec.load_core().PARAMETERS]
        if var not in params:
            raise ValueError(f"{full}: {var!r} is not a parameter of {comp} "
                             f"(parameters: {', '.join(params)})")


def run_sweep(ssp, grids, out, *, metrics, settle_time=0.0, stop_time=None, master="runner",
              workers=None, scheduler=None, parameters=None, retry_failed=False, progress=True,
              plot=None, point_function=None, point_timeout=None) -> SweepResult:
    """Run every point of ``grids`` (a list of :class:`Grid`) on Dask; write ``out``.

    Parameters
    ----------
    ssp : path
        the system; any of the project's ``.ssp`` files (self-contained: FMUs inside).
    grids : list of Grid
        the swept ``component.variable`` names and values (:func:`parse_grid`).
    out : path
        folder of ``sweep.csv``, ``sweep.parquet``, ``sweep.json``, ``sweep.png`` and the
        per-point records ``points/<key>.json``; a second call with the same ``out``
        resumes.  Locked while the sweep runs (a second sweep into it: FolderInUse).
    metrics : callable
        ``metrics(result) -> dict`` run on the worker for each point: the figure columns
        ``mean``, ``rms``, ``peak``, ``stroke_mm`` (more keys are kept in the point's
        record).  A module-level function (Dask ships it by reference); its
        ``module.qualname`` is part of the point keys.
    settle_time : float, s
        the start of each run the metrics leave out: the runs must be longer; part of the
        point keys.
    stop_time : float, s
        every run's stop time (default: the SSD's DefaultExperiment).
    master : "runner" | "cores"
        FMUs over FMI, or the same system's cores in-process (identical numbers, faster).
    workers : int
        size of the LocalCluster (processes with one thread each; default: all cores).
    scheduler : str
        address of a running Dask scheduler (``tcp://host:8786``) instead of a LocalCluster.
    parameters : dict
        ``component.variable`` overrides applied to every point.
    retry_failed : bool
        also run again the points recorded with an error or a timeout (crashed points
        always are).
    plot : callable, optional
        ``plot(grids, rows, path, title) -> path`` drawing ``sweep.png``
        (:func:`deasense.analysis.sweep_plots.plot_sweep`); None: no figure.
    point_function : callable
        what a worker runs for a point (default :func:`run_point`); same task and record.
    point_timeout : float, s, optional
        wall time a point may run before it is recorded with status ``timeout`` and its
        worker restarted; default :func:`default_point_timeout` (60 s + 30 s per simulated
        second); ``math.inf``: no limit.  Counted from when the point starts on a worker
        (the scheduler's view, polled every :data:`POLL_SECONDS`).

    Raises
    ------
    deasense.cosim.interrupt.Interrupted
        SIGINT / SIGTERM: finished points kept, the table written (the rest pending), the
        cluster shut down; ``kept`` names the files.
    deasense.files.FolderInUse
        another sweep runs into ``out``.
    """
    from . import ssp as sspfile
    from .parallel import connect, default_jobs
    from .runner import experiment_of

    if master not in MASTERS:
        raise ValueError(f"unknown master {master!r} (one of {', '.join(MASTERS)})")
    if not callable(metrics):
        raise TypeError("run_sweep needs metrics=<function(result) -> dict of figures>")
    if plot is not None and not callable(plot):
        raise TypeError("plot must be a function(grids, rows, path, title) or None")
    grids = list(grids)
    if not grids:
        raise ValueError("a sweep needs at least one --grid")
    ssp = Path(ssp).resolve()
    if not ssp.is_file():
        raise FileNotFoundError(f"{ssp} does not exist")
    structure = sspfile.read_ssp(ssp)
    t0, h, n = experiment_of(structure, None, stop_time, None)
    settle_time = float(settle_time)
    if n * h <= settle_time:
        raise ValueError(f"the runs ({n * h:g} s) are not longer than the {settle_time:g} s "
                         "settling time left out of the error figures")
    fixed = dict(parameters or {})
    both = set(fixed) & {g.name for g in grids}
    if both:
        raise ValueError(f"{', '.join(sorted(both))}: both swept and fixed")
    points = grid_points(grids)
    _validate(structure, list(fixed) + [g.name for g in grids])

    # the stop time as the runs see it: given or the SSD's, the same point either way
    stop_time = float(stop_time if stop_time is not None else structure.experiment.stop_time)
    if point_timeout is None:
        point_timeout = default_point_timeout(stop_time)
    try:
        point_timeout = float(point_timeout)
    except (TypeError, ValueError):
        point_timeout = math.nan
    if not point_timeout > 0:
        raise ValueError(f"point timeout {point_timeout!r} must be a positive number of seconds "
                         "(math.inf: no limit)")
    out = Path(out).resolve()
    with lock_folder(out, "sweep"):
        return _sweep(ssp, grids, out, structure, points, fixed, stop_time, h, master, workers,
                      scheduler, retry_failed, progress, plot, point_function, point_timeout,
                      metrics, settle_time, connect, default_jobs)


def _sweep(ssp, grids, out, structure, points, fixed, stop_time, h, master, workers, scheduler,
           retry_failed, progress, plot, point_function, point_timeout, metrics, settle_time,
           connect, default_jobs):
    store = out / "points"
    store.mkdir(parents=True, exist_ok=True)
    data = ssp.read_bytes()  # what the workers get, and what the keys name
    digest = hashlib.sha256(data).hexdigest()
    core = core_fingerprint() if master == "cores" else None
    mname = metrics_name(metrics)
    tasks, keys = [], []
    for point in points:
        params = {**fixed, **point}
        keys.append(point_key(digest, master, stop_time, params, core, mname, settle_time))
        tasks.append({"ssp": str(ssp), "ssp_sha256": digest, "master": master,
                      "stop_time": stop_time, "parameters": params, "core": core,
                      "metrics": metrics})
    records = {k: _load_record(store / f"{k}.json") for k in keys}
    todo = [i for i, k in enumerate(keys) if _needs_run(records[k], retry_failed)]

    definition = {
        "ssp": str(ssp), "ssp_sha256": digest, "system": structure.name, "master": master,
        "stop_time": stop_time,
        "step_size": h, "settle_time": settle_time, "metrics": mname,
        "point_timeout": point_timeout if math.isfinite(point_timeout) else None,
        "grids": [{"name": g.name, "values": list(g.values)} for g in grids],
        "parameters": fixed, "points": len(points),
        "cluster": ({"scheduler": scheduler} if scheduler
                    else {"local_workers": min(workers or default_jobs(), max(len(todo), 1))}),
        "columns": {"mean": "mean self-sensing error d_hat - d, % of the run's stroke range "
                            "after the settling time (Table IV)",
                    "rms": "RMS of the same error, %", "peak": "largest |error|, %",
                    "wall_s": "seconds the run and its figures took on the worker",
                    "stroke_mm": "the stroke range the percentages refer to, mm",
                    "status": "ok | error (the run raised: message in error) | crashed "
                              "(its worker process died at every try) | timeout (over the "
                              "point timeout: its worker was restarted) | pending (not run "
                              "yet)"},
        "versions": _versions(),
    }
    result = SweepResult(out, grids, [], reused=len(points) - len(todo))
    bar = (ProgressBar(len(points), "sweep", unit="points", done=len(points) - len(todo), lines=50)
           if progress and todo else None)
    labels = [", ".join(f"{k}={v!r}" for k, v in p.items()) for p in points]
    stopped = None
    try:
        with watch():
            try:
                if todo:
                    _write_atomic(out / "sweep.json", _json({**definition, "started": _now()}))
                    with connect(scheduler, min(workers or default_jobs(), len(todo))) as client:
                        stopped = _run_on(client, [tasks[i] for i in todo],
                                          [keys[i] for i in todo], [labels[i] for i in todo],
                                          digest, data, store, records, bar,
                                          point_function or run_point, result, point_timeout,
                                          not scheduler)
            finally:
                stopped = stopped or FLAG[0]
                result.rows = [_row(p, records[k]) for p, k in zip(points, keys)]
                result.files = _write_outputs(out, grids, result.rows,
                                              {**definition, "finished": _now(),
                                               "counts": result.counts, "ran": result.ran,
                                               "reused": result.reused,
                                               "interrupted": bool(stopped)}, plot)
    except Interrupted:
        raise
    except BaseException:
        if not stopped:
            raise
    if stopped:
        if bar is not None:
            bar.abandon()
        done = sum(r["status"] != "pending" for r in result.rows)
        raise Interrupted(stopped, what=f"after {done} of {len(points)} points",
                          kept=[store] + [result.files[k] for k in ("csv", "json")
                                          if k in result.files])
    return result


def _run_on(client, tasks, keys, labels, digest, data, store, records, bar, func, result,
            timeout=math.inf, scheduler_is_local=True):
    """Submit the points, store each record as it arrives; returns the signal that stopped
    it (0: every point done)."""
    import uuid
    # a name of its own: another sweep of the same .ssp on the cluster keeps its plugin
    name = f"deasense-ssp-{digest[:16]}-{uuid.uuid4().hex[:8]}"
    client.register_plugin(ShipSSP(digest, data), name=name)
    try:
        futures = {}
        for i, task in enumerate(tasks):
            key = f"deasense-point-{keys[i]}-{uuid.uuid4().hex[:8]}"
            futures[client.submit(_timed_point, func, task, key, key=key, pure=False,
                                  priority=-i)] = i
        pending = dict(futures)
        started = {}                 # task key -> (monotonic time it started, on which worker)
        killed = set()               # workers ended for a point over its time
        seen = [0]
        try:
            while pending:
                if FLAG[0]:
                    # a worker busy in a point would hold up the cluster's shutdown for
                    # seconds: end it now (only a LocalCluster's, through its nanny)
                    _over_time(client, pending, started, math.inf, seen)
                    for future in pending:
                        if future.key in started and scheduler_is_local:
                            _restart(client, started[future.key][1], fallback=False)
                    return FLAG[0]
                finished = [f for f in pending if f.done()]
                for future in finished:
                    i = pending.pop(future)
                    try:
                        record = future.result()
                    except Exception as exc:
                        record = _lost(exc)
                        if FLAG[0] and record["status"] == "crashed":
                            continue  # a worker that got the terminal's Ctrl-C too: not stored
                    _store(record, i, tasks, keys, labels, digest, store, records, bar, result)
                if math.isfinite(timeout) and pending:
                    for future, worker in _over_time(client, pending, started, timeout, seen):
                        i = pending.pop(future)
                        future.cancel()
                        if worker not in killed:
                            killed.add(worker)
                            _restart(client, worker)
                        record = {"status": "timeout", "wall_s": None,
                                  "error": f"over the point timeout of {timeout:g} s: stopped "
                                           "and its worker restarted"}
                        _store(record, i, tasks, keys, labels, digest, store, records, bar,
                               result)
                if not finished:
                    time.sleep(POLL_SECONDS)
            return 0
        finally:
            client.cancel(list(futures))
    finally:
        with contextlib.suppress(Exception):
            client.unregister_worker_plugin(name)


def _store(record, i, tasks, keys, labels, digest, store, records, bar, result) -> None:
    record = {**record, "key": keys[i], "parameters": tasks[i]["parameters"],
              "master": tasks[i]["master"], "stop_time": tasks[i]["stop_time"],
              "ssp_sha256": digest, "finished": _now()}
    _write_atomic(store / f"{keys[i]}.json", _json(record))
    records[keys[i]] = record
    result.ran += 1
    if bar:
        ok = record["status"] == "ok"
        what = (f"peak {record['peak']:.2f} %" if ok and "peak" in record
                else "ok" if ok else f"{record['status']}: {str(record.get('error', ''))[:160]}")
        bar.step(f"; {labels[i]}: {what}", failed=not ok)


#: The topic of the events by which a worker says it starts a point (its clock starts).
START_TOPIC = "deasense-sweep-point-start"


def _timed_point(func, task, token):
    """On the worker: say that the point starts now (the client's timeout clock), run it."""
    try:
        from distributed import get_worker
        worker = get_worker()
        worker.log_event(START_TOPIC, {"token": token, "worker": worker.address})
    except Exception:   # not on a worker (a test calling it directly): no clock
        pass
    return func(task)


def _over_time(client, pending, started, timeout, seen):
    """``(future, worker address)`` of the pending points running longer than ``timeout``.

    A point's clock starts when the client first sees its worker's start event (the
    client's clock: no skew between machines); a start on another worker (a retry after a
    crash) starts it again.  ``seen``: how many events were read before (a one-item list).
    """
    try:
        events = client.get_events(START_TOPIC)
    except Exception:
        return []
    now = time.monotonic()
    for _, msg in list(events)[seen[0]:]:
        started[msg["token"]] = (now, msg["worker"])
    seen[0] = len(events)
    late = []
    for future, i in pending.items():
        since = started.get(future.key)
        if since is not None and now - since[0] > timeout:
            late.append((future, since[1]))
    return late


def _restart(client, worker, fallback: bool = True) -> None:
    """Kill a worker process stuck in a point; its nanny starts a fresh one.  Not the
    graceful ``restart_workers``: that waits for the stuck thread and times out.  A bare
    worker (no nanny) ends itself instead (a cluster manager may replace it)."""
    try:
        if worker not in client.scheduler_info().get("workers", {}):
            return                  # already gone (the scheduler would log a KeyError)
        client.run(_kill_worker_process, workers=[worker], nanny=True)
        return
    except Exception:
        if not fallback:
            return
    import threading
    # the scheduler waits for the dead worker's answer: not in the client's loop of points
    threading.Thread(target=_quietly, args=(client.run, _end_process),
                     kwargs={"workers": [worker], "wait": False}, daemon=True).start()


def _quietly(func, *args, **kwargs):
    with contextlib.suppress(Exception):
        func(*args, **kwargs)


def _kill_worker_process(dask_worker):
    """Run on a nanny: SIGKILL its worker process (the nanny restarts it)."""
    import signal
    pid = dask_worker.pid
    if pid:
        os.kill(pid, signal.SIGKILL)
    return pid


async def _end_process():
    """Run on a worker's event loop (free while its one thread is stuck in a point)."""
    os._exit(1)


def _lost(exc) -> dict:
    """The record of a point whose task came back with an exception instead of a record."""
    import asyncio
    from distributed import KilledWorker
    if isinstance(exc, KilledWorker):
        return {"status": "crashed", "wall_s": None,
                "error": "the worker process running this point died at every try "
                         "(the scheduler's allowed-failures + 1): " + _one_line(exc)}
    if isinstance(exc, (asyncio.CancelledError, OSError, TimeoutError)):
        # lost with its worker or the cluster, not the point's fault: a resume runs it again
        return {"status": "crashed", "wall_s": None, "error": _one_line(exc)}
    # raised by the point function itself (run_point never raises; a custom one may)
    return {"status": "error", "wall_s": None, "error": _one_line(exc)}


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _json(obj) -> bytes:
    return (json.dumps(obj, indent=1, allow_nan=True) + "\n").encode()


def _row(point, record) -> dict:
    row = dict(point)
    if record is None:
        row.update({c: None for c in COLUMNS_AFTER})
        row.update(status="pending", error="")
        return row
    for c in COLUMNS_AFTER:
        row[c] = record.get(c)
    row["error"] = row["error"] or ""
    return row


# ---- the files ----------------------------------------------------------------------------
def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)  # shortest round-trip: equal floats, equal text
    return str(value)


def table_csv(grids, rows) -> str:
    """The ``sweep.csv`` text."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = [g.name for g in grids]
    w.writerow(names + list(COLUMNS_AFTER))
    for r in rows:
        w.writerow([_cell(r[c]) for c in names + list(COLUMNS_AFTER)])
    return buf.getvalue()


def read_csv(path) -> list[dict]:
    """``sweep.csv`` back as rows of numbers (None for an empty cell)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out = []
    for r in rows:
        row = {}
        for k, v in r.items():
            if k in ("status", "error"):
                row[k] = v
            else:
                row[k] = None if v == "" else parse_value(v)
        out.append(row)
    return out


def _write_parquet(path, grids, rows):
    import pyarrow as pa
    import pyarrow.parquet as pq
    cols, fields = {}, []
    for g in grids:
        typ = pa.int64() if all(isinstance(v, int) for v in g.values) else pa.float64()
        cols[g.name] = [r[g.name] for r in rows]
        fields.append(pa.field(g.name, typ))
    for c in COLUMNS_AFTER:
        cols[c] = [r[c] for r in rows]
        fields.append(pa.field(c, pa.string() if c in ("status", "error") else pa.float64()))
    table = pa.table(cols, schema=pa.schema(fields))
    buf = io.BytesIO()
    pq.write_table(table, buf)
    _write_atomic(path, buf.getvalue())


def _write_outputs(out, grids, rows, definition, plot):
    files = {}
    files["csv"] = out / "sweep.csv"
    _write_atomic(files["csv"], table_csv(grids, rows).encode())
    files["parquet"] = out / "sweep.parquet"
    _write_parquet(files["parquet"], grids, rows)
    files["json"] = out / "sweep.json"
    _write_atomic(files["json"], _json(definition))
    if plot is not None and any(r["status"] == "ok" for r in rows):
        files["png"] = plot(grids, rows, out / "sweep.png",
                                  f"{Path(definition['ssp']).name}, {definition['master']} master, "
                                  f"{definition['stop_time']:g} s runs")
    return files
