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
"""

from __future__ import annotations

import importlib.util
import sys
import threading
from contextlib import ContextDecorator
from types import TracebackType
from typing import Any

_depth = 0
_limit: Any = None
_controller: Any = None
_modules_seen = 0


def _blas_controller() -> Any:
    """The controller of the loaded BLAS libraries (threadpoolctl's), or None without it.

    Made on first use and made again when modules were imported since (they
    may have loaded another BLAS); looking for libraries takes milliseconds.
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

    Examples
    --------
    >>> from hybrid_deepc.threads import single_blas_thread
    >>> with single_blas_thread():
    ...     pass
    """

    def __enter__(self) -> single_blas_thread:
        global _depth, _limit
        if threading.current_thread() is threading.main_thread():
            if _depth == 0:
                controller = _blas_controller()
                _limit = None if controller is None else controller.limit(limits=1, user_api="blas")
            _depth += 1
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        global _depth, _limit
        if threading.current_thread() is threading.main_thread():
            _depth -= 1
            if _depth == 0 and _limit is not None:
                _limit.restore_original_limits()
                _limit = None
