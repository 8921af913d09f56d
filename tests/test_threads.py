"""BLAS threads inside a public call: capped while it runs, restored after, also on an error."""
import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

import axbycz
from axbycz.engine import threads


def _blas_threads() -> list:
    return [d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"]


def test_capped_inside_and_restored_after():
    if not _blas_threads():
        pytest.skip("no BLAS library found by threadpoolctl")
    seen = []

    @threads.blas_limited
    def inner():
        seen.append(_blas_threads())
        return 7

    with threadpool_limits(2, user_api="blas"):
        before = _blas_threads()
        assert inner() == 7
        assert _blas_threads() == before
    assert seen == [[threads.BLAS_THREADS] * len(before)]


def test_restored_after_a_refusal():
    if not _blas_threads():
        pytest.skip("no BLAS library found by threadpoolctl")
    with threadpool_limits(2, user_api="blas"):
        before = _blas_threads()
        with pytest.raises(ValueError):
            axbycz.calibrate_axyb(np.stack([np.eye(4)] * 3), np.stack([np.eye(4)] * 2))
        assert _blas_threads() == before


def test_a_nested_call_keeps_the_outer_limit():
    if not _blas_threads():
        pytest.skip("no BLAS library found by threadpoolctl")
    seen = []

    @threads.blas_limited
    def outer():
        inner()
        seen.append(_blas_threads())            # the inner call's return restored nothing

    @threads.blas_limited
    def inner():
        seen.append(_blas_threads())

    with threadpool_limits(2, user_api="blas"):
        before = _blas_threads()
        outer()
        assert _blas_threads() == before
    assert seen == [[threads.BLAS_THREADS] * len(before)] * 2


def test_a_call_in_another_thread_is_limited_there_and_restored():
    """A wrapped call in a worker thread runs capped in that thread and restores its counts."""
    import threading
    if not _blas_threads():
        pytest.skip("no BLAS library found by threadpoolctl")
    seen = []

    @threads.blas_limited
    def work():
        seen.append(_blas_threads())

    def run():
        with threadpool_limits(2, user_api="blas"):
            before = _blas_threads()
            work()
            seen.append(_blas_threads() == before)

    t = threading.Thread(target=run)
    t.start()
    t.join()
    assert seen[0] == [threads.BLAS_THREADS] * len(seen[0]) and seen[1] is True
