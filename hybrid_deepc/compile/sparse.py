"""Compile a :class:`~hybrid_deepc.model.HybridMPC` into a sparse QP with fixed sparsity.

The QP is ``min 1/2 x'Px + q'x  s.t.  l <= Ax <= u`` with

    q = q0 + Q_theta theta,   l = l0 + L_theta theta,   u = u0 + U_theta theta

(sparse affine maps of the parameter vector ``theta``) followed by the mode
schedule: every mode-conditional row whose step's mode is not one of its modes
gets ``(-inf, +inf)``. ``P`` and ``A`` never depend on ``theta`` or on the
schedule, so their sparsity is the same for every schedule and a solver is
set up once. Equalities are rows with ``l == u``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from hybrid_deepc.errors import HybridDeepcError
from hybrid_deepc.model.expressions import FloatArray, ModelError, pad_columns
from hybrid_deepc.model.problem import HybridMPC

IntArray = NDArray[np.int64]

#: Parameter maps with at most this many entries are also kept as dense arrays
#: for the per-step products (a dense matrix-vector product of this size is
#: faster than scipy's sparse one, whose call overhead dominates small problems).
DENSE_MAP_MAX_ENTRIES = 250_000


def _evaluation_copy(matrix: sp.csr_matrix) -> sp.csr_matrix | FloatArray:
    rows, columns = matrix.shape
    return matrix.toarray() if rows * columns <= DENSE_MAP_MAX_ENTRIES else matrix


class ParameterError(HybridDeepcError, ValueError):
    """A parameter value is missing, has the wrong shape or is not finite."""


@dataclass(frozen=True)
class Block:
    """Where a named signal, parameter or constraint lives in the QP vectors."""

    indices: slice
    shape: tuple[int, int]


@dataclass
class CompiledQP:
    """A compiled hybrid MPC: fixed matrices and affine maps for the vectors.

    Attributes
    ----------
    P : scipy.sparse.csc_matrix, shape (n, n)
        Symmetric PSD Hessian (both triangles stored).
    A : scipy.sparse.csc_matrix, shape (m, n)
    q0, l0, u0 : numpy.ndarray
        Constant parts of ``q`` (n,), ``l`` and ``u`` (m,).
    Q_theta, L_theta, U_theta : scipy.sparse.csr_matrix
        Maps of ``theta`` (n_theta,) into ``q``, ``l``, ``u``.
    equality : numpy.ndarray of bool, shape (m,)
        Rows with ``l == u`` whenever they are active.
    conditional_rows : numpy.ndarray of int
        Rows that are active only in some modes.
    conditional_steps : numpy.ndarray of int
        The schedule step each conditional row follows (clipped to ``horizon - 1``).
    conditional_allowed : numpy.ndarray of bool, shape (len(conditional_rows), n_modes)
        Whether each conditional row is active in each mode.
    cost_R_theta, cost_r0, cost_W
        Objective constant ``v' W v`` with ``v = R_theta theta + r0``.
    variables, parameters, constraints : dict of str to Block
        Layout of the named signals in ``x``, parameters in ``theta`` and
        constraint rows in ``A``.
    variable_kinds : dict of str to str
        ``state``, ``input``, ``auxiliary`` or ``variable`` for each signal.
    modes : tuple of str
    horizon : int
    """

    P: sp.csc_matrix
    A: sp.csc_matrix
    q0: FloatArray
    l0: FloatArray
    u0: FloatArray
    Q_theta: sp.csr_matrix
    L_theta: sp.csr_matrix
    U_theta: sp.csr_matrix
    equality: NDArray[np.bool_]
    conditional_rows: IntArray
    conditional_steps: IntArray
    conditional_allowed: NDArray[np.bool_]
    cost_R_theta: sp.csr_matrix
    cost_r0: FloatArray
    cost_W: sp.csr_matrix
    variables: dict[str, Block]
    parameters: dict[str, Block]
    constraints: dict[str, Block]
    variable_kinds: dict[str, str]
    modes: tuple[str, ...]
    horizon: int

    def __post_init__(self) -> None:
        # one stacked map for q, l, u: a single product per step
        self._vector_map = _evaluation_copy(
            sp.csr_matrix(sp.vstack([self.Q_theta, self.L_theta, self.U_theta]))
        )
        self._vector_offset = np.concatenate([self.q0, self.l0, self.u0])
        self._q_map = _evaluation_copy(self.Q_theta)
        self._cost_map = _evaluation_copy(self.cost_R_theta)
        self._conditional_index = np.arange(self.conditional_rows.size)

    @property
    def n(self) -> int:
        """Number of decision variables."""
        return self.P.shape[0]

    @property
    def m(self) -> int:
        """Number of constraint rows."""
        return self.A.shape[0]

    @property
    def n_theta(self) -> int:
        """Length of the parameter vector."""
        return self.Q_theta.shape[1]

    # -- schedules ---------------------------------------------------------------------

    def encode_schedule(self, schedule: Sequence[str] | Sequence[int] | str | None) -> IntArray:
        """Mode indices, shape ``(horizon,)``, of a schedule given by names or indices.

        ``None`` means the first mode everywhere; a single mode name applies it
        to every step. An integer array of the right shape is checked and
        returned as is (the fast path for loops that encode schedules once).
        """
        if isinstance(schedule, np.ndarray) and schedule.dtype.kind in "iu":
            if schedule.shape != (self.horizon,) or not (
                0 <= schedule.min() and schedule.max() < len(self.modes)
            ):
                raise ModelError(
                    f"encoded schedule must be shaped ({self.horizon},) with entries in "
                    f"0..{len(self.modes) - 1}"
                )
            return schedule
        if schedule is None:
            return np.zeros(self.horizon, dtype=np.int64)
        if isinstance(schedule, str):
            schedule = [schedule] * self.horizon
        if len(schedule) != self.horizon:
            raise ModelError(
                f"mode schedule must have {self.horizon} entries (one per step), "
                f"got {len(schedule)}"
            )
        codes = np.empty(self.horizon, dtype=np.int64)
        for step, mode in enumerate(schedule):
            if isinstance(mode, str):
                if mode not in self.modes:
                    raise ModelError(
                        f"mode schedule step {step}: mode '{mode}' is not declared; "
                        f"declared modes: {self.modes}"
                    )
                codes[step] = self.modes.index(mode)
            elif isinstance(mode, int | np.integer) and 0 <= mode < len(self.modes):
                codes[step] = mode
            else:
                raise ModelError(f"mode schedule step {step}: invalid mode {mode!r}")
        return codes

    def active_conditional(self, codes: IntArray) -> NDArray[np.bool_]:
        """Which conditional rows are active under the encoded schedule ``codes``."""
        return self.conditional_allowed[self._conditional_index, codes[self.conditional_steps]]

    # -- vectors -----------------------------------------------------------------------

    def vectors(
        self, theta: FloatArray, codes: IntArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``q``, ``l``, ``u`` for the parameter vector ``theta`` and the schedule ``codes``."""
        stacked = self._vector_offset + self._vector_map @ theta
        n, m = self.n, self.m
        q, l, u = stacked[:n], stacked[n : n + m], stacked[n + m :]
        np.copyto(u, l, where=self.equality)  # bitwise l == u whatever the rounding of the product
        inactive = self.conditional_rows[~self.active_conditional(codes)]
        l[inactive] = -np.inf
        u[inactive] = np.inf
        return q, l, u

    def objective(self, x: FloatArray, theta: FloatArray) -> float:
        """Full cost ``1/2 x'Px + q(theta)'x + constant(theta)`` of a decision vector."""
        q = self.q0 + self._q_map @ theta
        return 0.5 * float(x @ (self.P @ x)) + float(q @ x) + self.objective_constant(theta)

    def objective_constant(self, theta: FloatArray) -> float:
        """The part of the cost that does not depend on ``x``."""
        v = self._cost_map @ theta + self.cost_r0
        return float(v @ (self.cost_W @ v))

    def pack_parameters(
        self, values: Mapping[str, ArrayLike], theta: FloatArray | None = None
    ) -> FloatArray:
        """Write named parameter values into a parameter vector.

        Parameters
        ----------
        values : mapping of str to array_like
            Each value shaped like its parameter ``(steps, dim)``; 1-D arrays of
            length ``steps`` (when ``dim == 1``) or ``dim`` (when ``steps == 1``)
            and scalars for ``(1, 1)`` are accepted.
        theta : numpy.ndarray, optional
            Vector to write into (modified in place); a new zero vector if omitted.

        Raises
        ------
        ParameterError
            On an unknown name, a wrong shape or a non-finite value (naming them).
        """
        theta = np.zeros(self.n_theta) if theta is None else theta
        for name, value in values.items():
            block = self.parameters.get(name)
            if block is None:
                raise ParameterError(
                    f"unknown parameter '{name}'; parameters: {sorted(self.parameters)}"
                )
            theta[block.indices] = self.check_parameter(name, value)
        return theta

    def check_parameter(self, name: str, value: ArrayLike) -> FloatArray:
        """Validate one parameter value and return it flattened (time-major)."""
        block = self.parameters[name]
        array = np.asarray(value, dtype=float)
        steps, dim = block.shape
        if array.shape != block.shape and array.size == steps * dim and array.ndim <= 1:
            array = array.reshape(block.shape)
        if array.shape != block.shape:
            raise ParameterError(
                f"parameter '{name}' must be shaped {block.shape}, got {np.shape(value)}"
            )
        finite = np.isfinite(array)
        if not finite.all():
            step, channel = np.argwhere(~finite)[0]
            raise ParameterError(
                f"parameter '{name}' has a non-finite value at step {step}, channel {channel}"
            )
        return array.ravel()

    def unpack(self, x: FloatArray) -> dict[str, FloatArray]:
        """Split a decision vector into named signals shaped ``(steps, dim)`` (views)."""
        return {
            name: x[block.indices].reshape(block.shape) for name, block in self.variables.items()
        }


def compile_problem(problem: HybridMPC) -> CompiledQP:
    """Compile a declared problem; see the module docstring."""
    n, n_theta = problem.n_variables, problem.n_parameters
    if n == 0:
        raise ModelError("the problem declares no decision variables")
    if not problem.constraints and not problem.costs:
        raise ModelError("the problem has neither constraints nor costs")
    A_blocks, L_blocks, U_blocks, l0, u0, steps, allowed, rows = [], [], [], [], [], [], [], []
    constraints: dict[str, Block] = {}
    row = 0
    equality = []
    for block in problem.constraints:
        expr = block.expr
        X, Theta = pad_columns(expr.X, n), pad_columns(expr.Theta, n_theta)
        A_blocks.append(X)
        finite_lower = np.isfinite(block.lower)
        finite_upper = np.isfinite(block.upper)
        L_blocks.append(-sp.diags(finite_lower.astype(float)) @ Theta)
        U_blocks.append(-sp.diags(finite_upper.astype(float)) @ Theta)
        l0.append(np.where(finite_lower, block.lower - expr.c, -np.inf))
        u0.append(np.where(finite_upper, block.upper - expr.c, np.inf))
        equality.append(block.lower == block.upper)
        constraints[block.name] = Block(slice(row, row + expr.size), expr.shape)
        if block.modes is not None:
            rows.append(row + np.arange(expr.size))
            steps.append(np.minimum(block.row_steps, problem.horizon - 1))
            mask = np.zeros(len(problem.modes), dtype=bool)
            mask[list(block.modes)] = True
            allowed.append(np.tile(mask, (expr.size, 1)))
        row += expr.size

    P = sp.csc_matrix((n, n))
    Q_theta = sp.csr_matrix((n, n_theta))
    q0 = np.zeros(n)
    R_blocks, r0, W_blocks = [], [], []
    for term in problem.costs:
        expr = term.expr
        X, Theta = pad_columns(expr.X, n), pad_columns(expr.Theta, n_theta)
        W = sp.kron(sp.identity(expr.steps), sp.csr_matrix(term.weight), format="csr")
        XtW = (X.T @ W).tocsr()
        P = P + 2.0 * (XtW @ X)
        Q_theta = Q_theta + 2.0 * (XtW @ Theta)
        q0 += 2.0 * (XtW @ expr.c)
        R_blocks.append(Theta)
        r0.append(expr.c)
        W_blocks.append(W)

    variables = {
        name: Block(signal.indices, signal.shape) for name, signal in problem.signals.items()
    }
    parameters = {
        name: Block(parameter.indices, parameter.shape)
        for name, parameter in problem.parameters.items()
    }
    empty_rows = np.zeros(0, dtype=np.int64)
    return CompiledQP(
        P=sp.csc_matrix(P),
        A=sp.csc_matrix(sp.vstack(A_blocks)) if A_blocks else sp.csc_matrix((0, n)),
        q0=q0,
        l0=np.concatenate(l0) if l0 else np.zeros(0),
        u0=np.concatenate(u0) if u0 else np.zeros(0),
        Q_theta=sp.csr_matrix(Q_theta),
        L_theta=sp.csr_matrix(sp.vstack(L_blocks)) if L_blocks else sp.csr_matrix((0, n_theta)),
        U_theta=sp.csr_matrix(sp.vstack(U_blocks)) if U_blocks else sp.csr_matrix((0, n_theta)),
        equality=np.concatenate(equality) if equality else np.zeros(0, dtype=bool),
        conditional_rows=np.concatenate(rows).astype(np.int64) if rows else empty_rows,
        conditional_steps=np.concatenate(steps).astype(np.int64) if steps else empty_rows,
        conditional_allowed=(
            np.vstack(allowed) if allowed else np.zeros((0, len(problem.modes)), dtype=bool)
        ),
        cost_R_theta=(
            sp.csr_matrix(sp.vstack(R_blocks)) if R_blocks else sp.csr_matrix((0, n_theta))
        ),
        cost_r0=np.concatenate(r0) if r0 else np.zeros(0),
        cost_W=sp.csr_matrix(sp.block_diag(W_blocks)) if W_blocks else sp.csr_matrix((0, 0)),
        variables=variables,
        parameters=parameters,
        constraints=constraints,
        variable_kinds={name: signal.kind for name, signal in problem.signals.items()},
        modes=problem.modes,
        horizon=problem.horizon,
    )
