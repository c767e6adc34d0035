"""Where the work runs: in this process (``jobs=1``), a process pool, or a
Dask distributed cluster.  Three thin adapters with one interface
(``submit``, ``wait_first``, ``close``, ``workers``); the scheduling itself
is the standard library's or Dask's - cyclerkit keeps no task queue of its own.
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
from typing import Any, Callable

from ..errors import UsageError


def default_jobs() -> int:
    """Cores this process may use."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # not Linux
        return max(os.cpu_count() or 1, 1)


#: Modules the process-pool's fork server imports before forking workers.
PRELOAD = ("cyclerkit.archive.work", "cyclerkit.parsers", "cyclerkit.parsers.parquet",
           "cyclerkit.characterisation.cycles")


class SerialExecutor:
    """Runs each task when it is submitted (``--jobs 1``: no extra process)."""

    workers = 1
    name = "this process"

    def submit(self, fn: Callable, *args: Any, **kwargs: Any) -> cf.Future:
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as exc:  # noqa: BLE001 - handed to the caller through the future
            fut.set_exception(exc)
        return fut

    def wait_first(self, futures):
        return set(futures), set()

    def close(self, cancel: bool = False) -> None:
        pass


class PoolExecutor:
    """A :class:`concurrent.futures.ProcessPoolExecutor` of *jobs* worker processes.

    Workers start with ``forkserver`` where available (forking a parent that
    runs a progress-bar thread can deadlock); the fork server imports the
    readers once (:data:`PRELOAD`), so a new worker does not spend seconds
    importing pandas, pyarrow and the parsers again.
    """

    def __init__(self, jobs: int) -> None:
        self.workers = jobs
        self.name = f"{jobs} worker processes"
        self._start()

    def _start(self) -> None:
        methods = multiprocessing.get_all_start_methods()
        ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods else None)
        if ctx.get_start_method() == "forkserver":
            ctx.set_forkserver_preload(list(PRELOAD))
        self._pool = cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx)

    def submit(self, fn: Callable, *args: Any, **kwargs: Any) -> cf.Future:
        return self._pool.submit(fn, *args, **kwargs)

    def wait_first(self, futures):
        done, pending = cf.wait(futures, return_when=cf.FIRST_COMPLETED)
        return done, pending

    def restart(self) -> None:
        """A worker died (killed, out of memory): the pool is broken; start a new one."""
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._start()

    def close(self, cancel: bool = False) -> None:
        self._pool.shutdown(wait=not cancel, cancel_futures=cancel)


class DaskExecutor:
    """Tasks on a Dask distributed cluster: ``tcp://HOST:PORT`` of a running
    ``dask scheduler``, or ``"local"`` for a :class:`distributed.LocalCluster`
    of *jobs* single-threaded worker processes on this machine."""

    def __init__(self, scheduler: str, jobs: int) -> None:
        try:
            import distributed
        except ImportError:
            raise UsageError("--scheduler needs Dask distributed: pip install 'cyclerkit[batch]' "
                             "(or 'dask[distributed]')") from None
        self._distributed = distributed
        self._cluster = None
        try:
            if scheduler == "local":
                self._cluster = distributed.LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                                         dashboard_address=None)
                self._client = distributed.Client(self._cluster)
            else:
                self._client = distributed.Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise UsageError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({exc}); start one with "
                             "'dask scheduler' and workers with 'dask worker tcp://HOST:PORT'") from None
        info = self._client.scheduler_info()
        n = sum(w.get("nthreads", 1) for w in info.get("workers", {}).values())
        self.workers = max(n, 1)
        self.name = f"Dask cluster {self._client.scheduler.address} ({self.workers} worker threads)"

    def submit(self, fn: Callable, *args: Any, **kwargs: Any):
        return self._client.submit(fn, *args, pure=False, **kwargs)

    def wait_first(self, futures):
        res = self._distributed.wait(list(futures), return_when="FIRST_COMPLETED")
        return set(res.done), set(res.not_done)

    def close(self, cancel: bool = False) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_executor(jobs: int | None, scheduler: str | None):
    """The executor for ``--jobs`` / ``--scheduler``."""
    if jobs is not None and jobs < 1:
        raise UsageError(f"--jobs must be at least 1 (got {jobs})")
    n = jobs or default_jobs()
    if scheduler:
        if scheduler != "local" and "://" not in scheduler:
            raise UsageError(f"--scheduler {scheduler!r}: expected tcp://HOST:PORT or 'local'")
        return DaskExecutor(scheduler, n)
    return SerialExecutor() if n == 1 else PoolExecutor(n)


__all__ = ["make_executor", "default_jobs", "SerialExecutor", "PoolExecutor", "DaskExecutor"]
