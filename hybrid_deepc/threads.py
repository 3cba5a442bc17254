"""BLAS on one thread for the library's small dense linear algebra.

Condensing a schedule and running a closed loop multiply matrices of a few
hundred rows. On several BLAS threads such products only contend (on a loaded
2-core machine one condensed DAPC schedule took 136 ms with OpenBLAS's two
threads against 30 ms with one), and the thread count changes how the sums
are split, so results differ in their last digits from one machine to the
next. :class:`single_blas_thread` limits BLAS to one thread for a block or a
function: :meth:`Condenser.condense <hybrid_deepc.compile.condensed.Condenser.condense>`
runs under it, and so does every ``hybrid-deepc`` command.

It uses threadpoolctl when installed (the ``pogox`` and ``sweep`` extras
bring it); the core does not need it, and without it the block runs on the
threads BLAS started with: set ``OPENBLAS_NUM_THREADS=1`` (OpenBLAS, the numpy
and scipy wheels) or ``MKL_NUM_THREADS=1`` (MKL), or ``OMP_NUM_THREADS=1`` for
both, before Python starts. The limit is process-wide, as BLAS's thread count
is, and only the main thread sets it: OpenBLAS ignores a count set from
another thread once the main thread has set one, so a block on another thread
(a schedule condensed in the background) changes nothing and runs on one
thread when the main thread is inside a block (as under every ``hybrid-deepc``
command). Blocks nest: the outermost sets the limit and restores the previous
counts, of the BLAS libraries loaded when it starts (numpy's and scipy's:
importing :mod:`hybrid_deepc` loads both; threadpoolctl looks for libraries
again when modules were imported since it last looked).

``single_blas_thread(openmp=True)`` puts OpenMP's thread pools (of the
libraries loaded when the block starts) on one thread as well: a sweep's
one-CPU cell runs under it, so that neither BLAS nor an OpenMP solver
spreads over the CPUs of the other cells. A block nested in another limits
what the outer one left unlimited (OpenMP inside a BLAS-only block) and
restores only that.
"""

from __future__ import annotations

import importlib.util
import sys
import threading
from contextlib import ContextDecorator
from types import TracebackType
from typing import Any

#: The blocks entered on the main thread, outermost first: the thread pools
#: (``"blas"``, ``"openmp"``) each put on one thread, and threadpoolctl's limit to restore.
_blocks: list[tuple[frozenset[str], Any]] = []
_controller: Any = None
_modules_seen = 0


def _blas_controller() -> Any:
    """The controller of the loaded BLAS and OpenMP libraries (threadpoolctl's), or None without it.

    Made on first use and made again when modules were imported since (they
    may have loaded another library); looking for libraries takes milliseconds.
    """
    global _controller, _modules_seen
    if len(sys.modules) != _modules_seen:
        _modules_seen = len(sys.modules)
        if importlib.util.find_spec("threadpoolctl") is not None:
            from threadpoolctl import ThreadpoolController

            _controller, _modules_seen = ThreadpoolController(), len(sys.modules)
    return _controller


class single_blas_thread(ContextDecorator):
    """BLAS on one thread inside the block (or the decorated function); see the module docstring.

    Parameters
    ----------
    openmp : bool, optional
        OpenMP's thread pools on one thread too (default False: BLAS only).

    Examples
    --------
    >>> from hybrid_deepc.threads import single_blas_thread
    >>> with single_blas_thread():
    ...     pass
    >>> with single_blas_thread(openmp=True):
    ...     pass
    """

    def __init__(self, openmp: bool = False) -> None:
        self.pools = frozenset({"blas", "openmp"} if openmp else {"blas"})

    def __enter__(self) -> single_blas_thread:
        if threading.current_thread() is threading.main_thread():
            limited = frozenset().union(*(pools for pools, _ in _blocks))
            added = self.pools - limited
            controller = _blas_controller() if added else None
            limit = None
            if controller is not None:
                limit = controller.limit(limits=dict.fromkeys(sorted(added), 1))
            _blocks.append((added, limit))
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if threading.current_thread() is threading.main_thread():
            _, limit = _blocks.pop()
            if limit is not None:
                limit.restore_original_limits()
