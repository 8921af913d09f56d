"""BLAS and OpenMP threads during a calibration: one, restored on return.

A calibration's dense algebra is small (6x6 to a few hundred square), and OpenBLAS's worker
threads cost more to wake than such products take: measured at N = 100 (AX=YB, default
call) 90 ms of CPU with the default two threads against 44 ms with one, for the same wall
time, and far longer walls when the other cores are busy.  Every public call is wrapped in
:func:`blas_limited`: the BLAS and OpenMP libraries loaded in the process (numpy's and
scipy's OpenBLAS, MKL, libgomp, ...; found by threadpoolctl) run single-threaded for the call
and get their own thread counts back afterwards.  Nested calls enter the limit once.  Work that should use
several cores (fleets, Monte Carlo studies) runs one process per core (axbycz.fleet.executors).

Each calling thread enters its own limit: numpy's and scipy's OpenBLAS (0.3.31 here) keep the
thread count per calling thread (a limit set in one Python thread does not show in another: measured
with threadpoolctl), so calls in several threads each limit and restore their own.  A library
with one process-wide count (some MKL or older OpenBLAS builds) can be left at the limit by two
threads' overlapping calls; run such work one process per core.
"""
from __future__ import annotations

import functools
import threading
from typing import Any, Callable, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

BLAS_THREADS: int | None = 1
"""Threads each BLAS or OpenMP library may use inside a public call (None: leave them as they
are; the benchmarks compare)."""

_state = threading.local()
_controller: Any = None


def _blas_controller() -> Any:
    """threadpoolctl's view of the loaded libraries, made once (a scan of the process's shared
    libraries costs ~3 ms; entering a limit with it ~0.05 ms)."""
    global _controller
    if _controller is None:
        from threadpoolctl import ThreadpoolController
        _controller = ThreadpoolController()
    return _controller


def blas_limited(func: F) -> F:
    """``func`` with the BLAS and OpenMP libraries at :data:`BLAS_THREADS` threads while it runs
    (the outermost of nested wrapped calls sets and restores the limit)."""
    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if getattr(_state, "depth", 0):
            return func(*args, **kwargs)
        _state.depth = 1
        try:
            with _blas_controller().limit(limits=BLAS_THREADS):
                return func(*args, **kwargs)
        finally:
            _state.depth = 0
    return wrapper  # type: ignore[return-value]
