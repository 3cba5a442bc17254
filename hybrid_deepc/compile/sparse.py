"""Compile a :class:`~hybrid_deepc.model.HybridMPC` into a sparse QP with fixed sparsity.

The QP is ``min 1/2 x'Px + q'x  s.t.  l <= Ax <= u`` with

    q = q0 + Q_theta theta,   l = l0 + L_theta theta,   u = u0 + U_theta theta

(sparse affine maps of the parameter vector ``theta``) followed by the mode
schedule: every mode-conditional row whose step's mode is not one of its modes
gets ``(-inf, +inf)``. ``P`` and ``A`` never depend on ``theta`` or on the
schedule, so their sparsity is the same for every schedule and a solver is
set up once. Equalities are rows with ``l == u``. Mode-conditional cost terms
arrive here already lifted into mode-conditional rows by the model
(:meth:`~hybrid_deepc.model.HybridMPC.minimize`), so they follow the same rule.

Per step, the vectors of a schedule come from its :class:`VectorMap`
(:meth:`CompiledQP.vector_map`): one product of a stacked map with ``theta``,
one finiteness test of the products, and one scatter into the schedule's
constant vectors (with their ``±inf`` entries). The condensed form builds its maps the same way
(:mod:`hybrid_deepc.compile.condensed`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from hybrid_deepc.arrays import FloatArray, IntArray
from hybrid_deepc.compile.data_rows import DataRows
from hybrid_deepc.compile.scaling import (
    SCALING_MODES,
    Scaling,
    ScalingMode,
    scaling_for,
    signal_magnitudes,
)
from hybrid_deepc.errors import HybridDeepcError, PredictorError
from hybrid_deepc.model.expressions import ModelError, pad_columns
from hybrid_deepc.model.problem import HybridMPC
from hybrid_deepc.numerics import all_finite, evaluation_copy
from hybrid_deepc.predictors.affine import AffinePredictor
from hybrid_deepc.validation import real_array


class ParameterError(HybridDeepcError, ValueError):
    """A parameter value is missing, has the wrong shape or is not finite."""


@dataclass(frozen=True)
class Block:
    """Where a named signal, parameter or constraint lives in the QP vectors."""

    indices: slice
    shape: tuple[int, int]


def _block_at(blocks: Mapping[str, Block], index: int) -> tuple[str, int, int]:
    """Name, step and channel of the flat ``index`` in a layout of blocks."""
    for name, block in blocks.items():
        if block.indices.start <= index < block.indices.stop:
            step, channel = divmod(index - block.indices.start, block.shape[1])
            return name, step, channel
    raise IndexError(index)


def _non_finite_error(name: str, step: int, channel: int) -> ParameterError:
    return ParameterError(
        f"parameter '{name}' has a non-finite value at step {step}, channel {channel}"
    )


#: Products of the parameter maps beyond this magnitude are rejected: they are
#: not meaningful QP data, and below it the squared norm of the products (the
#: finiteness test) cannot overflow.
MAX_VECTOR_MAGNITUDE = 1e150


def compact_map(
    matrix: FloatArray | sp.spmatrix, head: int
) -> tuple[FloatArray | sp.csr_matrix, IntArray]:
    """``matrix`` without the zero rows among its first ``head``, and where each of those went.

    The non-zero rows among the first ``head`` come first, then one zero row
    (where all of their zero rows go), then the rows after ``head``, unchanged
    and in order (the tail of a product is the tail's product). A dense
    ``matrix`` stays dense; a sparse one becomes dense unless large
    (:func:`hybrid_deepc.numerics.evaluation_copy`).

    Parameters
    ----------
    matrix : numpy.ndarray or scipy.sparse matrix, shape (rows, n_theta)
    head : int
        How many leading rows to compact (``head <= rows``).

    Returns
    -------
    matrix : numpy.ndarray or scipy.sparse.csr_matrix
    index : numpy.ndarray of int, shape (head,)
        The row of the compact matrix that each of the first ``head`` rows became.
    """
    if sp.issparse(matrix):
        csr = sp.csr_matrix(matrix)
        kept = np.flatnonzero(np.diff(csr.indptr[: head + 1]) > 0)
        zero = sp.csr_matrix((1, csr.shape[1]))
        compact = evaluation_copy(sp.vstack([csr[kept], zero, csr[head:]], format="csr"))
    else:
        kept = np.flatnonzero(np.any(matrix[:head] != 0, axis=1))
        compact = np.vstack([matrix[kept], np.zeros((1, matrix.shape[1])), matrix[head:]])
    index = np.full(head, kept.size)
    index[kept] = np.arange(kept.size)
    return compact, index


@dataclass(frozen=True)
class VectorMap:
    """The vectors of one QP under one mode schedule as one affine map of ``theta``.

    ``products = matrix @ theta`` and ``[q; l; u] = products[sources] + base``
    with ``base`` the constant parts, ``-inf`` lower and ``+inf`` upper bounds
    where absent or switched off by the schedule (an infinite entry stays so
    whatever finite product is added to it). Theta enters a row through its
    expression, never through its bounds, so both bounds of a row have the
    same map row: ``u`` adds ``l``'s product, which keeps ``l <= u`` exact
    whenever the constant bounds are ordered and equality rows bitwise equal.
    The map keeps only the rows a product can make non-zero
    (:func:`compact_map`); rows after them may carry other linear quantities
    of ``theta`` (the condensed form's offset of ``x``, the last rows).

    Attributes
    ----------
    n, m : int
        Lengths of ``q`` and of ``l``, ``u``.
    matrix : numpy.ndarray or scipy.sparse.csr_matrix, shape (k, n_theta)
        From :func:`compact_map`.
    base : numpy.ndarray, shape (n + 2 m,)
    sources : numpy.ndarray of int, shape (n + 2 m,)
        The product each entry of ``[q; l; u]`` adds to ``base``.
    parameters : dict of str to Block
        Layout of ``theta`` (for error messages).
    """

    n: int
    m: int
    matrix: FloatArray | sp.csr_matrix
    base: FloatArray
    sources: IntArray
    parameters: dict[str, Block]

    def products(self, theta: FloatArray) -> FloatArray:
        """``matrix @ theta``, checked finite and below :data:`MAX_VECTOR_MAGNITUDE`.

        Parameters
        ----------
        theta : numpy.ndarray, shape (n_theta,)

        Returns
        -------
        numpy.ndarray, shape (k,)

        Raises
        ------
        ParameterError
            When ``theta`` has a non-finite entry (naming the parameter, step and
            channel) or the products are out of range.
        """
        products = self.matrix @ theta
        in_range = products @ products <= MAX_VECTOR_MAGNITUDE**2  # False on NaN and inf too
        if in_range and not isinstance(self.matrix, np.ndarray):
            in_range = all_finite(theta)  # a sparse product skips what multiplies no entry
        if not in_range:
            bad = np.flatnonzero(~np.isfinite(theta))
            if bad.size:
                raise _non_finite_error(*_block_at(self.parameters, int(bad[0])))
            raise ParameterError(
                f"the parameter values make the QP vectors larger than "
                f"{MAX_VECTOR_MAGNITUDE:g} in norm: scale the problem"
            )
        return products

    def vectors(self, products: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``q``, ``l``, ``u`` from :meth:`products` (new arrays, shapes (n,), (m,), (m,)).

        Parameters
        ----------
        products : numpy.ndarray, shape (k,)
        """
        stacked = products.take(self.sources)
        stacked += self.base
        n, m = self.n, self.m
        return stacked[:n], stacked[n : n + m], stacked[n + m :]

    @classmethod
    def build(
        cls,
        matrix: FloatArray | sp.csr_matrix,
        index: IntArray,
        offset: FloatArray,
        n: int,
        lower_present: NDArray[np.bool_],
        upper_present: NDArray[np.bool_],
        parameters: dict[str, Block],
    ) -> VectorMap:
        """The map of the vectors whose map of ``theta`` is ``[Q; L; U]`` (rows n, m, m).

        Parameters
        ----------
        matrix, index : numpy.ndarray or scipy.sparse.csr_matrix, numpy.ndarray of int
            :func:`compact_map` of ``[Q; L; U]`` (and any rows after), with
            ``head = n + 2 m``; kept as given (shared, not copied).
        offset : numpy.ndarray, shape (n + 2 m,)
            Constant parts of ``q``, ``l``, ``u``.
        n : int
            Length of ``q``.
        lower_present, upper_present : numpy.ndarray of bool, shape (m,)
            Which bounds are present under the schedule (finite and switched on).
        parameters : dict of str to Block
            Layout of ``theta``.

        Raises
        ------
        ModelError
            When a row with both bounds present has two different map rows.
        """
        m = lower_present.size
        rows = np.arange(m)
        both = np.flatnonzero(lower_present & upper_present)
        if (abs(matrix[index[n + both]] - matrix[index[n + m + both]]) > 0).sum():
            raise ModelError(
                "both bounds of a row must have the same map of theta (theta enters a row "
                "through its expression, not its bounds)"
            )
        base = offset.copy()
        base[n : n + m][~lower_present] = -np.inf
        base[n + m :][~upper_present] = np.inf
        return cls(
            n=n,
            m=m,
            matrix=matrix,
            base=base,
            sources=index[
                np.concatenate([np.arange(n), n + rows, np.where(lower_present, n, n + m) + rows])
            ],
            parameters=parameters,
        )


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
        Quadratic part ``v' W v`` of the objective constant, ``v = R_theta theta + r0``.
    cost_h_theta, cost_h0
        Linear part ``h_theta' theta + h0`` of the objective constant (from
        linear cost terms).
    variables, parameters, constraints : dict of str to Block
        Layout of the named signals in ``x``, parameters in ``theta`` and
        constraint rows in ``A``.
    variable_kinds : dict of str to str
        ``state``, ``input``, ``auxiliary`` or ``variable`` for each signal.
    modes : tuple of str
    horizon : int
    data_rows : dict of str to DataRows
        The rows of each data-augmented block and how they follow its
        predictor (:meth:`with_predictor`).
    scaling : Scaling or None
        How ``P``, ``A`` and the vector maps were scaled
        (:mod:`hybrid_deepc.compile.scaling`): the QP's decision vector is then
        ``x_hat`` with ``x = scaling.unscale(x_hat)`` (:meth:`unscale`). ``None``:
        the QP is in the signals' own units.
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
    cost_h_theta: FloatArray
    cost_h0: float
    variables: dict[str, Block]
    parameters: dict[str, Block]
    constraints: dict[str, Block]
    variable_kinds: dict[str, str]
    modes: tuple[str, ...]
    horizon: int
    scaling: Scaling | None = None
    data_rows: dict[str, DataRows] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # one stacked map for q, l, u shared by every schedule: a single product per step
        self._map, self._map_index = compact_map(
            sp.vstack([self.Q_theta, self.L_theta, self.U_theta]), self.n + 2 * self.m
        )
        self._offset = np.concatenate([self.q0, self.l0, self.u0])
        self._q_map = evaluation_copy(self.Q_theta)
        self._cost_map = evaluation_copy(self.cost_R_theta)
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

    def encode_schedule(
        self, schedule: Sequence[str] | Sequence[int] | str | IntArray | None
    ) -> IntArray:
        """Mode indices, shape ``(horizon,)``, of a schedule given by names or indices.

        ``None`` means the first mode everywhere; a single mode name applies it
        to every step. An integer array of the right shape is checked and
        returned as is, as ``int64`` (the fast path for loops that encode
        schedules once).
        """
        if isinstance(schedule, np.ndarray) and schedule.dtype.kind in "iu":
            if schedule.shape != (self.horizon,) or not (
                0 <= schedule.min() and schedule.max() < len(self.modes)
            ):
                raise ModelError(
                    f"encoded schedule must be shaped ({self.horizon},) with entries in "
                    f"0..{len(self.modes) - 1}"
                )
            return schedule.astype(np.int64, copy=False)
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

    def vector_map(self, codes: IntArray) -> VectorMap:
        """The :class:`VectorMap` of the encoded schedule ``codes`` (its product is shared)."""
        active = np.ones(self.m, dtype=bool)
        active[self.conditional_rows[~self.active_conditional(codes)]] = False
        return VectorMap.build(
            self._map,
            self._map_index,
            self._offset,
            self.n,
            active & np.isfinite(self.l0),
            active & np.isfinite(self.u0),
            self.parameters,
        )

    def vectors(
        self, theta: FloatArray, codes: IntArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``q``, ``l``, ``u`` for the parameter vector ``theta`` and the schedule ``codes``.

        Raises
        ------
        ParameterError
            See :meth:`VectorMap.products`.
        """
        vector_map = self.vector_map(codes)
        return vector_map.vectors(vector_map.products(theta))

    def objective(self, x: FloatArray, theta: FloatArray) -> float:
        """Full cost of a decision vector ``x`` in the signals' units (see :meth:`unscale`).

        This is the problem's cost as declared (every term, constants included):
        ``sum_t r_t' W r_t`` of each quadratic term and ``sum_t w_t' r_t`` of each
        linear one, i.e. ``1/2 x'Px + q(theta)'x + constant(theta)`` of the
        unscaled QP (with a :attr:`scaling`, ``f_hat(x_hat) / c + constant(theta)``).
        Solvers report ``1/2 x'Px + q'x`` of the QP they are given only; the
        constant is :meth:`objective_constant`.
        """
        q = self.q0 + self._q_map @ theta
        if self.scaling is not None:
            x = self.scaling.scaled_variables(x)
        value = 0.5 * float(x @ (self.P @ x)) + float(q @ x)
        if self.scaling is not None:
            value /= self.scaling.cost
        return value + self.objective_constant(theta)

    def unscale(self, x: FloatArray, indices: IntArray | slice | None = None) -> FloatArray:
        """The decision vector in the signals' units from one of this QP (shape (n,)).

        The one place where solutions leave the scaled QP: without a
        :attr:`scaling`, ``x`` itself. With ``indices``, ``x`` holds only
        those entries of the decision vector (shape ``(len(indices),)``).
        """
        return x if self.scaling is None else self.scaling.unscale(x, indices)

    def unscale_duals(self, y: FloatArray) -> FloatArray:
        """Row multipliers (OSQP's convention) of the unscaled QP from this QP's (shape (m,))."""
        return y if self.scaling is None else self.scaling.unscale_duals(y)

    def scaled(self, scaling: Scaling) -> CompiledQP:
        """The same (unscaled) QP in the variables, rows and cost of ``scaling``.

        Raises
        ------
        ModelError
            When this QP is already scaled.
        """
        if self.scaling is not None:
            raise ModelError("the compiled QP is already scaled")
        P, A = scaling.scale_matrices(self.P, self.A)
        q0, Q_theta = scaling.scale_cost_map(self.q0, self.Q_theta)
        l0, L_theta = scaling.scale_row_map(self.l0, self.L_theta)
        u0, U_theta = scaling.scale_row_map(self.u0, self.U_theta)
        return replace(
            self,
            P=P,
            A=A,
            q0=q0,
            Q_theta=Q_theta,
            l0=l0,
            L_theta=L_theta,
            u0=u0,
            U_theta=U_theta,
            scaling=scaling,
        )

    def unscaled(self) -> CompiledQP:
        """The same QP in the signals' own units (``scaling`` ``None``; this QP if unscaled)."""
        if self.scaling is None:
            return self
        original = replace(self, scaling=None).scaled(self.scaling.inverse())
        return replace(original, scaling=None)

    def with_predictor(self, block: str, predictor: AffinePredictor) -> CompiledQP:
        """The QP with data block ``block``'s predictor replaced (same pattern of ``A``).

        Only the block's rows change: their values in ``A`` (on the pattern
        kept for the predictor's structure, :mod:`hybrid_deepc.compile.data_rows`),
        their parameter maps in ``L_theta``, ``U_theta`` (the history term)
        and their constant bounds in ``l0``, ``u0`` (the offset and constant
        parts), all scaled by this QP's :attr:`scaling`, which is kept (a QP
        compiled from scratch with ``"equilibrate"`` may scale differently;
        its solutions are the same). ``P``, ``q`` and everything else are shared.

        Parameters
        ----------
        block : str
            Name of a block declared with
            :meth:`~hybrid_deepc.model.HybridMPC.data_dynamics`.
        predictor : AffinePredictor
            Same ``m, p, t_ini, horizon``; zero wherever the block's compiled
            structure is.

        Returns
        -------
        CompiledQP
            A new compiled QP (this one is unchanged).

        Raises
        ------
        PredictorError
            On an unknown block, or a predictor of another layout or shape,
            with a non-finite entry, or non-zero outside the structure (naming
            the block and the shape or entry).
        """
        rows = self.data_rows.get(block)
        if rows is None:
            raise PredictorError(
                f"unknown data block '{block}'; data blocks: {sorted(self.data_rows)}"
            )
        values, Theta, c = rows.evaluate(rows.check(predictor))
        span = rows.rows
        # the block's rows are the equality ``output - prediction == 0``: l = u = -c - Theta theta
        bounds, maps = -c, -Theta
        A = self.A.copy()
        if self.scaling is not None:
            factors = self.scaling.rows[span]
            values = values * factors[rows.entry_rows] * self.scaling.variables[rows.entry_columns]
            bounds, maps = bounds * factors, maps * factors[:, None]
        A.data[rows.positions] = values
        l0, u0 = self.l0.copy(), self.u0.copy()
        l0[span] = bounds
        u0[span] = bounds
        return replace(
            self,
            A=A,
            l0=l0,
            u0=u0,
            L_theta=_with_rows(self.L_theta, span, sp.csr_matrix(maps)),
            U_theta=_with_rows(self.U_theta, span, sp.csr_matrix(maps)),
            data_rows={**self.data_rows, block: rows.with_predictor(predictor)},
        )

    def objective_constant(self, theta: FloatArray) -> float:
        """The part of the cost that does not depend on ``x``."""
        v = self._cost_map @ theta + self.cost_r0
        return float(v @ (self.cost_W @ v)) + float(self.cost_h_theta @ theta) + self.cost_h0

    def pack_parameters(
        self, values: Mapping[str, ArrayLike], theta: FloatArray | None = None
    ) -> FloatArray:
        """Write named parameter values into a parameter vector.

        Parameters
        ----------
        values : mapping of str to array_like
            Each value shaped like its parameter ``(steps, dim)``, or flat: a
            1-D array of ``steps * dim`` entries in time-major order (so
            ``(steps,)`` when ``dim == 1`` and ``(dim,)`` when ``steps == 1``),
            or a scalar for ``(1, 1)``.
        theta : numpy.ndarray, optional
            Vector to write into (modified in place); a new zero vector if omitted.

        Raises
        ------
        ParameterError
            On an unknown name, a wrong shape or a non-finite value (naming
            them); then nothing is written (all values or none).
        """
        checked = []
        for name, value in values.items():
            block = self.parameters.get(name)
            if block is None:
                raise ParameterError(
                    f"unknown parameter '{name}'; parameters: {sorted(self.parameters)}"
                )
            checked.append((block.indices, _checked_parameter(name, block, value)))
        theta = np.zeros(self.n_theta) if theta is None else theta
        for indices, flat in checked:
            theta[indices] = flat
        return theta

    def check_parameter(self, name: str, value: ArrayLike) -> FloatArray:
        """Validate one parameter value and return it flattened (time-major)."""
        return _checked_parameter(name, self.parameters[name], value)

    def unpack(self, x: FloatArray) -> dict[str, FloatArray]:
        """Split a decision vector into named signals shaped ``(steps, dim)`` (views)."""
        return {
            name: x[block.indices].reshape(block.shape) for name, block in self.variables.items()
        }


def _with_rows(matrix: sp.csr_matrix, rows: slice, block: sp.csr_matrix) -> sp.csr_matrix:
    """``matrix`` with its ``rows`` replaced by ``block``."""
    return sp.csr_matrix(
        sp.vstack([matrix[: rows.start], block, matrix[rows.stop :]], format="csr")
    )


def _checked_parameter(name: str, block: Block, value: ArrayLike) -> FloatArray:
    """``value`` of parameter ``name`` checked (shape, finiteness) and flattened (time-major)."""
    array = real_array(value, f"parameter '{name}'", ParameterError)
    steps, dim = block.shape
    if array.shape != block.shape and array.size == steps * dim and array.ndim <= 1:
        array = array.reshape(block.shape)
    if array.shape != block.shape:
        accepted = f"({steps * dim},)" + (" or a scalar" if steps * dim == 1 else ", time-major")
        raise ParameterError(
            f"parameter '{name}' must be shaped {block.shape} or flat {accepted}, "
            f"got shape {np.shape(value)}"
        )
    flat = array.ravel()
    if not all_finite(flat):
        step, channel = divmod(int(np.flatnonzero(~np.isfinite(flat))[0]), dim)
        raise _non_finite_error(name, step, channel)
    return flat


def compile_problem(problem: HybridMPC, scaling: ScalingMode = "signals") -> CompiledQP:
    """Compile a declared problem; see the module docstring.

    Parameters
    ----------
    problem : HybridMPC
    scaling : {"signals", "equilibrate", "off"}
        How to scale the QP (:mod:`hybrid_deepc.compile.scaling`):
        ``"signals"`` the variables by the signals' ``scale=`` hints or bounds,
        ``"equilibrate"`` that and a Ruiz equilibration of rows, columns and
        cost, ``"off"`` not at all. Solutions, multipliers and objectives are
        reported in the signals' units whichever is chosen.

    Raises
    ------
    ModelError
        On an empty problem or an unknown ``scaling``.
    """
    if scaling not in SCALING_MODES:
        raise ModelError(f"scaling must be one of {SCALING_MODES}, got {scaling!r}")
    n, n_theta = problem.n_variables, problem.n_parameters
    if n == 0:
        raise ModelError("the problem declares no decision variables")
    if not problem.constraints and not problem.costs and not problem.linear_costs:
        raise ModelError("the problem has neither constraints nor costs")
    A_blocks, L_blocks, U_blocks, l0, u0, steps, allowed, rows = [], [], [], [], [], [], [], []
    constraints: dict[str, Block] = {}
    row = 0
    equality = []
    data_rows: dict[str, DataRows] = {}
    data_constraints = {id(block.constraint): block for block in problem.data_blocks}
    for block in problem.constraints:
        expr = block.expr
        data_block = data_constraints.get(id(block))
        if data_block is None:
            X, Theta = pad_columns(expr.X, n), pad_columns(expr.Theta, n_theta)
            c = expr.c
        else:  # on the pattern of its predictor's structure, as every later update
            rows_of = DataRows.of(data_block, row, n, n_theta)
            values, Theta_dense, c = rows_of.evaluate(rows_of.check(data_block.predictor))
            X, Theta = rows_of.matrix(values, n), sp.csr_matrix(Theta_dense)
            data_rows[data_block.name] = rows_of
        A_blocks.append(X)
        finite_lower = np.isfinite(block.lower)
        finite_upper = np.isfinite(block.upper)
        L_blocks.append(-sp.diags(finite_lower.astype(float)) @ Theta)
        U_blocks.append(-sp.diags(finite_upper.astype(float)) @ Theta)
        l0.append(np.where(finite_lower, block.lower - c, -np.inf))
        u0.append(np.where(finite_upper, block.upper - c, np.inf))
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

    h_theta, h0 = np.zeros(n_theta), 0.0
    for linear in problem.linear_costs:
        # sum_t w_t' r_t with r = X x + Theta theta + c and w = W_theta theta + w0 (never
        # both theta-dependent: such terms are lifted by the model)
        expr, weight = linear.expr, linear.weight
        X, Theta = pad_columns(expr.X, n), pad_columns(expr.Theta, n_theta)
        W_theta = pad_columns(weight.Theta, n_theta)
        if Theta.nnz and W_theta.nnz:
            raise ModelError(
                f"linear cost '{linear.name}': its weight and its expression both depend on "
                "parameters (declare it with HybridMPC.minimize_linear, which lifts it)"
            )
        q0 += X.T @ weight.c
        Q_theta = Q_theta + (X.T @ W_theta).tocsr()
        h_theta += Theta.T @ weight.c + W_theta.T @ expr.c
        h0 += float(weight.c @ expr.c)

    variables = {
        name: Block(signal.indices, signal.shape) for name, signal in problem.signals.items()
    }
    parameters = {
        name: Block(parameter.indices, parameter.shape)
        for name, parameter in problem.parameters.items()
    }
    empty_rows = np.zeros(0, dtype=np.int64)
    A = sp.csc_matrix(sp.vstack(A_blocks, format="csr")) if A_blocks else sp.csc_matrix((0, n))
    compiled = CompiledQP(
        P=sp.csc_matrix(P),
        A=A,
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
        cost_h_theta=h_theta,
        cost_h0=h0,
        variables=variables,
        parameters=parameters,
        constraints=constraints,
        variable_kinds={name: signal.kind for name, signal in problem.signals.items()},
        modes=problem.modes,
        horizon=problem.horizon,
        data_rows={name: rows.located(A) for name, rows in data_rows.items()},
    )
    chosen = scaling_for(scaling, compiled.P, compiled.A, signal_magnitudes(problem))
    return compiled if chosen is None else compiled.scaled(chosen)
