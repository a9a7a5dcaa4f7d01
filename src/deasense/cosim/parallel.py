"""Independent co-simulation runs in separate processes, on Dask.

One run is one process's work: the FMUs (pythonfmu runs Python inside the host process)
and the cores hold the GIL for the whole run, so threads give no speed-up, and a run that
crashes its process must not take the others with it.  Everything here therefore uses
Dask workers that are processes with one thread each: a :class:`distributed.LocalCluster`
on this machine, or the workers of a scheduler at an address (a real cluster, same code).

* :func:`local_client`: a LocalCluster of N one-thread worker processes and its client;
* :func:`connect`: that, or a client of the scheduler at ``address``;
* :func:`imap`: ``func`` over ``items`` in parallel, results yielded in the items' order
  (what the main job uses to stay byte-identical to its serial run).
"""
from __future__ import annotations

import contextlib
import logging
import os

#: How often a task whose worker process died is tried again (on another worker) before it
#: is given up as crashed.  A run is deterministic, so a second death is not bad luck.
CRASH_RETRIES = 1

#: How long to try reaching a scheduler given by address, and to wait for its first worker.
CONNECT_TIMEOUT = 20.0
WORKER_TIMEOUT = 60.0


class ClusterError(RuntimeError):
    """The Dask cluster cannot be reached or has no workers."""


def dask_setup(worker) -> None:
    """Run by each LocalCluster worker process as it starts (a Dask preload): ignore SIGINT.

    Ctrl-C in a terminal reaches the whole process group, the workers too; left to them,
    each would die with a traceback while the client is still collecting the finished
    runs.  The client stops on it (:mod:`.interrupt`) and shuts the cluster down itself.
    """
    import signal
    import threading
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def default_jobs() -> int:
    """The cores this process may use (its CPU affinity, else the machine's count)."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # not on Linux
        return max(os.cpu_count() or 1, 1)


@contextlib.contextmanager
def local_client(workers: int, *, quiet: bool = True):
    """A :class:`distributed.Client` of a fresh LocalCluster of ``workers`` processes.

    One thread per worker, no dashboard (nothing listens beyond the loopback interface),
    each worker with its own scratch directory, ignoring SIGINT (:func:`dask_setup`); the
    cluster is shut down on exit.  ``quiet``: Dask's own log silenced (the runs' failures
    are reported by their callers, a worker replaced after a timeout is no news).
    """
    import dask
    from distributed import Client, LocalCluster

    if workers < 1:
        raise ValueError(f"the number of workers must be at least 1, got {workers}")
    with dask.config.set({"distributed.scheduler.allowed-failures": CRASH_RETRIES,
                          # the workers leave Ctrl-C to this process (see dask_setup)
                          "distributed.worker.preload": [__name__],
                          # one task at a time per worker: when a worker dies, only the run
                          # it was executing is suspected, none merely queued behind it
                          "distributed.scheduler.worker-saturation": 1.0,
                          # a run takes seconds to minutes: not a reason to move it
                          "distributed.scheduler.work-stealing": False}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None,
                               # its small HTTP server (health, metrics) on a free loopback
                               # port, not 8787, which another cluster may hold
                               scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                               silence_logs=logging.CRITICAL if quiet else logging.WARNING)
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


@contextlib.contextmanager
def connect(address: str | None = None, workers: int | None = None, *, quiet: bool = True):
    """A client of the scheduler at ``address`` (left running on exit), else of a
    LocalCluster of ``workers`` processes (default: :func:`default_jobs`)."""
    if address:
        from distributed import Client
        try:
            client = Client(address, timeout=f"{CONNECT_TIMEOUT}s")
        except OSError as exc:
            raise ClusterError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        try:
            if not client.scheduler_info().get("workers"):
                # tasks would wait forever for a worker; say so instead
                try:
                    client.wait_for_workers(1, timeout=WORKER_TIMEOUT)
                except TimeoutError:
                    raise ClusterError(f"the Dask scheduler at {address} has no worker (none "
                                       f"joined within {WORKER_TIMEOUT:g} s)") from None
            yield client
        finally:
            client.close()
    else:
        with local_client(workers or default_jobs(), quiet=quiet) as client:
            yield client


def imap(func, items, jobs: int | None = None):
    """``func(item)`` for every item, yielded in the order of ``items``.

    ``jobs`` = 1 runs them one after the other in this process (the serial reference);
    more runs them on a LocalCluster of ``min(jobs, len(items))`` worker processes, all
    submitted at once, each result yielded as soon as it and all before it are done.  An
    exception raised by ``func`` is raised here, at its item's turn.  SIGINT / SIGTERM
    while it waits raise :class:`~deasense.cosim.interrupt.Interrupted` (the cluster shut
    down, the results yielded so far kept by the caller).
    """
    items = list(items)
    jobs = default_jobs() if jobs is None else int(jobs)
    if jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {jobs}")
    if jobs == 1 or len(items) <= 1:
        for item in items:
            yield func(item)
        return
    from distributed import wait
    from .interrupt import FLAG, Interrupted, watch
    with watch(), local_client(min(jobs, len(items))) as client:
        # pure=False: two equal items are two runs, not one cached result
        futures = [client.submit(func, item, pure=False, priority=-i)
                   for i, item in enumerate(items)]
        try:
            for i, f in enumerate(futures):
                while not f.done():
                    if FLAG[0]:
                        # SIGINT / SIGTERM: the cluster is shut down on the way out
                        raise Interrupted(FLAG[0], what=f"after {i} of {len(items)} runs")
                    try:
                        wait([f], timeout=0.2)
                    except TimeoutError:     # not done yet (not the run's own exception)
                        pass
                yield f.result()
        finally:
            client.cancel(futures)
