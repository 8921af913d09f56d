"""Running independent tasks on one machine's processes or on a Dask cluster, results in input
order (the same results whatever the executor: each task is seeded by its own arguments)."""
from __future__ import annotations

import multiprocessing
import os
import signal
import threading
from typing import Callable, Sequence

__all__ = ["EXECUTORS", "map_tasks", "TasksInterrupted"]

EXECUTORS = ("processes", "dask")


class TasksInterrupted(KeyboardInterrupt):
    """Ctrl-C during map_tasks: every worker stopped; ``done`` maps the index of each task that
    finished to its result."""

    def __init__(self, done: dict):
        super().__init__(f"interrupted after {len(done)} task(s)")
        self.done = dict(done)


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the parent, which stops them all at once (a worker that caught it
    itself would only end its current task and take the next)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _call(item):
    i, fn, a = item
    return i, fn(*a)


def map_tasks(fn: Callable, args: Sequence, *, jobs: int | None = None, executor: str = "processes",
              scheduler: str | None = None, on_done: Callable[[int], None] | None = None) -> list:
    """``[fn(*a) for a in args]`` in parallel.  executor "processes": a process pool of ``jobs``
    workers (serial for 1); "dask": dask.distributed on ``scheduler`` (an address) or, without
    one, a LocalCluster of ``jobs`` single-threaded worker processes (extra ``dask``).
    ``on_done(index)`` is called as each task finishes.  Ctrl-C stops every worker at once
    (process workers terminated, Dask tasks cancelled) and raises TasksInterrupted with the
    results that finished."""
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    jobs = jobs or os.cpu_count() or 1
    results: dict = {}
    if executor == "processes":
        if jobs == 1 or len(args) <= 1:
            try:
                for i, a in enumerate(args):
                    results[i] = fn(*a)
                    if on_done:
                        on_done(i)
            except KeyboardInterrupt:
                raise TasksInterrupted(results) from None
        else:
            pool = multiprocessing.get_context().Pool(min(jobs, len(args)), initializer=_ignore_sigint)
            try:
                for i, r in pool.imap_unordered(_call, [(i, fn, a) for i, a in enumerate(args)]):
                    results[i] = r
                    if on_done:
                        on_done(i)
            except KeyboardInterrupt:
                pool.terminate()                 # every worker stops now, mid-task
                pool.join()
                raise TasksInterrupted(results) from None
            except BaseException:
                pool.terminate()
                pool.join()
                raise
            pool.close()
            pool.join()
        return [results[i] for i in range(len(args))]
    try:
        from dask.distributed import Client, LocalCluster
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise ValueError("executor 'dask' needs dask.distributed: pip install 'axbycz[dask]'") from None
    # a LocalCluster may install its own Ctrl-C handler in this process: restore ours after it
    handler = signal.getsignal(signal.SIGINT)
    cluster = None if scheduler else LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                                   dashboard_address=None)
    client = Client(scheduler or cluster)
    submitted: list = []
    try:
        submitted = [client.submit(fn, *a, pure=False) for a in args]
        index = {f.key: i for i, f in enumerate(submitted)}
        for f in dask_completed(submitted):
            results[index[f.key]] = f.result()
            if on_done:
                on_done(index[f.key])
    except KeyboardInterrupt:
        client.cancel(submitted)
        raise TasksInterrupted(results) from None
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
        if threading.current_thread() is threading.main_thread() and handler is not None:
            signal.signal(signal.SIGINT, handler)
    return [results[i] for i in range(len(args))]
