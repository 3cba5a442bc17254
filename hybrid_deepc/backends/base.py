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
returns a :class:`~hybrid_deepc.backends.solution.QPSolution` whose ``status``
says what happened and whose ``x`` is ``None`` unless a solution was found.
It never labels stale numbers as a solution. Input that would make a solver
misbehave raises :class:`~hybrid_deepc.backends.solution.BackendError` before
reaching the solver (:mod:`.checks`).

Three cases are handled here for every backend: a QP without variables
(``n = 0``) is solved without calling a solver (solved when ``l <= 0 <= u``,
else primal infeasible); the answers of backends that do not certify
their own accuracy (:attr:`QPBackend.certifies`) are checked by their
residuals (:mod:`hybrid_deepc.backends.residuals`): a point outside the
tier is reported ``solved_inaccurate``, without values; and every
``primal_infeasible`` or ``dual_infeasible`` verdict comes with the solver's
certificate, checked on the QP's own data
(:mod:`hybrid_deepc.backends.certificates`): without one, or with one that
fails, the status is ``numerical_error`` (``info["reported"]``).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, ClassVar, Literal, TypeVar

import numpy as np
import scipy.sparse as sp

from hybrid_deepc.arrays import FloatArray, IntArray
from hybrid_deepc.backends.certificates import certifies_infeasibility, certifies_unboundedness
from hybrid_deepc.backends.checks import (
    check_matrix,
    check_symmetric_convex,
    check_vectors,
    check_warm_start,
    dense_convex,
)
from hybrid_deepc.backends.residuals import Curvature, ObjectiveFrame, Tier, residuals
from hybrid_deepc.backends.solution import BackendError, QPSolution, SolveStatus
from hybrid_deepc.numerics import all_finite, evaluation_copy

Result = TypeVar("Result")
_NAN = float("nan")


class QPBackend(ABC):
    """One QP solver behind the common interface.

    :meth:`setup` and :meth:`update` validate their input here (shapes, NaN/inf,
    ``l <= u``; matrices only at setup) and hand it to the solver-specific
    ``_setup`` / ``_update``; :meth:`solve` checks the warm starts and calls
    ``_solve``. Backends make every call into the solver library of an update
    or a solve through :meth:`_call`, which times it (``QPSolution.call_time``).

    Parameters
    ----------
    verify_residuals : bool, optional
        Check the residuals of every point the solver calls solved
        (:mod:`~hybrid_deepc.backends.residuals`) and report
        ``solved_inaccurate`` (without values) outside ``residual_tier``.
        Defaults to ``not certifies``, or ``P`` singular where
        ``not certifies_singular``.
    residual_tier : Tier, optional
        Tolerances of that check (default: relative 1e-6).
    **settings
        Passed through to the solver (names as the solver spells them).

    Attributes
    ----------
    certifies : bool
        Class constant: whether the solver's ``solved`` comes with its own
        accuracy guarantee (stopping tolerances on its residuals that the
        backend sets or documents). False for the generic wrappers (CVXPY,
        qpsolvers), whose solvers' tolerances and scalings vary: their
        answers are residual-checked by default.
    checks_with_duals : bool
        Class constant: whether the residual check tries the solver's own
        multipliers (in OSQP's convention) first; multipliers recovered from
        ``x`` are tried when they fail (either certifies the point). True for
        OSQP, Clarabel and PIQP.
    certifies_singular : bool
        Class constant: whether that guarantee holds when ``P`` is singular
        (:attr:`Curvature.singular <hybrid_deepc.backends.residuals.Curvature>`:
        signals without a cost). False for DAQP (proximal iterations),
        Clarabel (seen: ``solved`` 42 % and 0.5 % above the optimum, where the
        optimum lay at values of 1e8 along costless directions) and PIQP (the
        same 42 % at ``eps_abs`` 1e-7): with such a
        ``P`` their answers are residual-checked unless ``verify_residuals``
        was given explicitly.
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
    objective_frame : ObjectiveFrame or None
        How the caller's objective of a point differs from ``1/2 x'Px + q'x``
        (``None``, the default: it does not): the residual check's objective
        bound is relative to the caller's objective
        (:func:`~hybrid_deepc.backends.residuals.residuals`). A caller that
        drops a constant (the condensed form, the cost's parameter-only part)
        or scales the cost sets it.
    """

    name: str = ""
    form: Literal["sparse", "dense"] = "sparse"
    certifies: ClassVar[bool] = True
    checks_with_duals: ClassVar[bool] = False
    certifies_singular: ClassVar[bool] = True

    def __init__(
        self,
        *,
        verify_residuals: bool | None = None,
        residual_tier: Tier | None = None,
        **settings: Any,
    ) -> None:
        self._verify_choice = not self.certifies if verify_residuals is None else verify_residuals
        self._verify_forced = verify_residuals is not None
        self.verify_residuals = self._verify_choice
        self.residual_tier = residual_tier or Tier()
        self.objective_frame: ObjectiveFrame | None = None
        self._A_product: sp.csc_matrix | FloatArray | None = None
        self._A_transposed: sp.csr_matrix | FloatArray | None = None  # A' of the checks
        self._curvature: Curvature | None = None
        self._kept_bounds: tuple[FloatArray, FloatArray] = (np.empty(0), np.empty(0))
        self.settings = dict(settings)
        self.setup_calls = 0
        self.n = 0
        self.m = 0
        self.P: sp.csc_matrix | None = None
        self._A_pattern: tuple[np.ndarray, np.ndarray] = (np.zeros(1), np.zeros(0))
        self._q = np.empty(0)
        self._call_s = 0.0

    def setup(
        self,
        P: sp.spmatrix | FloatArray,
        q: FloatArray,
        A: sp.spmatrix | FloatArray,
        l: FloatArray,
        u: FloatArray,
        convex: bool = False,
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
        convex : bool
            The caller guarantees that ``P`` is exactly symmetric and positive
            semi-definite: the check of both
            (:func:`~hybrid_deepc.backends.checks.check_symmetric_convex`) is
            skipped. For a ``P`` derived from a checked one, such as a
            condensed ``T' P T`` symmetrised (:class:`~hybrid_deepc.control.MPCSolver`
            checks the compiled ``P`` once and sets up one backend per
            schedule). Shapes and finiteness are checked either way.

        Raises
        ------
        BackendError
            On malformed input, a ``P`` that is not symmetric positive
            semi-definite (:func:`~hybrid_deepc.backends.checks.check_symmetric_convex`),
            or settings the solver rejects.
        """
        P = check_matrix("P", P, (None, None))
        n = P.shape[0]
        if P.shape != (n, n):
            raise BackendError(f"matrix 'P' must be square, got shape {P.shape}")
        if not convex:
            check_symmetric_convex(P)
        A = check_matrix("A", A, (None, n))
        q, l, u = check_vectors(q, l, u, n, A.shape[0])
        self._accept(P, P, q, A, l, u, lambda: self._setup(P, self._q, A, l, u))

    def setup_like(
        self,
        other: QPBackend,
        P: sp.spmatrix | FloatArray,
        q: FloatArray,
        A: sp.spmatrix | FloatArray,
        l: FloatArray,
        u: FloatArray,
    ) -> None:
        """:meth:`setup` (with its checks), reusing what ``other`` derived from the same pattern.

        For a problem of the same shapes and sparsity as the one ``other``
        (a backend of the same class) is set up with, such as a condensed
        schedule after a predictor update: when ``P`` and ``A`` are dense
        float arrays of ``other``'s shapes, finite, with no non-zero outside
        ``other``'s patterns and ``P`` symmetric positive semi-definite (one
        dense Cholesky factorisation, :func:`~hybrid_deepc.backends.checks.dense_convex`),
        they take those patterns (no conversion) and the solver-specific
        setup may reuse ``other``'s (DAQP: its simple bounds and
        permutation, when the unit rows are the same). Anything else goes
        through :meth:`setup`, whose checks name what is wrong. ``other`` is
        not changed. The singularity of ``P`` (which decides the residual
        checks) is derived anew either way.

        Raises
        ------
        BackendError
            As :meth:`setup`.
        """
        P_like = _on_pattern(P, other.P) if type(other) is type(self) else None
        A_like = _on_pattern(A, other._A) if P_like is not None else None
        if P_like is None or A_like is None or not dense_convex(P):
            self.setup(P, q, A, l, u)
            return
        assert isinstance(P, np.ndarray) and isinstance(A, np.ndarray)
        dense_P, dense_A = P, A
        q, l, u = check_vectors(q, l, u, P_like.shape[0], A_like.shape[0])
        self._accept(
            P_like,
            dense_P,
            q,
            A_like,
            l,
            u,
            lambda: self._setup_like(other, P_like, dense_P, self._q, A_like, dense_A, l, u),
        )

    def _accept(
        self,
        P: sp.csc_matrix,
        P_values: sp.csc_matrix | FloatArray,
        q: FloatArray,
        A: sp.csc_matrix,
        l: FloatArray,
        u: FloatArray,
        solver_setup: Callable[[], None],
    ) -> None:
        """Set up on checked input: the solver's part (``solver_setup``) and what is kept.

        ``P_values``: ``P`` as given (dense or CSC), for its eigenvalues.
        """
        n = P.shape[0]
        self.n, self.m = n, A.shape[0]
        self.P = None  # until the solver accepted the problem
        self._q = q.copy()
        self.verify_residuals = self._verify_choice
        if not (self._verify_forced or self.certifies_singular or self.verify_residuals):
            self.verify_residuals = Curvature.singular_of(P_values)  # the eigenvalues suffice
        curvature = Curvature.of(P) if self._keeps_residual_data() else None
        if n:
            solver_setup()
        self._keep_bounds(l, u)
        self.P, self._A = P, A
        self._A_pattern = (A.indptr.copy(), A.indices.copy())
        self._P_product = evaluation_copy(P)
        self._keep_products(A)
        self._curvature = curvature if self._keeps_residual_data() else None
        self._call_s = 0.0

    def _setup_like(
        self,
        other: QPBackend,
        P: sp.csc_matrix,
        P_dense: FloatArray,
        q: FloatArray,
        A: sp.csc_matrix,
        A_dense: FloatArray,
        l: FloatArray,
        u: FloatArray,
    ) -> None:
        """The solver's setup for :meth:`setup_like` (dense copies beside); here :meth:`_setup`."""
        self._setup(P, q, A, l, u)

    def _keeps_residual_data(self) -> bool:
        """Whether ``A`` and the bounds are kept for residual checks (:meth:`_result`)."""
        return self.verify_residuals

    def _keep_bounds(self, l: FloatArray, u: FloatArray) -> None:
        """Keep copies of the bounds (no variables, residuals, infeasibility certificates)."""
        kept_l, kept_u = self._kept_bounds
        if kept_l.shape == l.shape:
            np.copyto(kept_l, l)
            np.copyto(kept_u, u)
        else:
            self._kept_bounds = (l.copy(), u.copy())

    def update(self, q: FloatArray, l: FloatArray, u: FloatArray, validate: bool = True) -> None:
        """Replace the vectors ``q``, ``l``, ``u`` (same sizes as at setup).

        Parameters
        ----------
        q : numpy.ndarray, shape (n,)
        l, u : numpy.ndarray, shape (m,)
        validate : bool
            Check the vectors first
            (:func:`~hybrid_deepc.backends.checks.check_vectors`). ``False`` is for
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
        self._keep_bounds(l, u)
        if self.n:
            self._update(self._q, l, u)

    def update_matrix(
        self, A: sp.spmatrix | FloatArray, q: FloatArray, l: FloatArray, u: FloatArray
    ) -> None:
        """Replace the values of ``A`` (its sparsity pattern as at setup) and the vectors.

        Backends with a native matrix update (OSQP, PIQP) change the values
        in place; the others set up again (``setup_calls`` grows by one).
        After it, :meth:`layout` may have changed (DAQP derives it from ``A``).

        Parameters
        ----------
        A : sparse or dense, shape (m, n)
            The same pattern (stored entries, explicit zeros included) as at
            setup; a dense ``A`` has the pattern of its non-zeros.
        q : numpy.ndarray, shape (n,)
        l, u : numpy.ndarray, shape (m,)

        Raises
        ------
        BackendError
            Before setup, on a malformed matrix or vectors, or another
            pattern (the backend is left unchanged).
        """
        if self.P is None:
            raise BackendError(f"backend '{self.name}': call setup() before update_matrix()")
        A = check_matrix("A", A, (self.m, self.n))
        indptr, indices = self._A_pattern
        if not (np.array_equal(A.indptr, indptr) and np.array_equal(A.indices, indices)):
            raise BackendError(
                f"matrix 'A' must keep the sparsity pattern of setup ({indices.size} stored "
                f"entries), got {A.nnz} entries or other positions"
            )
        q, l, u = check_vectors(q, l, u, self.n, self.m)
        if not self.n:
            self.update(q, l, u, validate=False)
            return
        self._update_matrix(A, q, l, u)

    def _update_matrix(self, A: sp.csc_matrix, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        """Solver-specific matrix update on validated input; here: set up again."""
        assert self.P is not None
        self.setup(self.P, q, A, l, u)

    def _matrix_replaced(self, A: sp.csc_matrix) -> None:
        """Keep what the residual and certificate checks read of a new ``A`` (native updates)."""
        self._A = A
        self._keep_products(A)

    def _keep_products(self, A: sp.csc_matrix) -> None:
        """``A`` and ``A'`` as the residual checks multiply them (when answers are checked)."""
        self._A_product = evaluation_copy(A) if self._keeps_residual_data() else None
        self._A_transposed = None if self._A_product is None else self._A_product.T

    def layout(self) -> tuple[IntArray, FloatArray]:
        """Where the solver's own vectors come from, for :meth:`update_vectors`.

        Entry ``k`` of the vectors :meth:`update_vectors` takes is
        ``scale[k] * [q; l; u][source[k]]``. Here (and for every backend
        without a native layout, and while answers are residual-checked) the
        identity: the vectors are ``[q; l; u]``. Fixed from :meth:`setup` on.

        Returns
        -------
        source : numpy.ndarray of int, shape (k,)
        scale : numpy.ndarray, shape (k,)
        """
        size = self.n + 2 * self.m
        return np.arange(size), np.ones(size)

    def update_vectors(self, vectors: FloatArray, key: int) -> None:
        """Replace the vectors by ``vectors``, laid out as :meth:`layout` says, unchecked.

        The per-step path of :class:`~hybrid_deepc.control.MPCSolver`, whose
        vectors come from a checked map of a checked parameter vector (what
        :meth:`update` with ``validate=False`` requires holds).

        Parameters
        ----------
        vectors : numpy.ndarray, shape (k,)
            Kept by reference where the solver reads it in place: the caller
            owns the buffer and rewrites it before the next call.
        key : int
            Identifies the row types of these vectors (one per mode schedule):
            a backend whose solver depends on them re-derives them only when
            the key changes.
        """
        n, m = self.n, self.m
        self.update(vectors[:n], vectors[n : n + m], vectors[n + m :], validate=False)

    def solve_vectors(self, vectors: FloatArray, key: int) -> QPSolution:
        """:meth:`update_vectors` then :meth:`solve` (warm-started): one step of a plan.

        Backends whose step is a pair of library calls may fuse them.
        """
        self.update_vectors(vectors, key)
        return self.solve()

    def solve_affine(
        self,
        matrix: FloatArray,
        theta: FloatArray,
        offset: FloatArray,
        vectors: FloatArray,
        key: int,
        limit: float,
    ) -> QPSolution | None:
        """One step of a fused plan: ``vectors = matrix @ theta + offset``, then solved.

        The caller's product check is made here, on the product before the
        offset (whose infinite entries, the absent bounds, meet zero rows of
        ``matrix``): ``None``, and nothing handed to the solver, when
        ``(matrix @ theta)`` has a squared norm above ``limit`` or is not
        finite (the caller names the parameter). Backends whose step is a
        pair of library calls fuse it all into one function (DAQP).

        Parameters
        ----------
        matrix : numpy.ndarray, shape (k, n_theta)
            Dense, C-contiguous, in the layout :meth:`layout` gives.
        theta : numpy.ndarray, shape (n_theta,)
        offset, vectors : numpy.ndarray, shape (k,)
            ``vectors`` is the caller's buffer (see :meth:`update_vectors`).
        key : int
        limit : float
        """
        products = matrix.dot(theta, out=vectors)
        if not products.dot(products) <= limit:
            return None
        vectors += offset
        return self.solve_vectors(vectors, key)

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
        solution = self._solve(x0, y0) if self.n else self._solve_without_variables()
        solution.call_time, self._call_s = self._call_s, 0.0
        return solution

    def _solve_without_variables(self) -> QPSolution:
        """The QP with ``n = 0``: ``A x = 0``, feasible exactly when ``l <= 0 <= u``."""
        l, u = self._kept_bounds
        if (l > 0).any() or (u < 0).any():
            return QPSolution.failed(SolveStatus.PRIMAL_INFEASIBLE, 0, 0.0)
        return QPSolution(SolveStatus.SOLVED, np.zeros(0), np.zeros(self.m), 0.0, 0, 0.0)

    def _result(
        self,
        status: SolveStatus,
        x: FloatArray | None,
        y: FloatArray | None,
        iterations: int,
        solver_time: float,
        objective: float | None = None,
        verify: bool | None = None,
        certificate: FloatArray | None = None,
        order: tuple[IntArray, tuple[IntArray, FloatArray]] | None = None,
        **info: Any,
    ) -> QPSolution:
        """Package a solver's output; a non-finite ``x`` reported as solved is a numerical error.

        A ``primal_infeasible`` status needs ``certificate``, the solver's
        Farkas vector (shape (m,), OSQP's sign convention), a
        ``dual_infeasible`` one its direction (shape (n,)); either is checked
        (:mod:`~hybrid_deepc.backends.certificates`) and the status is
        ``numerical_error`` when it is missing or fails (``info["reported"]``
        the solver's status, ``info["certificate"]`` the measures).

        With ``verify`` (default :attr:`verify_residuals`; ``True`` needs
        :meth:`_keeps_residual_data`), a solved ``x`` outside the residual tier
        is reported ``solved_inaccurate`` (residuals in ``info["residuals"]``).
        ``x`` and ``y`` must be arrays owned by the caller (copies of solver memory).
        ``objective`` is the solver's own value of ``1/2 x'Px + q'x`` where it
        reports one (computed here otherwise). ``order``: ``x`` and ``y`` are in
        the solver's own order, ``(x_index, y_order)`` put them in the QP's
        (:class:`QPSolution`'s parameters; only without ``verify``, whose
        residuals are computed in the QP's order).
        """
        if status in (SolveStatus.PRIMAL_INFEASIBLE, SolveStatus.DUAL_INFEASIBLE):
            return self._infeasible(status, certificate, iterations, solver_time, **info)
        if not status.found:
            return QPSolution.failed(status, iterations, solver_time, **info)
        if x is None or not all_finite(x):
            return QPSolution.failed(
                SolveStatus.NUMERICAL_ERROR, iterations, solver_time, reported=status.value, **info
            )
        if self.verify_residuals if verify is None else verify:
            # any sign-correct multipliers certify x: the solver's own, else recovered ones
            data = (self._P_product, self._q, self._A_product, *self._kept_bounds, x)
            frame = (self.objective_frame, self.residual_tier.dual)
            duals = y if self.checks_with_duals else None
            found = residuals(*data, self._curvature, duals, *frame, self._A_transposed)
            if self.checks_with_duals and not found.within(self.residual_tier):
                found = residuals(*data, self._curvature, None, *frame)
            info["residuals"] = found.as_dict()
            if not found.within(self.residual_tier):
                return QPSolution.failed(
                    SolveStatus.SOLVED_INACCURATE,
                    iterations,
                    solver_time,
                    reported=status.value,
                    **info,
                )
            if objective is None:
                objective = found.value  # the checked point's 1/2 x'Px + q'x
        if objective is None:
            objective = 0.5 * float(x @ (self._P_product @ x)) + float(self._q @ x)
        x_index, y_order = (None, None) if order is None else order
        return QPSolution(
            status, x, y, objective, iterations, solver_time, info, _NAN, x_index, y_order
        )

    def _infeasible(
        self,
        status: SolveStatus,
        certificate: FloatArray | None,
        iterations: int = -1,
        solver_time: float = float("nan"),
        **info: Any,
    ) -> QPSolution:
        """``status`` if ``certificate`` proves that infeasibility verdict, else numerical_error."""
        l, u = self._kept_bounds
        assert self.P is not None  # solves come after setup
        if status is SolveStatus.PRIMAL_INFEASIBLE:
            proved, found = certifies_infeasibility(certificate, self._A, l, u)
        else:
            proved, found = certifies_unboundedness(certificate, self.P, self._q, self._A, l, u)
        if proved:
            return QPSolution.failed(status, iterations, solver_time, certificate=found, **info)
        return QPSolution.failed(
            SolveStatus.NUMERICAL_ERROR,
            iterations,
            solver_time,
            reported=status.value,
            certificate=found,
            **info,
        )


def _on_pattern(
    matrix: sp.spmatrix | FloatArray, pattern: sp.csc_matrix | None
) -> sp.csc_matrix | None:
    """The dense float ``matrix`` on ``pattern``'s positions, if finite and none of it lies outside.

    ``None`` for anything else (not a float64 array of the pattern's shape, a
    non-finite entry, a non-zero where ``pattern`` keeps none), which then
    takes the checked path.
    """
    if (
        pattern is None
        or type(matrix) is not np.ndarray
        or matrix.dtype != np.float64
        or matrix.shape != pattern.shape
        or not np.isfinite(matrix).all()
    ):
        return None
    columns = np.repeat(np.arange(pattern.shape[1]), np.diff(pattern.indptr))
    values = matrix[pattern.indices, columns]
    if np.count_nonzero(values) != np.count_nonzero(matrix):
        return None
    return sp.csc_matrix((values, pattern.indices, pattern.indptr), shape=pattern.shape)
