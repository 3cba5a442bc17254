"""What a backend returns (:class:`QPSolution`, :class:`SolveStatus`) and :class:`BackendError`.

A backend never raises on a failed or infeasible solve: it returns a
:class:`QPSolution` whose ``status`` says what happened and whose ``x`` is
``None`` unless a solution was found. :class:`BackendError` is for malformed
input, unknown names and settings (:mod:`.checks`).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from enum import StrEnum
from typing import Any

from hybrid_deepc.arrays import FloatArray, IntArray
from hybrid_deepc.errors import HybridDeepcError


class BackendError(HybridDeepcError, ValueError):
    """A backend was given malformed data or an unknown solver name or setting."""


class SolveStatus(StrEnum):
    """Outcome of one solve, common to every backend."""

    SOLVED = "solved"
    SOLVED_INACCURATE = "solved_inaccurate"
    PRIMAL_INFEASIBLE = "primal_infeasible"
    DUAL_INFEASIBLE = "dual_infeasible"
    MAX_ITERATIONS = "max_iterations"
    TIME_LIMIT = "time_limit"
    NUMERICAL_ERROR = "numerical_error"
    SOLVER_ERROR = "solver_error"

    @property
    def found(self) -> bool:
        """True when the solver returned a solution it reports as optimal."""
        return self in FOUND


#: The statuses whose solve returned a solution (:attr:`SolveStatus.found`).
FOUND = frozenset({SolveStatus.SOLVED})


class QPSolution:
    """Result of one backend solve.

    Attributes
    ----------
    status : SolveStatus
    objective : float
        ``1/2 x'Px + q'x`` at ``x`` (NaN when not found).
    iterations : int
        Solver iterations (-1 when the solver does not report them).
    solver_time : float
        The solver's own reported time for this solve (s), NaN if not reported.
    info : dict
        Solver-specific extras (raw status string, residuals, ...).
    call_time : float
        Wall time (s) spent inside the solver library's own calls for the last
        :meth:`~hybrid_deepc.backends.QPBackend.update` before this solve (if
        any since the previous solve) and this solve, measured around those
        calls by the backend (NaN until
        :meth:`~hybrid_deepc.backends.QPBackend.solve` sets it). Earlier
        updates without a solve,
        such as those that prepare schedules, do not count.
        ``solver_time`` is what the solver reports for its solve; ``call_time``
        adds the update and the crossing into the library (argument
        conversion, result objects).

    found : bool
        ``status.found`` and ``x`` given: a solution to read.
    native_x : numpy.ndarray or None
        ``x`` as the solver gave it, in its own variable order when
        ``x_index`` is given (the QP's ``x`` is ``native_x[x_index]``).
    x_index : numpy.ndarray of int or None
        See ``native_x``; None when the solver gave ``x`` in the QP's order.

    A backend that solves in its own variable and row order may hand ``x``
    and ``y`` over in that order (``x_index``, ``y_order``): each is put in
    the QP's order when first read (``native_x`` stays as given).

    Parameters
    ----------
    x_index : numpy.ndarray of int, optional
        The QP's ``x`` is ``x[x_index]``.
    y_order : tuple (index, scale), optional
        The QP's ``y`` is ``(y * scale)[index]``.
    """

    __slots__ = (
        "_x",
        "_y",
        "_y_order",
        "call_time",
        "found",
        "info",
        "iterations",
        "native_x",
        "objective",
        "solver_time",
        "status",
        "x_index",
    )

    def __init__(
        self,
        status: SolveStatus,
        x: FloatArray | None,
        y: FloatArray | None,
        objective: float,
        iterations: int,
        solver_time: float,
        info: dict[str, Any] | None = None,
        call_time: float = float("nan"),
        x_index: IntArray | None = None,
        y_order: tuple[IntArray, FloatArray] | None = None,
    ) -> None:
        self.status = status
        self.native_x, self.x_index = x, x_index
        self._x = x if x_index is None else None
        self._y, self._y_order = y, y_order
        self.found = x is not None and status in FOUND
        self.objective = objective
        self.iterations = iterations
        self.solver_time = solver_time
        self.info = {} if info is None else info
        self.call_time = call_time

    @property
    def x(self) -> FloatArray | None:
        """Primal solution, shape ``(n,)``; ``None`` unless ``status.found``."""
        if self._x is None and self.native_x is not None and self.x_index is not None:
            self._x = self.native_x.take(self.x_index)
        return self._x

    @property
    def y(self) -> FloatArray | None:
        """Multipliers of the rows of ``A``, shape ``(m,)``; ``None`` when unavailable or not found.

        OSQP's sign convention: positive on an active upper bound.
        """
        if self._y_order is not None:
            if self._y is not None:
                index, scale = self._y_order
                self._y = (self._y * scale).take(index)
            self._y_order = None
        return self._y

    def __repr__(self) -> str:
        return (
            f"QPSolution(status={self.status!r}, objective={self.objective!r}, "
            f"iterations={self.iterations!r}, solver_time={self.solver_time!r})"
        )

    @classmethod
    def failed(
        cls, status: SolveStatus, iterations: int = -1, solver_time: float = float("nan"), **info
    ) -> QPSolution:
        """A result without a solution."""
        return cls(status, None, None, float("nan"), iterations, solver_time, dict(info))


@contextmanager
def collected_warnings() -> Iterator[list[str]]:
    """Record the warnings raised inside the block instead of emitting them.

    Yields the list that receives their messages when the block ends (for
    ``info["warnings"]``: a control loop should not print every step).
    """
    messages: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield messages
    messages.extend(str(warning.message) for warning in caught)
