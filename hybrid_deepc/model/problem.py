"""The declarative hybrid MPC problem.

A :class:`HybridMPC` collects signals over a horizon, parameters, constraints
(always on, or only in some modes of a per-step mode schedule), quadratic costs
and data-augmented blocks. :func:`hybrid_deepc.compile.compile_problem` turns it
into one sparse QP with a fixed sparsity pattern.

Mode schedule convention: a schedule assigns one mode to each step
``k = 0 .. horizon-1``. A constraint row that refers to step ``k`` is active
when the schedule's mode at ``k`` is one of the constraint's modes; rows that
refer to the terminal step ``horizon`` (only states have it) use the mode of
step ``horizon - 1``. Row ``t`` of a constraint refers to step ``start + t``
(``start`` defaults to 0, so ``F == 0`` on an auxiliary ``F`` with ``horizon``
steps uses the mode of each step, and ``z[1:] == ...`` can pass ``start=1``).

Example
-------
>>> mpc = HybridMPC(horizon=20, modes=("flight", "ground"), dt=0.005)
>>> z = mpc.state("z"); v = mpc.state("v"); u = mpc.input("u", lb=0.0, ub=30.0)
>>> F = mpc.auxiliary("F"); z0 = mpc.parameter("z0", dim=2)
>>> mpc.constrain(z[1:] == z[:-1] + mpc.dt * v[:-1])
>>> mpc.constrain(F == 0, when="flight")
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.data import Trajectory, hankel_mosaic, persistency_of_excitation
from hybrid_deepc.model.expressions import Affine, Constraint, ModelError, Parameter, Signal, hstack
from hybrid_deepc.predictors.affine import AffinePredictor
from hybrid_deepc.validation import positive_scalar, real_array, real_scalar


@dataclass
class ConstraintBlock:
    """Rows ``lower <= vec(expr) <= upper``, active in ``modes`` (None: always).

    Attributes
    ----------
    name : str
    expr : Affine
    lower, upper : numpy.ndarray, shape (expr.size,)
        Constant bounds (``-inf``/``+inf`` allowed).
    modes : frozenset of int or None
        Indices of the modes in which the rows are active; None for always.
    start : int
        Step that the first row refers to.
    """

    name: str
    expr: Affine
    lower: FloatArray
    upper: FloatArray
    modes: frozenset[int] | None
    start: int

    @property
    def row_steps(self) -> FloatArray:
        """Step index of every row, shape ``(expr.size,)``."""
        return np.repeat(self.start + np.arange(self.expr.steps), self.expr.dim)


@dataclass
class CostTerm:
    """``sum_t r_t' W r_t`` over the steps ``t`` of ``expr`` (``W`` symmetric PSD)."""

    name: str
    expr: Affine
    weight: FloatArray


@dataclass
class LinearCostTerm:
    """``sum_t w_t' r_t`` over the steps ``t`` of ``expr``.

    Attributes
    ----------
    name : str
    expr : Affine, shape (steps, dim)
    weight : Affine, shape (steps, dim)
        Constant or affine in the parameters only (never in the decision
        variables); when it depends on parameters, ``expr`` does not (a term
        whose weight and expression both do is lifted, see
        :meth:`HybridMPC.minimize_linear`).
    """

    name: str
    expr: Affine
    weight: Affine


@dataclass
class DataBlock:
    """A data-augmented block ``vec(y) = G_future vec(inputs) + G_ini [u_ini; y_ini] + offset``.

    Attributes
    ----------
    name : str
    predictor : AffinePredictor
        The predictor declared (the compiled QP may since hold another one:
        :meth:`~hybrid_deepc.control.MPCSolver.update_predictor`).
    u_ini, y_ini : Parameter or None
        History windows, shapes ``(t_ini, m)`` and ``(t_ini, p)``, named
        ``"<name>.u_ini"`` and ``"<name>.y_ini"``; None when ``t_ini = 0``.
    inputs : Affine, shape (horizon, m)
        The predictor's future inputs (stacked along the channels).
    output : Affine, shape (horizon, p)
    history : Affine or None, shape (1, (m + p) * t_ini)
        ``[vec(u_ini); vec(y_ini)]``; None when ``t_ini = 0``.
    constraint : ConstraintBlock
        The rows ``"<name>.prediction"``: ``output - prediction == 0``.
    """

    name: str
    predictor: AffinePredictor
    u_ini: Parameter | None
    y_ini: Parameter | None
    inputs: Affine
    output: Affine
    history: Affine | None
    constraint: ConstraintBlock


@dataclass
class DeePCBlock:
    """A DeePC block with its decision variables ``g`` and slacks.

    Attributes
    ----------
    name : str
    g : Signal, shape (1, columns)
        Weights of the Hankel columns.
    sigma : Signal or None, shape (1, p * t_ini)
        Slack on ``y_ini``; None when ``lambda_y`` is infinite (exact match).
    sigma_u : Signal or None, shape (1, m * t_ini)
        Slack on ``u_ini``; None unless ``u_ini_slack`` is given.
    u_ini, y_ini : Parameter
    """

    name: str
    g: Signal
    sigma: Signal | None
    u_ini: Parameter
    y_ini: Parameter
    sigma_u: Signal | None = None


Norm = Literal["l2", "l1"]


#: Range of a signal's ``scale=`` hint (a magnitude outside it is a unit error).
MIN_SCALE, MAX_SCALE = 1e-100, 1e100


class HybridMPC:
    """A contact-sequence-aware MPC problem declared signal by signal.

    Parameters
    ----------
    horizon : int
        Number of steps ``N``: states have ``N + 1`` steps, inputs ``N``.
    modes : sequence of str
        Names of the modes a schedule can assign to each step.
    dt : float, optional
        Time step (s), available as ``mpc.dt`` for writing dynamics.
    """

    def __init__(
        self, horizon: int, modes: Sequence[str] = ("default",), dt: float | None = None
    ) -> None:
        if not isinstance(horizon, int | np.integer) or horizon < 1:
            raise ModelError(f"horizon must be a positive integer, got {horizon!r}")
        if isinstance(modes, str):
            raise ModelError(
                f"modes must be a sequence of names, got the string {modes!r} "
                f"(write ({modes!r},) for one mode)"
            )
        modes = tuple(modes)
        if (
            not modes
            or not all(isinstance(mode, str) and mode for mode in modes)
            or len(set(modes)) != len(modes)
        ):
            raise ModelError(f"modes must be distinct non-empty names, got {modes!r}")
        self.horizon = int(horizon)
        self.modes = modes
        self.dt = None if dt is None else positive_scalar(dt, "dt", ModelError)
        self.n_variables = 0
        self.n_parameters = 0
        self.signals: dict[str, Signal] = {}
        self.parameters: dict[str, Parameter] = {}
        self.constraints: list[ConstraintBlock] = []
        self.costs: list[CostTerm] = []
        self.linear_costs: list[LinearCostTerm] = []
        self.data_blocks: list[DataBlock] = []
        self.deepc_blocks: list[DeePCBlock] = []

    # -- declarations ------------------------------------------------------------------

    def _check_name(self, name: str) -> None:
        if not isinstance(name, str) or not name:
            raise ModelError(f"names must be non-empty strings, got {name!r}")
        taken = set(self.signals) | set(self.parameters)
        taken |= {c.name for c in self.constraints} | {c.name for c in self.costs}
        taken |= {c.name for c in self.linear_costs}
        if name in taken:
            raise ModelError(f"name '{name}' is already used in this problem")

    def variable(
        self,
        name: str,
        steps: int,
        dim: int = 1,
        lb: ArrayLike | None = None,
        ub: ArrayLike | None = None,
        kind: str = "variable",
        scale: ArrayLike | None = None,
    ) -> Signal:
        """Declare a decision variable shaped ``(steps, dim)`` with optional constant bounds.

        Parameters
        ----------
        name : str
        steps, dim : int
        lb, ub : array_like, optional
            Constant bounds broadcast to ``(steps, dim)`` (in the signal's units).
        kind : {"variable", "state", "input", "auxiliary"}
        scale : array_like, optional
            Typical magnitude of the signal (its units), positive and finite,
            broadcast to ``(steps, dim)``: the compiler solves for
            ``signal / scale`` (:mod:`hybrid_deepc.compile.scaling`). Without
            it, a two-sided bound gives the magnitude ``max(|lb|, |ub|)``.
            Solutions are always reported in the signal's own units.

        Raises
        ------
        ModelError
            On a bad name, size, bound or scale (naming the signal).
        """
        self._check_name(name)
        for label, value in (("steps", steps), ("dim", dim)):
            if not isinstance(value, int | np.integer) or value < 1:
                raise ModelError(
                    f"signal '{name}': {label} must be a positive integer, got {value!r}"
                )
        self.n_variables += steps * dim
        signal = Signal(self, name, kind, int(steps), int(dim), self.n_variables - steps * dim)
        signal.scale = None if scale is None else self._scale(name, scale, signal)
        self.signals[name] = signal
        if lb is not None or ub is not None:
            lower = self._bound(name, "lb", lb, signal, -np.inf)
            upper = self._bound(name, "ub", ub, signal, np.inf)
            bad = np.flatnonzero(lower > upper)
            if bad.size:
                raise ModelError(f"signal '{name}': lb > ub at entry {int(bad[0])}")
            self.constraints.append(
                ConstraintBlock(f"{name}.bounds", signal, lower, upper, None, 0)
            )
            signal.bounds = (lower, upper)
        return signal

    @staticmethod
    def _broadcast(name: str, which: str, value: ArrayLike, signal: Signal) -> FloatArray:
        """``value`` (a real array) broadcast to ``signal``'s shape, flat and time-major."""
        array = real_array(value, f"signal '{name}': {which}", ModelError)
        try:
            return np.broadcast_to(array, signal.shape).ravel().copy()
        except ValueError:
            raise ModelError(
                f"signal '{name}': {which} of shape {array.shape} does not broadcast to "
                f"{signal.shape} (give a scalar, ({signal.shape[1]},) or {signal.shape})"
            ) from None

    @staticmethod
    def _scale(name: str, value: ArrayLike, signal: Signal) -> FloatArray:
        """The ``scale=`` hint of signal ``name`` checked and broadcast (flat, time-major)."""
        full = HybridMPC._broadcast(name, "scale", value, signal)
        bad = np.flatnonzero(~((full >= MIN_SCALE) & (full <= MAX_SCALE)))  # False on NaN
        if bad.size:
            step, channel = divmod(int(bad[0]), signal.shape[1])
            raise ModelError(
                f"signal '{name}': scale must be positive and finite, between {MIN_SCALE:g} "
                f"and {MAX_SCALE:g}, got {full[bad[0]]!r} at step {step}, channel {channel}"
            )
        return full

    @staticmethod
    def _bound(
        name: str, which: str, value: ArrayLike | None, signal: Signal, default: float
    ) -> FloatArray:
        if value is None:
            return np.full(signal.size, default)
        full = HybridMPC._broadcast(name, which, value, signal)
        if np.isnan(full).any():
            raise ModelError(f"signal '{name}': {which} has NaN")
        wrong = -default  # +inf as a lower bound, -inf as an upper one: nothing is feasible
        if (full == wrong).any():
            entry = int(np.flatnonzero(full == wrong)[0])
            raise ModelError(
                f"signal '{name}': {which} is {wrong} at entry {entry} (no value satisfies it)"
            )
        return full

    def state(
        self,
        name: str,
        dim: int = 1,
        lb: ArrayLike | None = None,
        ub: ArrayLike | None = None,
        scale: ArrayLike | None = None,
    ) -> Signal:
        """Declare a state: ``horizon + 1`` steps (``x_0 .. x_N``)."""
        return self.variable(name, self.horizon + 1, dim, lb, ub, kind="state", scale=scale)

    def input(
        self,
        name: str,
        dim: int = 1,
        lb: ArrayLike | None = None,
        ub: ArrayLike | None = None,
        scale: ArrayLike | None = None,
    ) -> Signal:
        """Declare an input: ``horizon`` steps (``u_0 .. u_{N-1}``)."""
        return self.variable(name, self.horizon, dim, lb, ub, kind="input", scale=scale)

    def auxiliary(
        self,
        name: str,
        dim: int = 1,
        lb: ArrayLike | None = None,
        ub: ArrayLike | None = None,
        steps: int | None = None,
        scale: ArrayLike | None = None,
    ) -> Signal:
        """Declare an auxiliary signal: ``horizon`` steps unless ``steps`` is given."""
        return self.variable(
            name, steps or self.horizon, dim, lb, ub, kind="auxiliary", scale=scale
        )

    def parameter(self, name: str, dim: int = 1, steps: int = 1) -> Parameter:
        """Declare a parameter shaped ``(steps, dim)``, set by name at solve time.

        A one-step parameter broadcasts over the steps of the expressions it is
        combined with; use ``steps=mpc.horizon`` (or ``+ 1``) for references.
        """
        self._check_name(name)
        for label, value in (("steps", steps), ("dim", dim)):
            if not isinstance(value, int | np.integer) or value < 1:
                raise ModelError(
                    f"parameter '{name}': {label} must be a positive integer, got {value!r}"
                )
        self.n_parameters += steps * dim
        parameter = Parameter(self, name, int(steps), int(dim), self.n_parameters - steps * dim)
        self.parameters[name] = parameter
        return parameter

    # -- constraints and costs ---------------------------------------------------------

    def _mode_set(self, when: str | Sequence[str] | None, what: str) -> frozenset[int] | None:
        if when is None:
            return None
        names = (when,) if isinstance(when, str) else tuple(when)
        if not names:
            raise ModelError(f"{what}: when= names no mode (omit it for all modes)")
        indices = []
        for mode in names:
            if mode not in self.modes:
                raise ModelError(
                    f"{what}: mode '{mode}' is not declared; declared modes: {self.modes}"
                )
            indices.append(self.modes.index(mode))
        return frozenset(indices)

    def _check_start(self, what: str, start: int, steps: int) -> int:
        if (
            not isinstance(start, int | np.integer)
            or isinstance(start, bool)
            or start < 0
            or start + steps > self.horizon + 1
        ):
            raise ModelError(
                f"{what}: start={start!r} with {steps} steps leaves the horizon 0..{self.horizon}"
            )
        return int(start)

    def constrain(
        self,
        constraint: Constraint,
        when: str | Sequence[str] | None = None,
        start: int = 0,
        name: str | None = None,
    ) -> ConstraintBlock:
        """Add ``expr == 0`` or ``expr <= 0`` (built with ``==``, ``<=``, ``>=``).

        Parameters
        ----------
        constraint : Constraint
        when : str or sequence of str, optional
            Modes in which the rows are active (all modes if omitted). Inactive
            rows stay in the QP with bounds ``(-inf, +inf)``.
        start : int
            Step that row 0 refers to (for the mode schedule).
        name : str, optional
            Name used in error messages and solution duals.
        """
        name = name or f"constraint{len(self.constraints)}"
        if not isinstance(constraint, Constraint):
            raise ModelError(
                f"constraint '{name}' must be built with ==, <= or >=, "
                f"got {type(constraint).__name__}"
            )
        expr = constraint.expr
        if expr.owner is not self:
            raise ModelError(f"constraint '{name}' uses expressions of another problem")
        if expr.is_constant:
            raise ModelError(f"constraint '{name}' does not involve any variable or parameter")
        self._check_name(name)
        start = self._check_start(f"constraint '{name}'", start, expr.steps)
        modes = self._mode_set(when, f"constraint '{name}'")
        lower = np.zeros(expr.size) if constraint.sense == "==" else np.full(expr.size, -np.inf)
        block = ConstraintBlock(name, expr, lower, np.zeros(expr.size), modes, start)
        self.constraints.append(block)
        return block

    def _cost_prologue(
        self,
        kind: str,
        expr: Affine,
        name: str | None,
        when: str | Sequence[str] | None,
        start: int,
    ) -> tuple[str, frozenset[int] | None, int]:
        """Name, mode set (None when every mode) and start of a new cost term, all checked."""
        name = name or f"cost{len(self.costs) + len(self.linear_costs)}"
        if not isinstance(expr, Affine) or expr.owner is not self:
            raise ModelError(f"{kind} '{name}' must be an expression of this problem")
        self._check_name(name)
        modes = self._mode_set(when, f"{kind} '{name}'")
        start = self._check_start(f"{kind} '{name}'", start, expr.steps)
        if modes is not None and len(modes) == len(self.modes):
            modes = None  # active in every mode: nothing to switch
        return name, modes, start

    def _lift(self, name: str, expr: Affine, modes: frozenset[int] | None, start: int) -> Signal:
        """A new auxiliary signal ``s`` that equals ``expr`` in ``modes`` and 0 in the others.

        Adds ``"<name>.lifted"`` (shaped like ``expr``) and the rows
        ``"<name>.active"``: ``s - expr == 0`` in ``modes`` (always when None) and
        ``"<name>.inactive"``: ``s == 0`` in the other modes, row ``t`` following
        the mode of step ``start + t``. Exactly one of the two holds at each step,
        so ``s`` is determined by the schedule and a cost on ``s`` is the cost on
        ``expr`` where it is active and 0 elsewhere, with ``P`` and ``A`` fixed.
        """
        lifted = self.variable(f"{name}.lifted", expr.steps, expr.dim, kind="auxiliary")
        active = None if modes is None else [self.modes[index] for index in sorted(modes)]
        self.constrain(lifted == expr, when=active, start=start, name=f"{name}.active")
        if modes is not None:
            others = [mode for index, mode in enumerate(self.modes) if index not in modes]
            self.constrain(lifted == 0.0, when=others, start=start, name=f"{name}.inactive")
        return lifted

    def minimize(
        self,
        expr: Affine,
        weight: ArrayLike = 1.0,
        when: str | Sequence[str] | None = None,
        start: int = 0,
        name: str | None = None,
    ) -> CostTerm:
        """Add ``sum_t r_t' W r_t`` for the rows ``r_t`` (steps) of ``expr``.

        Parameters
        ----------
        expr : Affine, shape (steps, dim)
            Residual, e.g. ``z - z_ref`` or ``u``; slice it for terminal costs
            (``z[-1:] - z_ref[-1:]``).
        weight : float, array of shape (dim,) or (dim, dim)
            Scalar, diagonal or full weight; must be symmetric positive semi-definite.
        when : str or sequence of str, optional
            Modes in which the term of a step counts (all modes if omitted): the
            term of row ``t`` counts when the schedule's mode at step
            ``start + t`` is one of them (step ``horizon`` follows the mode of
            step ``horizon - 1``, as constraint rows do).
        start : int
            Step that row 0 of ``expr`` refers to (only used with ``when``).
        name : str, optional

        Returns
        -------
        CostTerm
            The term as compiled: on ``expr`` itself, or with ``when`` on the
            lifted signal ``"<name>.lifted"``.

        Notes
        -----
        A mode-conditional term is lifted: a new auxiliary
        signal ``s`` shaped like ``expr`` carries the always-present cost
        ``sum_t s_t' W s_t``, and two mode-conditional equality rows tie it to
        the schedule, ``s - expr == 0`` in the ``when`` modes and ``s == 0`` in
        the others. It is exact, adds ``expr.size`` variables and
        ``2 * expr.size`` rows, and keeps ``P`` and ``A`` independent of the
        schedule (only bounds switch), so every backend and both forms solve it
        as they solve conditional constraints; the condensed form eliminates
        ``s`` (its dimension does not grow).
        """
        name, modes, start = self._cost_prologue("cost", expr, name, when, start)
        array = real_array(weight, f"cost '{name}': weight", ModelError)
        if array.ndim == 0:
            matrix = float(array) * np.eye(expr.dim)
        elif array.ndim == 1 and array.shape == (expr.dim,):
            matrix = np.diag(array)
        elif array.shape == (expr.dim, expr.dim):
            matrix = array
        else:
            raise ModelError(
                f"cost '{name}': weight of shape {array.shape} does not fit an expression "
                f"with {expr.dim} channel(s): give a scalar, shape ({expr.dim},) or "
                f"({expr.dim}, {expr.dim})"
            )
        if not np.isfinite(matrix).all():
            raise ModelError(f"cost '{name}': weight has NaN/inf")
        if not np.allclose(matrix, matrix.T, rtol=1e-12, atol=0.0):
            raise ModelError(f"cost '{name}': weight is not symmetric")
        smallest = float(np.linalg.eigvalsh(matrix)[0])
        if smallest < -1e-12 * max(1.0, float(np.abs(matrix).max())):
            raise ModelError(
                f"cost '{name}' is not convex: weight has a negative eigenvalue {smallest:.3g}"
            )
        residual = expr if modes is None else self._lift(name, expr, modes, start)
        term = CostTerm(name, residual, matrix)
        self.costs.append(term)
        return term

    def minimize_linear(
        self,
        expr: Affine,
        weight: ArrayLike | Affine,
        when: str | Sequence[str] | None = None,
        start: int = 0,
        name: str | None = None,
    ) -> LinearCostTerm:
        """Add the linear cost ``sum_t w_t' r_t`` for the rows ``r_t`` (steps) of ``expr``.

        Parameters
        ----------
        expr : Affine, shape (steps, dim)
        weight : float, array_like or Affine
            A constant broadcast to ``(steps, dim)`` (a scalar, shape ``(dim,)``
            or ``(steps, dim)``), or an expression of parameters only shaped
            ``(1, dim)`` or ``(steps, dim)`` (e.g. a price set at solve time).
        when : str or sequence of str, optional
            Modes in which the term of a step counts, as in :meth:`minimize`.
        start : int
            Step that row 0 of ``expr`` refers to (only used with ``when``).
        name : str, optional

        Returns
        -------
        LinearCostTerm

        Notes
        -----
        A linear cost is unbounded below unless constraints bound ``expr`` in
        the weight's direction. With ``when``, or when both ``weight`` and
        ``expr`` depend on parameters (their product would be quadratic in the
        parameters), ``expr`` is lifted into ``"<name>.lifted"`` as described
        in :meth:`minimize`, and the cost is ``sum_t w_t' s_t``.
        """
        name, modes, start = self._cost_prologue("linear cost", expr, name, when, start)
        what = f"linear cost '{name}': weight"
        if isinstance(weight, Affine):
            if weight.owner is not self:
                raise ModelError(f"{what} belongs to another problem")
            if weight.X.nnz:
                raise ModelError(f"{what} depends on decision variables (the cost is not linear)")
            coefficients = weight
        else:
            array = real_array(weight, what, ModelError)
            if array.ndim == 1 and array.shape != (expr.dim,):
                raise ModelError(
                    f"{what} of shape {array.shape} does not fit an expression with {expr.dim} "
                    f"channel(s): give a scalar, shape ({expr.dim},) or {expr.shape}"
                )
            coefficients = expr._constant(array)
        if coefficients.dim != expr.dim or coefficients.steps not in (1, expr.steps):
            raise ModelError(
                f"{what} of shape {coefficients.shape} does not fit '{expr.label}' of shape "
                f"{expr.shape}: give (1, {expr.dim}) or {expr.shape}"
            )
        coefficients = coefficients._repeat_steps(expr.steps)
        bilinear = coefficients.Theta.nnz > 0 and expr.Theta.nnz > 0
        residual = expr
        if modes is not None or bilinear:
            residual = self._lift(name, expr, modes, start)
        term = LinearCostTerm(name, residual, coefficients)
        self.linear_costs.append(term)
        return term

    def _minimize_l1(self, name: str, expr: Affine, weight: float) -> None:
        """Add ``weight * sum |vec(expr)|`` through a bound ``"<name>.bound"`` on ``|expr|``.

        The rows ``"<name>.upper"`` (``expr <= b``) and ``"<name>.lower"``
        (``-b <= expr``) and the linear cost ``weight * sum(b)``: at the optimum
        ``b = |expr|`` wherever ``weight > 0``.
        """
        bound = self.variable(f"{name}.bound", expr.steps, expr.dim, kind="auxiliary")
        self.constrain(expr <= bound, name=f"{name}.upper")
        self.constrain(expr >= -bound, name=f"{name}.lower")
        self.minimize_linear(bound, weight, name=name)

    def _penalise(self, name: str, expr: Affine, weight: float, norm: Norm) -> None:
        """``weight ||vec(expr)||^2`` (``"l2"``) or ``weight ||vec(expr)||_1`` (``"l1"``)."""
        if norm == "l2":
            self.minimize(expr, weight, name=name)
        else:
            self._minimize_l1(name, expr, weight)

    # -- data-driven blocks ------------------------------------------------------------

    def data_dynamics(
        self,
        name: str,
        predictor: AffinePredictor,
        inputs: Affine | Sequence[Affine],
        output: Affine,
    ) -> DataBlock:
        """Tie ``output`` to ``inputs`` through a predictor (data-augmented dynamics).

        Adds the always-active equality
        ``vec(output) = G_future vec(inputs) + G_ini [vec(u_ini); vec(y_ini)] + offset``
        named ``"<name>.prediction"``, where the history windows are new
        parameters ``"<name>.u_ini"`` (``(t_ini, m)``) and ``"<name>.y_ini"``
        (``(t_ini, p)``), absent when the predictor has no history
        (``t_ini = 0``, e.g. a :class:`~hybrid_deepc.predictors.StaticLaw`):
        ``G_ini`` times the history and the offset land in the bounds,
        ``G_future`` in the constraint matrix. The compiled matrix reserves an
        entry for every entry of ``G_future`` that the predictor's
        :attr:`~hybrid_deepc.predictors.AffinePredictor.structure` allows, so
        another predictor of the same layout and structure can replace it
        without recompiling
        (:meth:`~hybrid_deepc.control.MPCSolver.update_predictor`).

        Order: the windows are oldest sample first (row ``j`` is the sample
        ``t - t_ini + j``) and every vector is time-major, so column
        ``j * m + i`` of ``G_ini`` multiplies channel ``i`` of row ``j`` of
        ``u_ini`` and column ``m * t_ini + j * p + i`` channel ``i`` of row
        ``j`` of ``y_ini``; the columns of ``G_future`` multiply ``vec(inputs)``
        and the rows of ``G`` give ``vec(output)`` in the same order.

        The slack on ``y_ini`` is part of the predictor's fit, not of this
        block: ``DataTransitionMatrix.fit(..., lambda_y=numpy.inf)`` matches
        the history exactly (the least-squares limit). An L1 slack would make
        the prediction non-linear in the history; use :meth:`deepc` with
        ``slack="l1"`` for it.

        Parameters
        ----------
        name : str
        predictor : AffinePredictor
            E.g. a fitted :class:`~hybrid_deepc.predictors.DataTransitionMatrix`
            or a :class:`~hybrid_deepc.predictors.StaticLaw`.
        inputs : Affine or sequence of Affine
            The predictor's future inputs, ``predictor.horizon`` steps and ``m``
            channels in total (a sequence is stacked along the channels).
        output : Affine
            The predicted output, ``predictor.horizon`` steps, ``p`` channels.
        """
        if not isinstance(predictor, AffinePredictor):
            raise ModelError(
                f"data block '{name}': predictor must be an AffinePredictor (e.g. a fitted "
                f"DataTransitionMatrix), got {type(predictor).__name__}"
            )
        if any(block.name == name for block in self.data_blocks):
            raise ModelError(f"data block '{name}' is already declared in this problem")
        layout = predictor.layout
        stacked = hstack(list(inputs)) if isinstance(inputs, Sequence) else inputs
        self._check_block_shapes(name, "inputs", stacked, layout.horizon, layout.m)
        self._check_block_shapes(name, "output", output, layout.horizon, layout.p)
        prediction = stacked.map_stacked(
            predictor.G_future, layout.horizon, layout.p, f"G_future@{stacked.label}"
        ) + predictor.offset.reshape(layout.horizon, layout.p)
        u_ini = y_ini = history = None
        if layout.t_ini:
            u_ini = self.parameter(f"{name}.u_ini", dim=layout.m, steps=layout.t_ini)
            y_ini = self.parameter(f"{name}.y_ini", dim=layout.p, steps=layout.t_ini)
            history = hstack(
                [
                    u_ini.map_stacked(np.eye(u_ini.size), 1, u_ini.size, u_ini.name),
                    y_ini.map_stacked(np.eye(y_ini.size), 1, y_ini.size, y_ini.name),
                ]
            )
            prediction = prediction + history.map_stacked(
                predictor.G_ini, layout.horizon, layout.p, "G_ini@history"
            )
        constraint = self.constrain(output == prediction, name=f"{name}.prediction")
        block = DataBlock(name, predictor, u_ini, y_ini, stacked, output, history, constraint)
        self.data_blocks.append(block)
        return block

    def _check_block_shapes(
        self, block: str, what: str, expr: Affine, steps: int, dim: int
    ) -> None:
        if not isinstance(expr, Affine) or expr.owner is not self:
            raise ModelError(f"block '{block}': {what} must be expressions of this problem")
        if expr.shape != (steps, dim):
            raise ModelError(
                f"block '{block}': {what} must be shaped ({steps}, {dim}) to match the "
                f"predictor, got {expr.shape}"
            )

    def deepc(
        self,
        name: str,
        data: Trajectory | Sequence[Trajectory],
        t_ini: int,
        inputs: Affine | Sequence[Affine],
        outputs: Affine | Sequence[Affine],
        lambda_g: float = 1.0,
        lambda_y: float = 1e3,
        regularizer: Norm = "l2",
        slack: Norm = "l2",
        u_ini_slack: float | None = None,
    ) -> DeePCBlock:
        """Classic (regularised, slacked) DeePC with ``g`` as a decision variable.

        Adds the variable ``"<name>.g"`` (one entry per Hankel column), the
        parameters ``"<name>.u_ini"`` (``(t_ini, m)``) and ``"<name>.y_ini"``
        (``(t_ini, p)``), the equalities ``U_p g - sigma_u = u_ini``,
        ``Y_p g - sigma = y_ini``, ``U_f g = vec(inputs)``, ``Y_f g = vec(outputs)``
        and the costs ``lambda_g ||g||`` + ``lambda_y ||sigma||`` (+
        ``u_ini_slack ||sigma_u||``), each norm squared L2 or L1 (thesis eq. 2.11
        with ``"l2"``; PyDeePC's formulation with ``"l1"``). The slack
        ``"<name>.sigma"`` (``(1, p * t_ini)``) exists unless ``lambda_y`` is
        infinite, ``"<name>.sigma_u"`` (``(1, m * t_ini)``) only with
        ``u_ini_slack``.

        Parameters
        ----------
        data : Trajectory or sequence of Trajectory
            Hankel data (mosaic for several), persistently exciting of order
            ``t_ini + steps of inputs``.
        t_ini : int
        inputs, outputs : Affine or sequence of Affine
            Future inputs ``(steps, m)`` and outputs ``(steps, p)``.
        lambda_g : float
            Positive weight of the regulariser on ``g``.
        lambda_y : float
            Positive weight of the slack on ``y_ini``; ``numpy.inf`` matches
            ``y_ini`` exactly (an equality, no slack variable).
        regularizer : {"l2", "l1"}
            ``lambda_g ||g||_2^2`` or ``lambda_g ||g||_1``.
        slack : {"l2", "l1"}
            The norm of the slack penalties (``sigma`` and ``sigma_u``).
        u_ini_slack : float, optional
            Positive weight of a slack on ``u_ini``; None (default) or
            ``numpy.inf`` matches ``u_ini`` exactly.

        Notes
        -----
        An L1 term ``lambda ||v||_1`` is a linear cost ``lambda sum(b)`` on a new
        auxiliary ``"<term>.bound"`` shaped like ``v`` with the rows
        ``-b <= v <= b`` (``2 * size`` rows); the terms are named
        ``"<name>.g_regulariser"``, ``"<name>.slack_penalty"`` and
        ``"<name>.u_slack_penalty"``.
        """
        pieces = [data] if isinstance(data, Trajectory) else list(data)
        if not pieces or not all(isinstance(piece, Trajectory) for piece in pieces):
            raise ModelError(f"DeePC block '{name}': data must be Trajectory objects")
        u_future = hstack(list(inputs)) if isinstance(inputs, Sequence) else inputs
        y_future = hstack(list(outputs)) if isinstance(outputs, Sequence) else outputs
        m, p = pieces[0].m, pieces[0].p
        steps = u_future.steps
        self._check_block_shapes(name, "inputs", u_future, steps, m)
        self._check_block_shapes(name, "outputs", y_future, steps, p)
        what = f"DeePC block '{name}'"
        lambda_g = positive_scalar(lambda_g, f"{what}: lambda_g", ModelError)
        exact_y = _is_positive_infinity(lambda_y)
        if not exact_y:
            lambda_y = _slack_weight(lambda_y, f"{what}: lambda_y")
        u_weight = None
        if u_ini_slack is not None and not _is_positive_infinity(u_ini_slack):
            u_weight = _slack_weight(u_ini_slack, f"{what}: u_ini_slack")
        for label, norm in (("regularizer", regularizer), ("slack", slack)):
            if norm not in ("l2", "l1"):
                raise ModelError(f"{what}: {label} must be 'l2' or 'l1', got {norm!r}")
        depth = t_ini + steps
        report = persistency_of_excitation([piece.u for piece in pieces], depth)
        if not report.ok:
            raise report.error(f"DeePC block '{name}' (order t_ini + horizon = {depth})")
        hu = hankel_mosaic([piece.u for piece in pieces], depth)
        hy = hankel_mosaic([piece.y for piece in pieces], depth)
        columns = hu.shape[1]
        g = self.variable(f"{name}.g", steps=1, dim=columns)
        sigma = None if exact_y else self.variable(f"{name}.sigma", steps=1, dim=p * t_ini)
        sigma_u = None
        if u_weight is not None:
            sigma_u = self.variable(f"{name}.sigma_u", steps=1, dim=m * t_ini)
        u_ini = self.parameter(f"{name}.u_ini", dim=m, steps=t_ini)
        y_ini = self.parameter(f"{name}.y_ini", dim=p, steps=t_ini)

        def flat(expr: Affine) -> Affine:
            return expr.map_stacked(np.eye(expr.size), 1, expr.size, expr.label)

        split_u, split_y = m * t_ini, p * t_ini
        u_history = hu[:split_u] @ g if sigma_u is None else hu[:split_u] @ g - sigma_u
        y_history = hy[:split_y] @ g if sigma is None else hy[:split_y] @ g - sigma
        self.constrain(u_history == flat(u_ini), name=f"{name}.u_ini_fit")
        self.constrain(y_history == flat(y_ini), name=f"{name}.y_ini_fit")
        self.constrain(hu[split_u:] @ g == flat(u_future), name=f"{name}.u_future_fit")
        self.constrain(hy[split_y:] @ g == flat(y_future), name=f"{name}.y_future_fit")
        self._penalise(f"{name}.g_regulariser", g, lambda_g, regularizer)
        if sigma is not None:
            self._penalise(f"{name}.slack_penalty", sigma, lambda_y, slack)
        if sigma_u is not None and u_weight is not None:  # both or neither
            self._penalise(f"{name}.u_slack_penalty", sigma_u, u_weight, slack)
        block = DeePCBlock(name, g, sigma, u_ini, y_ini, sigma_u)
        self.deepc_blocks.append(block)
        return block


def _is_positive_infinity(value: object) -> bool:
    return isinstance(value, float | np.floating) and value == np.inf


def _slack_weight(value: object, what: str) -> float:
    """A finite positive slack weight; 0 gets a message pointing to ``numpy.inf``."""
    number = real_scalar(value, what, ModelError)
    if number == 0.0:
        raise ModelError(
            f"{what} must be positive: 0 would leave the slack free (the history ignored); "
            "numpy.inf matches the history exactly"
        )
    return positive_scalar(number, what, ModelError)
