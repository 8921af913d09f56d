"""Running independent tasks on one machine's processes or on a Dask cluster, results in input
order (the same results whatever the executor: each task is seeded by its own arguments)."""
from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Sequence

__all__ = ["EXECUTORS", "map_tasks"]

EXECUTORS = ("processes", "dask")


def map_tasks(fn: Callable, args: Sequence, *, jobs: int | None = None, executor: str = "processes",
              scheduler: str | None = None, on_done: Callable[[int], None] | None = None) -> list:
    """``[fn(*a) for a in args]`` in parallel.  executor "processes": a process pool of ``jobs``
    workers (serial for 1); "dask": dask.distributed on ``scheduler`` (an address) or, without
    one, a LocalCluster of ``jobs`` single-threaded worker processes (extra ``dask``).
    ``on_done(index)`` is called as each task finishes."""
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    jobs = jobs or os.cpu_count() or 1
    results: dict = {}
    if executor == "processes":
        if jobs == 1 or len(args) <= 1:
            for i, a in enumerate(args):
                results[i] = fn(*a)
                if on_done:
                    on_done(i)
        else:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                futures = {pool.submit(fn, *a): i for i, a in enumerate(args)}
                for f in as_completed(futures):
                    results[futures[f]] = f.result()
                    if on_done:
                        on_done(futures[f])
        return [results[i] for i in range(len(args))]
    try:
        from dask.distributed import Client, LocalCluster
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise ValueError("executor 'dask' needs dask.distributed: pip install 'axbycz[dask]'") from None
    cluster = None if scheduler else LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                                   dashboard_address=None)
    client = Client(scheduler or cluster)
    try:
        submitted = [client.submit(fn, *a, pure=False) for a in args]
        index = {f.key: i for i, f in enumerate(submitted)}
        for f in dask_completed(submitted):
            results[index[f.key]] = f.result()
            if on_done:
                on_done(index[f.key])
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return [results[i] for i in range(len(args))]
