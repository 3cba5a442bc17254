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
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from hybrid_deepc.arrays import FloatArray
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
        return self is SolveStatus.SOLVED


@dataclass
class QPSolution:
    """Result of one backend solve.

    Attributes
    ----------
    status : SolveStatus
    x : numpy.ndarray or None, shape (n,)
        Primal solution; ``None`` unless ``status.found``.
    y : numpy.ndarray or None, shape (m,)
        Multipliers of the rows of ``A`` (OSQP sign convention: positive on an
        active upper bound); ``None`` when unavailable or not found.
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
    """

    status: SolveStatus
    x: FloatArray | None
    y: FloatArray | None
    objective: float
    iterations: int
    solver_time: float
    info: dict[str, Any] = field(default_factory=dict)
    call_time: float = float("nan")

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
