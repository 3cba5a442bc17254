"""BLAS on one thread: single_blas_thread with threadpoolctl, and without it."""

from __future__ import annotations

import threading

import pytest

from hybrid_deepc.threads import single_blas_thread
from tests.core.test_extras import run_without


def blas_threads() -> set[int]:
    """The thread counts of the BLAS libraries loaded in this process."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    return {info["num_threads"] for info in threadpoolctl.threadpool_info()}


@pytest.fixture
def two_blas_threads() -> object:
    """BLAS on two threads around the test (what a 2-core machine starts with)."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas") as limits:
        yield limits


@pytest.mark.usefixtures("two_blas_threads")
def test_blas_runs_on_one_thread_inside_and_as_before_after() -> None:
    assert blas_threads() == {2}
    with single_blas_thread():
        assert blas_threads() == {1}
        with single_blas_thread():
            assert blas_threads() == {1}
        assert blas_threads() == {1}
    assert blas_threads() == {2}

    @single_blas_thread()
    def inside() -> set[int]:
        return blas_threads()

    assert inside() == {1} and blas_threads() == {2}


@pytest.mark.usefixtures("two_blas_threads")
def test_a_block_on_another_thread_runs_under_the_main_threads_limit_and_changes_nothing() -> None:
    entered, leave = threading.Event(), threading.Event()
    seen: list[set[int]] = []

    def background() -> None:  # a schedule condensed in the background during a loop
        with single_blas_thread():
            seen.append(blas_threads())
            entered.set()
            assert leave.wait(60)
        seen.append(blas_threads())

    with single_blas_thread():
        worker = threading.Thread(target=background)
        worker.start()
        try:
            assert entered.wait(60)
        finally:
            leave.set()
            worker.join(60)
        inside = blas_threads()
    assert (seen, inside) == ([{1}, {1}], {1})
    assert blas_threads() == {2}
    alone: list[set[int]] = []
    worker = threading.Thread(target=lambda: alone.append(inside_a_block()))
    worker.start()
    worker.join(60)
    assert alone == [{2}] and blas_threads() == {2}


def inside_a_block() -> set[int]:
    """The BLAS thread counts seen inside a block."""
    with single_blas_thread():
        return blas_threads()


@pytest.mark.core
def test_without_threadpoolctl_the_block_runs_on_the_threads_blas_started_with() -> None:
    result = run_without(
        ["threadpoolctl"],
        "from hybrid_deepc.threads import single_blas_thread\n"
        "with single_blas_thread():\n    print('ran')\n",
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ran"
