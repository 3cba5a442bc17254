"""The common interface of the QP solver backends.

Every backend solves

    minimize    1/2 x' P x + q' x
    subject to  l <= A x <= u

with ``P`` symmetric positive semi-definite (given in full, both triangles),
``l[i] == u[i]`` for equality rows and ``-inf``/``+inf`` for absent bounds. A row
with ``l = -inf`` and ``u = +inf`` is *free* (how mode-conditional constraints
are switched off, DESIGN.md). Matrices are set once by :meth:`QPBackend.setup`;
each control step only calls :meth:`QPBackend.update` with new vectors and then
:meth:`QPBackend.solve`.

A backend never raises on a failed or infeasible solve: :meth:`QPBackend.solve`
returns a :class:`QPSolution` whose ``status`` says what happened and whose
``x`` is ``None`` unless a solution was found. It never labels stale numbers as
a solution. Input that would make a solver misbehave (NaN, inf where it is not
allowed, wrong shapes) raises :class:`BackendError` before reaching the solver.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from hybrid_deepc.errors import HybridDeepcError

FloatArray = NDArray[np.float64]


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
    """

    status: SolveStatus
    x: FloatArray | None
    y: FloatArray | None
    objective: float
    iterations: int
    solver_time: float
    info: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def failed(
        cls, status: SolveStatus, iterations: int = -1, solver_time: float = float("nan"), **info
    ) -> QPSolution:
        """A result without a solution."""
        return cls(status, None, None, float("nan"), iterations, solver_time, dict(info))


def check_matrix(
    name: str, matrix: sp.spmatrix | FloatArray, shape: tuple[int, int]
) -> sp.csc_matrix:
    """Validate a matrix (shape, finiteness) and return it as CSC."""
    csc = sp.csc_matrix(matrix, dtype=float)
    if csc.shape != shape:
        raise BackendError(f"matrix '{name}' must be shaped {shape}, got {csc.shape}")
    if not np.isfinite(csc.data).all():
        index = int(np.flatnonzero(~np.isfinite(csc.data))[0])
        raise BackendError(f"matrix '{name}' has a non-finite entry (stored entry {index})")
    return csc


def check_vectors(
    q: FloatArray, l: FloatArray, u: FloatArray, n: int, m: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Validate ``q`` (finite, length n) and ``l, u`` (length m, no NaN, l <= u, no +inf lower)."""
    q = np.asarray(q, dtype=float)
    l = np.asarray(l, dtype=float)
    u = np.asarray(u, dtype=float)
    for name, vector, size in (("q", q, n), ("l", l, m), ("u", u, m)):
        if vector.shape != (size,):
            raise BackendError(f"vector '{name}' must be shaped ({size},), got {vector.shape}")
    if not np.isfinite(q).all():
        raise BackendError(
            f"vector 'q' has a non-finite entry at index {int(np.flatnonzero(~np.isfinite(q))[0])}"
        )
    for name, vector in (("l", l), ("u", u)):
        if np.isnan(vector).any():
            raise BackendError(
                f"vector '{name}' has NaN at index {int(np.flatnonzero(np.isnan(vector))[0])}"
            )
    if (l == np.inf).any() or (u == -np.inf).any():
        raise BackendError("bounds must satisfy l < +inf and u > -inf")
    bad = np.flatnonzero(l > u)
    if bad.size:
        raise BackendError(
            f"lower bound above upper bound at row {int(bad[0])}: {l[bad[0]]} > {u[bad[0]]}"
        )
    return q, l, u


class QPBackend(ABC):
    """One QP solver behind the common interface.

    Parameters
    ----------
    **settings
        Passed through to the solver (names as the solver spells them).

    Attributes
    ----------
    name : str
        Backend name as accepted by :func:`hybrid_deepc.backends.make_backend`.
    setup_calls : int
        How many times the underlying solver was set up (factorisation, problem
        construction). Updates of vectors never increase it for backends with a
        native update path.
    """

    name: str = ""

    def __init__(self, **settings: Any) -> None:
        self.settings = dict(settings)
        self.setup_calls = 0
        self.n = 0
        self.m = 0

    @abstractmethod
    def setup(
        self, P: sp.spmatrix, q: FloatArray, A: sp.spmatrix, l: FloatArray, u: FloatArray
    ) -> None:
        """Set up the problem; the sparsity of ``P`` and ``A`` is fixed from here on."""

    @abstractmethod
    def update(self, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        """Replace the vectors ``q``, ``l``, ``u`` (same sizes as at setup)."""

    @abstractmethod
    def solve(self, x0: FloatArray | None = None, y0: FloatArray | None = None) -> QPSolution:
        """Solve; ``x0``/``y0`` are warm starts for backends that use them."""
