"""BLAS on one thread: single_blas_thread with threadpoolctl, and without it."""

from __future__ import annotations

import ctypes.util
import threading

import pytest

from hybrid_deepc import threads
from hybrid_deepc.threads import single_blas_thread
from tests.core.test_extras import run_without


def blas_threads() -> dict[str, int]:
    """The thread count of each BLAS library loaded in this process, by file."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    return {
        info["filepath"]: info["num_threads"]
        for info in threadpoolctl.threadpool_info()
        if info["user_api"] == "blas"
    }


def one_thread(counts: dict[str, int]) -> bool:
    """Whether every BLAS library runs on one thread."""
    return bool(counts) and set(counts.values()) == {1}


@pytest.fixture
def two_blas_threads() -> dict[str, int]:
    """BLAS on two threads around the test (what a 2-core machine starts with): the counts."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
        counts = blas_threads()
        assert 2 in counts.values()  # a single-threaded build may stay at 1
        yield counts


def test_blas_runs_on_one_thread_inside_and_as_before_after(
    two_blas_threads: dict[str, int],
) -> None:
    with single_blas_thread():
        assert one_thread(blas_threads())
        with single_blas_thread():
            assert one_thread(blas_threads())
        assert one_thread(blas_threads())
    assert blas_threads() == two_blas_threads

    @single_blas_thread()
    def inside() -> dict[str, int]:
        return blas_threads()

    assert one_thread(inside()) and blas_threads() == two_blas_threads


def test_a_block_on_another_thread_runs_under_the_main_threads_limit_and_changes_nothing(
    two_blas_threads: dict[str, int],
) -> None:
    entered, leave = threading.Event(), threading.Event()
    seen: list[dict[str, int]] = []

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
    assert all(map(one_thread, [*seen, inside])) and len(seen) == 2
    assert blas_threads() == two_blas_threads
    alone: list[dict[str, int]] = []
    worker = threading.Thread(target=lambda: alone.append(inside_a_block()))
    worker.start()
    worker.join(60)
    assert alone == [two_blas_threads] and blas_threads() == two_blas_threads


def inside_a_block() -> dict[str, int]:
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


def pool_threads() -> dict[tuple[str, str], int]:
    """The thread count of each BLAS and OpenMP library loaded, by (kind, file)."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    return {
        (info["user_api"], info["filepath"]): info["num_threads"]
        for info in threadpoolctl.threadpool_info()
    }


@pytest.fixture
def two_threads_everywhere(monkeypatch: pytest.MonkeyPatch) -> dict[tuple[str, str], int]:
    """An OpenMP runtime loaded, it and BLAS on two threads around the test: the counts."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    name = ctypes.util.find_library("gomp")
    if name is None:
        pytest.skip("no OpenMP runtime (libgomp) on this machine")
    ctypes.CDLL(name)
    # a library loaded without an import: have the block look for libraries again
    monkeypatch.setattr(threads, "_modules_seen", -1)
    with threadpoolctl.threadpool_limits(limits=2):
        counts = pool_threads()
        assert {2} == {n for (kind, _), n in counts.items() if kind == "openmp"}
        yield counts


def test_openmp_goes_on_one_thread_with_the_option_only(
    two_threads_everywhere: dict[tuple[str, str], int],
) -> None:
    def kinds(counts: dict[tuple[str, str], int]) -> dict[str, set[int]]:
        return {
            kind: {n for (k, _), n in counts.items() if k == kind} for kind in ("blas", "openmp")
        }

    with single_blas_thread():
        assert kinds(pool_threads()) == {"blas": {1}, "openmp": {2}}
        with single_blas_thread(openmp=True):  # adds OpenMP to the outer block's BLAS
            assert kinds(pool_threads()) == {"blas": {1}, "openmp": {1}}
        assert kinds(pool_threads()) == {"blas": {1}, "openmp": {2}}
    assert pool_threads() == two_threads_everywhere
    with single_blas_thread(openmp=True):
        assert kinds(pool_threads()) == {"blas": {1}, "openmp": {1}}
        with single_blas_thread():
            assert kinds(pool_threads()) == {"blas": {1}, "openmp": {1}}
        assert kinds(pool_threads()) == {"blas": {1}, "openmp": {1}}
    assert pool_threads() == two_threads_everywhere
