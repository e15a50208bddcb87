"""One way to run many independent simulations on Dask distributed (sweep, calibrate).

``Runner`` connects to an existing scheduler (``scheduler="tcp://HOST:PORT"``), uses a given
``distributed.Client``, or starts a ``LocalCluster`` of ``n_workers`` worker processes (default one
per core) with one Dask thread each; ``threads`` is the numba thread count of every task, so
``n_workers x threads`` cores are in use; by default (None) the cores this process may use divided
among the local workers (at least 1; 1 per task on a remote scheduler, whose machines this process
cannot see).  Tasks are submitted with a tag and collected as they
complete, in completion order; a task may be submitted while collecting (a retry).

Every task runs through :func:`call_in_worker`, which (in the worker) first drops FMU resource
folders from ``sys.path``, sets the thread count, then calls the function and never raises: a
result is ``{"ok": True, "value": ..., ...}`` or ``{"ok": False, "error": ..., "traceback": ...}``,
both with ``wall_s``, ``host`` and ``pid``, so one failed task leaves the worker and the study
running.  A worker that dies, or a cluster that goes away, gives an ``ok: False`` result too.
"""
from __future__ import annotations

import importlib
import logging
import os
import platform
import sys
import time
import traceback
from typing import Any, Callable, Iterator

from robomould.scenario.errors import UserError

__all__ = ["THREAD_ENV", "Runner", "call_in_worker", "set_threads", "threads_per_task", "drop_fmu_resource_paths", "resolve"]

THREAD_ENV = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def set_threads(n: int) -> None:
    """Use ``n`` threads in this process: numba's current count (capped at the
    NUMBA_NUM_THREADS it started with) and the BLAS variables for libraries loaded later.
    NUMBA_NUM_THREADS itself is left alone: numba reads it again when it reloads its
    configuration and refuses a value other than the one its thread pool started with."""
    for var in THREAD_ENV:
        if var != "NUMBA_NUM_THREADS":
            os.environ[var] = str(n)
    import numba
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))


def threads_per_task(n_workers: int | None, local: bool = True) -> int:
    """The default numba threads of each task: the cores this process may use divided among
    ``n_workers`` local workers (None: one worker per core), at least 1; 1 on a remote scheduler
    or a given client, whose machines and worker counts this process does not know."""
    if not local:
        return 1
    from robomould.scenario.build import usable_cores
    cores = usable_cores()
    return max(1, cores // (n_workers or cores))


def drop_fmu_resource_paths() -> None:
    """Remove FMU resource folders from sys.path.  pythonfmu's host wrapper puts an FMU's
    ``resources/`` (which bundles a copy of pythonfmu without its binaries) at the front of
    sys.path when it loads the FMU, and a spawned worker inherits the parent's sys.path: the
    worker would then import that copy and build FMUs without binaries."""
    for p in list(sys.path):
        if p and os.path.isfile(os.path.join(p, "slavemodule.txt")):
            sys.path.remove(p)


def resolve(fn: Callable | str) -> Callable:
    """A callable, or ``"module:function"`` imported here (in the worker)."""
    if callable(fn):
        return fn
    mod, _, name = str(fn).partition(":")
    return getattr(importlib.import_module(mod), name)


def call_in_worker(fn: Callable | str, args: tuple = (), kwargs: dict | None = None, threads: int = 1) -> dict:
    """Run ``fn(*args, **kwargs)`` with ``threads`` numba threads (see the module doc); never raises
    except for KeyboardInterrupt / SystemExit."""
    from robomould.scenario.build import task_threads
    t0, c0 = time.perf_counter(), time.process_time()
    info: dict[str, Any] = {"host": platform.node(), "pid": os.getpid()}
    try:
        drop_fmu_resource_paths()
        set_threads(threads)
        # the task's budget, which a run's powder.threads = "auto" keeps to (scenario.build.dem_threads)
        with task_threads(threads):
            value = resolve(fn)(*args, **(kwargs or {}))
        import numba
        # cpu_s: the worker process's CPU time over the task (one task per worker process at a
        # time): the cost of the work itself, whatever else the machine was running
        return {"ok": True, "value": value, "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                "numba_threads": numba.get_num_threads(), **info}
    except BaseException as e:  # a task's failure must not take the worker or the study down
        if isinstance(e, (KeyboardInterrupt, SystemExit)):
            raise
        return {"ok": False, "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc(),
                "wall_s": time.perf_counter() - t0, **info}


class Runner:
    """Dask client for a study (module doc).  Use as a context manager: a cluster and client it
    started are closed on exit; a given ``client`` is left open."""

    def __init__(self, *, client=None, scheduler: str | None = None, n_workers: int | None = None,
                 threads: int | str | None = None, connect_timeout_s: float = 5.0, worker_wait_s: float = 60.0):
        if threads == "auto":  # a scenario's powder.threads
            threads = None
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
            raise UserError(f"--threads = {threads!r}: expected an integer >= 1")
        if n_workers is not None and (isinstance(n_workers, bool) or not isinstance(n_workers, int)
                                      or n_workers < 1):
            raise UserError(f"--workers = {n_workers!r}: expected an integer >= 1")
        if threads is None:
            threads = threads_per_task(n_workers, local=client is None and not scheduler)
        self.threads = threads
        self._cluster = None
        self._own = client is None
        self._tags: dict[str, Any] = {}
        self.client = client if client is not None else self._connect(scheduler, n_workers, connect_timeout_s,
                                                                      worker_wait_s)
        from distributed import as_completed
        self._pending = as_completed(loop=self.client.loop)

    def _connect(self, scheduler, n_workers, timeout_s, worker_wait_s):
        from distributed import Client, LocalCluster
        if scheduler:
            if "://" not in scheduler:
                raise UserError(f"--scheduler {scheduler!r}: expected an address like tcp://HOST:PORT")
            try:
                client = Client(scheduler, timeout=timeout_s)
            except (OSError, TimeoutError) as e:
                raise UserError(f"cannot reach the Dask scheduler at {scheduler} within {timeout_s:g} s ({e}); "
                                "start one with 'dask scheduler' and workers with 'dask worker ADDRESS "
                                "--nthreads 1'") from None
            try:
                client.wait_for_workers(1, timeout=worker_wait_s)
            except (OSError, TimeoutError):
                client.close()
                raise UserError(f"the Dask scheduler at {scheduler} has no worker after {worker_wait_s:g} s; start "
                                f"one with 'dask worker {scheduler} --nthreads 1'") from None
            return client
        from robomould.scenario.build import usable_cores
        n = n_workers or usable_cores()
        # numba reads NUMBA_NUM_THREADS once, at import: the worker's environment sets its ceiling
        env = {var: str(self.threads) for var in THREAD_ENV}
        self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                     silence_logs=logging.ERROR, env=env)
        return Client(self._cluster)

    @property
    def n_workers(self) -> int:
        """Workers the scheduler knows now (at least 1)."""
        return max(1, len(self.client.scheduler_info().get("workers", {})))

    def submit(self, tag: Any, fn: Callable | str, *args, key: str | None = None, **kwargs) -> None:
        """Schedule ``fn(*args, **kwargs)`` in a worker; its result comes back from
        :meth:`completed` with ``tag``.  ``key``: the Dask task name (unique per submission)."""
        fut = self.client.submit(call_in_worker, fn, args, kwargs, self.threads, key=key, pure=False)
        self._tags[fut.key] = tag
        self._pending.add(fut)

    def completed(self) -> Iterator[tuple[Any, dict]]:
        """(tag, result) of every submitted task as it finishes, until none is left (tasks
        submitted meanwhile included)."""
        for fut in self._pending:
            tag = self._tags.pop(fut.key)
            try:
                res = fut.result()
            except Exception as e:  # the worker died or the cluster went away
                res = {"ok": False, "error": f"{type(e).__name__}: {e}", "wall_s": float("nan"), "host": ""}
            fut.release()
            yield tag, res

    def close(self) -> None:
        if self._own:
            self.client.close()
            if self._cluster is not None:
                self._cluster.close()

    def __enter__(self) -> "Runner":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
