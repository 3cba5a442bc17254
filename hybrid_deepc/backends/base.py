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

import time
import warnings
from abc import ABC, abstractmethod
from collections import OrderedDict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from enum import IntEnum, StrEnum
from typing import Any, ClassVar, Generic, Literal, TypeVar

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.errors import HybridDeepcError
from hybrid_deepc.numerics import all_finite, evaluation_copy

Result = TypeVar("Result")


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
        :meth:`QPBackend.update` before this solve (if any since the previous
        solve) and this solve, measured around those calls by the backend (NaN
        until :meth:`QPBackend.solve` sets it). Earlier updates without a solve,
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


def check_matrix(
    name: str, matrix: sp.spmatrix | sp.sparray | FloatArray, shape: tuple[int, int]
) -> sp.csc_matrix:
    """Validate a matrix (shape, finiteness) and return it as CSC with sorted indices.

    Parameters
    ----------
    name : str
        Name used in error messages (``"P"``, ``"A"``).
    matrix : scipy.sparse matrix or numpy.ndarray
        Dense or sparse input of any format.
    shape : tuple of int
        Required shape.

    Raises
    ------
    BackendError
        On a wrong shape or a NaN/inf entry (the message names row and column).
    """
    try:
        csc = sp.csc_matrix(matrix, dtype=float)
    except (TypeError, ValueError) as error:
        raise BackendError(f"matrix '{name}' cannot be read as a matrix: {error}") from error
    if csc.shape != shape:
        raise BackendError(f"matrix '{name}' must be shaped {shape}, got {csc.shape}")
    bad = np.flatnonzero(~np.isfinite(csc.data))
    if bad.size:
        coo = csc.tocoo()
        index = int(np.flatnonzero(~np.isfinite(coo.data))[0])
        raise BackendError(
            f"matrix '{name}' has a non-finite entry {coo.data[index]} "
            f"at row {int(coo.row[index])}, column {int(coo.col[index])}"
        )
    csc.sort_indices()
    return csc


def check_vectors(
    q: FloatArray, l: FloatArray, u: FloatArray, n: int, m: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Validate ``q`` (finite, length n) and ``l, u`` (length m, no NaN, l <= u, no +inf lower).

    The common case costs two reductions (``q @ q`` is finite, ``min(u - l) >= 0``
    which is NaN or negative on any bad bound); the exact checks and the error
    message only run when one of them fails. (A row with ``l = u = +inf`` or
    ``-inf`` makes numpy warn about ``inf - inf`` before the error is raised.)

    Raises
    ------
    BackendError
        Naming the vector and the first offending index.
    """
    q = np.asarray(q, dtype=float)
    l = np.asarray(l, dtype=float)
    u = np.asarray(u, dtype=float)
    if (
        q.shape != (n,)
        or l.shape != (m,)
        or u.shape != (m,)
        or not np.isfinite(q @ q)
        or (m and not (u - l).min() >= 0)
    ):
        _check_vectors_exactly(q, l, u, n, m)
    return q, l, u


def _check_vectors_exactly(q: FloatArray, l: FloatArray, u: FloatArray, n: int, m: int) -> None:
    """The checks of :func:`check_vectors` one by one; raise on the first that fails."""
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
    for name, vector, value in (("l", l, np.inf), ("u", u, -np.inf)):
        if (vector == value).any():
            index = int(np.flatnonzero(vector == value)[0])
            raise BackendError(f"vector '{name}' is {value} at index {index}")
    bad = np.flatnonzero(l > u)
    if bad.size:
        row = int(bad[0])
        raise BackendError(f"lower bound above upper bound at row {row}: {l[row]} > {u[row]}")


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


def check_warm_start(
    x0: FloatArray | None, y0: FloatArray | None, n: int, m: int
) -> tuple[FloatArray | None, FloatArray | None]:
    """Validate optional warm-start vectors (finite, shapes (n,) and (m,)).

    Raises
    ------
    BackendError
        Naming ``x0`` or ``y0``.
    """
    checked = []
    for name, vector, size in (("x0", x0, n), ("y0", y0, m)):
        if vector is not None:
            vector = np.asarray(vector, dtype=float)
            if vector.shape != (size,) or not np.isfinite(vector).all():
                raise BackendError(f"warm start '{name}' must be finite and shaped ({size},)")
        checked.append(vector)
    return checked[0], checked[1]


class RowType(IntEnum):
    """Type of one row of ``l <= A x <= u``, read off its bounds."""

    FREE = 0  # l = -inf, u = +inf: switched off
    LOWER = 1  # only l finite
    UPPER = 2  # only u finite
    RANGE = 3  # both finite, l < u
    EQUAL = 4  # l == u


def row_types(
    l: FloatArray, u: FloatArray, *, merge_inequalities: bool = False
) -> NDArray[np.int8]:
    """The :class:`RowType` of every row, shape (m,), dtype int8.

    Parameters
    ----------
    l, u : numpy.ndarray, shape (m,)
        Validated bounds (no NaN, ``l < +inf``, ``u > -inf``).
    merge_inequalities : bool
        Report every inequality row (lower, upper or range) as ``RANGE``, for
        solvers that take two-sided inequalities with infinite sides natively.
    """
    # In-place bit operations on the comparisons' own buffers (bool is one byte).
    if merge_inequalities:
        bounded = np.greater(l, -np.inf)
        bounded |= np.less(u, np.inf)
        types = bounded.view(np.int8)
        types *= np.int8(RowType.RANGE)
    else:
        types = np.less(u, np.inf).view(np.int8)
        types <<= 1  # UPPER = 2
        types |= np.greater(l, -np.inf).view(np.int8)  # LOWER = 1, RANGE = 3
    np.copyto(types, np.int8(RowType.EQUAL), where=l == u)
    return types


class StackedRows:
    """The rows of ``l <= A x <= u`` for one row-type pattern, as ``E x = b``, ``G x <= h``.

    For solvers whose problem structure depends on the row types (Clarabel's
    cones, CVXPY's constraints, qpsolvers' ``A``/``G``), the constraint block is
    ``S = [A_eq; -A_lower; A_upper]`` with right-hand side
    ``[l_eq; -l_lower; u_upper]``: its first ``n_eq`` rows are equalities, the
    others ``<=`` inequalities. Lower rows are lower-bounded and range rows,
    upper rows are upper-bounded and range rows; free rows are left out.

    Parameters
    ----------
    A : scipy.sparse.csc_matrix, shape (m, n)
    types : numpy.ndarray of int8, shape (m,)
        From :func:`row_types`.

    Attributes
    ----------
    matrix : scipy.sparse.csc_matrix, shape (k, n)
        ``S``.
    n_eq : int
        Number of equality rows at the top of ``matrix``.
    rhs : numpy.ndarray, shape (k,)
        Right-hand side, rewritten in place by :meth:`fill`.
    """

    def __init__(self, A: sp.csc_matrix, types: NDArray[np.int8]) -> None:
        csr = A.tocsr()
        self._eq = np.flatnonzero(types == RowType.EQUAL)
        self._lower = np.flatnonzero((types == RowType.LOWER) | (types == RowType.RANGE))
        self._upper = np.flatnonzero((types == RowType.UPPER) | (types == RowType.RANGE))
        self.n_eq = self._eq.size
        self._split = (self.n_eq, self.n_eq + self._lower.size)
        self.matrix = sp.vstack([csr[self._eq], -csr[self._lower], csr[self._upper]], format="csc")
        rows = np.concatenate((self._eq, self._lower, self._upper))
        signs = np.ones(rows.size)
        signs[self._split[0] : self._split[1]] = -1.0
        self._to_rows = sp.csr_matrix(
            (signs, (rows, np.arange(rows.size))), shape=(A.shape[0], rows.size)
        )
        self.rhs = np.empty(rows.size)

    def fill(self, l: FloatArray, u: FloatArray) -> FloatArray:
        """Write ``[l_eq; -l_lower; u_upper]`` into :attr:`rhs` and return it."""
        eq_end, lower_end = self._split
        np.take(l, self._eq, out=self.rhs[:eq_end])
        np.negative(l[self._lower], out=self.rhs[eq_end:lower_end])
        np.take(u, self._upper, out=self.rhs[lower_end:])
        return self.rhs

    def multipliers(self, z: FloatArray) -> FloatArray:
        """Row multipliers ``y``, shape (m,), from those of ``S``, shape (k,).

        ``P x + q + S' z = 0`` becomes ``P x + q + A' y = 0`` (OSQP convention:
        ``y > 0`` on an active upper bound, ``y < 0`` on an active lower one).
        """
        return self._to_rows @ z

    def block_multipliers(self, duals: list[FloatArray | None]) -> FloatArray | None:
        """Row multipliers from those of the non-empty blocks (equalities, then inequalities).

        ``None`` when the solver gave no multipliers for one of the blocks.
        """
        if any(dual is None for dual in duals):
            return None
        return self.multipliers(np.concatenate([np.zeros(0), *duals]))


Entry = TypeVar("Entry")


class PatternCache(Generic[Entry]):
    """Set-up solver instances keyed by an integer pattern, least recently used evicted.

    Backends key it by row-type pattern; :class:`~hybrid_deepc.control.MPCSolver`
    by encoded mode schedule (one condensation and backend each).

    A backend whose solver structure depends on the row types keeps one set-up
    instance per distinct pattern: revisiting a pattern re-uses its instance
    (vectors only), a new pattern costs one setup. At most ``capacity``
    instances are kept; beyond that the least recently used one is dropped and
    set up again if its pattern returns.

    Parameters
    ----------
    capacity : int
        Maximum number of patterns kept (at least 1).
    """

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise BackendError(
                f"cache capacity (max_patterns, max_cached_schedules) must be at least 1, "
                f"got {capacity}"
            )
        self.capacity = capacity
        self._entries: OrderedDict[bytes, Entry] = OrderedDict()

    def __len__(self) -> int:
        return len(self._entries)

    def values(self) -> list[Entry]:
        """Every instance kept, least recently used first."""
        return list(self._entries.values())

    def lookup(self, pattern: NDArray[np.integer]) -> Entry | None:
        """The instance set up for ``pattern``, or ``None``."""
        key = pattern.tobytes()
        entry = self._entries.get(key)
        if entry is not None:
            self._entries.move_to_end(key)
        return entry

    def store(self, pattern: NDArray[np.integer], entry: Entry) -> Entry:
        """Keep ``entry`` for ``pattern`` (evicting the oldest beyond capacity) and return it."""
        self._entries[pattern.tobytes()] = entry
        if len(self._entries) > self.capacity:
            self._entries.popitem(last=False)
        return entry

    def clear(self) -> None:
        """Forget every instance (on a new :meth:`QPBackend.setup`)."""
        self._entries.clear()


class QPBackend(ABC):
    """One QP solver behind the common interface.

    :meth:`setup` and :meth:`update` validate their input here (shapes, NaN/inf,
    ``l <= u``; matrices only at setup) and hand it to the solver-specific
    ``_setup`` / ``_update``; :meth:`solve` checks the warm starts and calls
    ``_solve``. Backends make every call into the solver library of an update
    or a solve through :meth:`_call`, which times it (``QPSolution.call_time``).

    Parameters
    ----------
    **settings
        Passed through to the solver (names as the solver spells them).

    Attributes
    ----------
    name : str
        Backend name as accepted by :func:`hybrid_deepc.backends.make_backend`.
    form : {"sparse", "dense"}
        Matrix form the solver works with (inputs of either form are converted).
    setup_calls : int
        How many times the underlying solver was set up (factorisation, problem
        construction). Updates of vectors never increase it for backends with a
        native update path.
    P : scipy.sparse.csc_matrix, shape (n, n)
        The cost matrix of the last setup (both triangles).
    """

    name: str = ""
    form: Literal["sparse", "dense"] = "sparse"
    _P_product: sp.spmatrix | FloatArray  # P in the faster form for products (set by setup)

    def __init__(self, **settings: Any) -> None:
        self.settings = dict(settings)
        self.setup_calls = 0
        self.n = 0
        self.m = 0
        self.P: sp.csc_matrix | None = None
        self._q = np.empty(0)
        self._call_s = 0.0

    def setup(
        self,
        P: sp.spmatrix | FloatArray,
        q: FloatArray,
        A: sp.spmatrix | FloatArray,
        l: FloatArray,
        u: FloatArray,
    ) -> None:
        """Set up the problem; the sparsity of ``P`` and ``A`` is fixed from here on.

        Parameters
        ----------
        P : sparse or dense, shape (n, n)
            Symmetric positive semi-definite cost matrix, both triangles.
        q : numpy.ndarray, shape (n,)
        A : sparse or dense, shape (m, n)
        l, u : numpy.ndarray, shape (m,)
            Bounds, ``-inf``/``+inf`` where absent.

        Raises
        ------
        BackendError
            On malformed input or settings the solver rejects.
        """
        n = np.shape(P)[0]
        P = check_matrix("P", P, (n, n))
        asymmetry = abs(P - P.T)
        if asymmetry.nnz and asymmetry.max() > 1e-10 * max(1.0, abs(P).max()):
            raise BackendError("matrix 'P' must be symmetric (give both triangles)")
        A = check_matrix("A", A, (np.shape(A)[0], n))
        q, l, u = check_vectors(q, l, u, n, A.shape[0])
        self.n, self.m = n, A.shape[0]
        self.P = None  # until the solver accepted the problem
        self._q = q.copy()
        self._setup(P, self._q, A, l, u)
        self.P = P
        self._P_product = evaluation_copy(P)
        self._call_s = 0.0

    def update(self, q: FloatArray, l: FloatArray, u: FloatArray, validate: bool = True) -> None:
        """Replace the vectors ``q``, ``l``, ``u`` (same sizes as at setup).

        Parameters
        ----------
        q : numpy.ndarray, shape (n,)
        l, u : numpy.ndarray, shape (m,)
        validate : bool
            Check the vectors first (:func:`check_vectors`). ``False`` is for
            callers that guarantee what the checks ensure: float arrays of the
            setup's sizes, ``q`` finite, no NaN, ``l <= u``, no ``+inf`` lower or
            ``-inf`` upper bound (:class:`~hybrid_deepc.control.MPCSolver`,
            whose vectors come from a checked map of a checked parameter vector).

        Raises
        ------
        BackendError
            Before setup, or on malformed vectors (the backend is left unchanged).
        """
        if self.P is None:
            raise BackendError(f"backend '{self.name}': call setup() before update()")
        if validate:
            q, l, u = check_vectors(q, l, u, self.n, self.m)
        np.copyto(self._q, q)
        self._call_s = 0.0  # call_time: the last update before a solve, and the solve
        self._update(self._q, l, u)

    def _call(self, function: Callable[..., Result], *args: Any, **kwargs: Any) -> Result:
        """``function(*args, **kwargs)``: a call into the solver library, timed (``call_time``)."""
        start = time.perf_counter()
        result = function(*args, **kwargs)
        self._call_s += time.perf_counter() - start
        return result

    @abstractmethod
    def _setup(
        self, P: sp.csc_matrix, q: FloatArray, A: sp.csc_matrix, l: FloatArray, u: FloatArray
    ) -> None:
        """Solver-specific setup on validated input."""

    @abstractmethod
    def _update(self, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        """Solver-specific update on validated vectors (``q`` is the backend's own copy)."""

    @abstractmethod
    def _solve(self, x0: FloatArray | None, y0: FloatArray | None) -> QPSolution:
        """Solver-specific solve; warm starts already validated."""

    def solve(self, x0: FloatArray | None = None, y0: FloatArray | None = None) -> QPSolution:
        """Solve the current problem; never raises on a failed or infeasible solve.

        Parameters
        ----------
        x0 : numpy.ndarray, shape (n,), optional
            Primal warm start, for backends that use it.
        y0 : numpy.ndarray, shape (m,), optional
            Row multipliers (OSQP convention), for backends that use them.

        Raises
        ------
        BackendError
            Before setup, or on a non-finite or wrongly shaped warm start.
        """
        if self.P is None:
            raise BackendError(f"backend '{self.name}': call setup() before solve()")
        if x0 is not None or y0 is not None:
            x0, y0 = check_warm_start(x0, y0, self.n, self.m)
        solution = self._solve(x0, y0)
        solution.call_time, self._call_s = self._call_s, 0.0
        return solution

    def _result(
        self,
        status: SolveStatus,
        x: FloatArray | None,
        y: FloatArray | None,
        iterations: int,
        solver_time: float,
        **info: Any,
    ) -> QPSolution:
        """Package a solver's output; a non-finite ``x`` reported as solved is a numerical error.

        ``x`` and ``y`` must be arrays owned by the caller (copies of solver memory).
        """
        if not status.found:
            return QPSolution.failed(status, iterations, solver_time, **info)
        if x is None or not all_finite(x):
            return QPSolution.failed(
                SolveStatus.NUMERICAL_ERROR, iterations, solver_time, reported=status.value, **info
            )
        objective = 0.5 * float(x @ (self._P_product @ x)) + float(self._q @ x)
        return QPSolution(status, x, y, objective, iterations, solver_time, info)


class PatternCachedBackend(QPBackend, Generic[Entry]):
    """A backend whose solver structure depends on the row types: one instance per pattern.

    :meth:`update` classifies the rows (:func:`row_types`), looks the pattern up
    in a :class:`PatternCache` and either refreshes that instance's vectors
    (``_refresh``) or builds a new one (``_build``, which counts its setups).
    Subclasses implement ``_prepare`` (keep what every pattern needs from
    ``P``, ``A``), ``_build``, ``_refresh`` and ``_solve`` on ``_current``.

    Parameters
    ----------
    max_patterns : int
        Most set-up instances kept (least recently used evicted).
    **settings
        Passed through to the solver.

    Attributes
    ----------
    merge_inequalities : bool
        Class constant: patterns distinguish only free / inequality / equality
        rows (see :func:`row_types`).
    """

    merge_inequalities: ClassVar[bool] = False
    _current: Entry  # the instance of the latest update's pattern (set by setup)

    def __init__(self, max_patterns: int = 128, **settings: Any) -> None:
        super().__init__(**settings)
        self._cache: PatternCache[Entry] = PatternCache(max_patterns)

    @property
    def patterns_cached(self) -> int:
        """Number of row patterns with a set-up instance."""
        return len(self._cache)

    def _setup(
        self, P: sp.csc_matrix, q: FloatArray, A: sp.csc_matrix, l: FloatArray, u: FloatArray
    ) -> None:
        self._prepare(P, A)
        self._cache.clear()
        self._update(q, l, u)

    def _update(self, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        pattern = row_types(l, u, merge_inequalities=self.merge_inequalities)
        entry = self._cache.lookup(pattern)
        if entry is None:
            entry = self._cache.store(pattern, self._build(pattern, q, l, u))
        else:
            self._refresh(entry, q, l, u)
        self._current = entry

    @abstractmethod
    def _prepare(self, P: sp.csc_matrix, A: sp.csc_matrix) -> None:
        """Keep the matrix data every pattern's instance is built from."""

    @abstractmethod
    def _build(
        self, pattern: NDArray[np.int8], q: FloatArray, l: FloatArray, u: FloatArray
    ) -> Entry:
        """Set up a new instance for ``pattern`` with the current vectors."""

    @abstractmethod
    def _refresh(self, entry: Entry, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        """Give an existing instance the current vectors."""
