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

import numpy as np
from numpy.typing import ArrayLike

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.data import Trajectory, hankel_mosaic, persistency_of_excitation
from hybrid_deepc.model.expressions import Affine, Constraint, ModelError, Parameter, Signal, hstack
from hybrid_deepc.predictors.linear import LinearPredictor
from hybrid_deepc.validation import positive_scalar, real_array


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
class DataBlock:
    """A data-augmented dynamics block ``y = G_future vec(inputs) + G_ini [u_ini; y_ini]``.

    Attributes
    ----------
    name : str
    predictor : LinearPredictor
    u_ini, y_ini : Parameter
        History windows, shapes ``(t_ini, m)`` and ``(t_ini, p)``, named
        ``"<name>.u_ini"`` and ``"<name>.y_ini"``.
    """

    name: str
    predictor: LinearPredictor
    u_ini: Parameter
    y_ini: Parameter


@dataclass
class DeePCBlock:
    """A DeePC block with its decision variables ``g`` and slack ``sigma``."""

    name: str
    g: Signal
    sigma: Signal
    u_ini: Parameter
    y_ini: Parameter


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
        self.data_blocks: list[DataBlock] = []
        self.deepc_blocks: list[DeePCBlock] = []

    # -- declarations ------------------------------------------------------------------

    def _check_name(self, name: str) -> None:
        if not isinstance(name, str) or not name:
            raise ModelError(f"names must be non-empty strings, got {name!r}")
        taken = set(self.signals) | set(self.parameters)
        taken |= {c.name for c in self.constraints} | {c.name for c in self.costs}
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
    def _scale(name: str, value: ArrayLike, signal: Signal) -> FloatArray:
        """The ``scale=`` hint of signal ``name`` checked and broadcast (flat, time-major)."""
        array = real_array(value, f"signal '{name}': scale", ModelError)
        try:
            full = np.broadcast_to(array, signal.shape).ravel().copy()
        except ValueError:
            raise ModelError(
                f"signal '{name}': scale of shape {array.shape} does not broadcast to "
                f"{signal.shape} (give a scalar, ({signal.shape[1]},) or {signal.shape})"
            ) from None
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
        array = real_array(value, f"signal '{name}': {which}", ModelError)
        try:
            full = np.broadcast_to(array, signal.shape).ravel().copy()
        except ValueError:
            raise ModelError(
                f"signal '{name}': {which} of shape {array.shape} does not broadcast to "
                f"{signal.shape}"
            ) from None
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
        indices = []
        for mode in names:
            if mode not in self.modes:
                raise ModelError(
                    f"{what}: mode '{mode}' is not declared; declared modes: {self.modes}"
                )
            indices.append(self.modes.index(mode))
        return frozenset(indices)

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
        if (
            not isinstance(start, int | np.integer)
            or start < 0
            or start + expr.steps > self.horizon + 1
        ):
            raise ModelError(
                f"constraint '{name}': start={start!r} with {expr.steps} steps leaves the "
                f"horizon 0..{self.horizon}"
            )
        modes = self._mode_set(when, f"constraint '{name}'")
        lower = np.zeros(expr.size) if constraint.sense == "==" else np.full(expr.size, -np.inf)
        block = ConstraintBlock(name, expr, lower, np.zeros(expr.size), modes, int(start))
        self.constraints.append(block)
        return block

    def minimize(self, expr: Affine, weight: ArrayLike = 1.0, name: str | None = None) -> CostTerm:
        """Add ``sum_t r_t' W r_t`` for the rows ``r_t`` (steps) of ``expr``.

        Parameters
        ----------
        expr : Affine, shape (steps, dim)
            Residual, e.g. ``z - z_ref`` or ``u``; slice it for terminal costs
            (``z[-1:] - z_ref[-1:]``).
        weight : float, array of shape (dim,) or (dim, dim)
            Scalar, diagonal or full weight; must be symmetric positive semi-definite.
        name : str, optional
        """
        name = name or f"cost{len(self.costs)}"
        if not isinstance(expr, Affine) or expr.owner is not self:
            raise ModelError(f"cost '{name}' must be an expression of this problem")
        self._check_name(name)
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
                f"with {expr.dim} channel(s)"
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
        term = CostTerm(name, expr, matrix)
        self.costs.append(term)
        return term

    # -- data-driven blocks ------------------------------------------------------------

    def data_dynamics(
        self,
        name: str,
        predictor: LinearPredictor,
        inputs: Affine | Sequence[Affine],
        output: Affine,
    ) -> DataBlock:
        """Tie ``output`` to ``inputs`` through a fitted predictor (data-augmented dynamics).

        Adds the always-active equality
        ``vec(output) = G_future vec(inputs) + G_ini [vec(u_ini); vec(y_ini)]``
        where the history windows are new parameters ``"<name>.u_ini"``
        (``(t_ini, m)``) and ``"<name>.y_ini"`` (``(t_ini, p)``): ``G_ini`` times the
        history lands in the bounds, ``G_future`` in the constraint matrix.

        Parameters
        ----------
        name : str
        predictor : LinearPredictor
            E.g. a fitted :class:`~hybrid_deepc.predictors.DataTransitionMatrix`.
        inputs : Affine or sequence of Affine
            The predictor's future inputs, ``predictor.horizon`` steps and ``m``
            channels in total (a sequence is stacked along the channels).
        output : Affine
            The predicted output, ``predictor.horizon`` steps, ``p`` channels.
        """
        if not isinstance(predictor, LinearPredictor):
            raise ModelError(
                f"data block '{name}': predictor must be a fitted LinearPredictor, got "
                f"{type(predictor).__name__}"
            )
        layout = predictor.layout
        stacked = hstack(list(inputs)) if isinstance(inputs, Sequence) else inputs
        self._check_block_shapes(name, "inputs", stacked, layout.horizon, layout.m)
        self._check_block_shapes(name, "output", output, layout.horizon, layout.p)
        u_ini = self.parameter(f"{name}.u_ini", dim=layout.m, steps=layout.t_ini)
        y_ini = self.parameter(f"{name}.y_ini", dim=layout.p, steps=layout.t_ini)
        history = hstack(
            [
                u_ini.map_stacked(np.eye(u_ini.size), 1, u_ini.size, u_ini.name),
                y_ini.map_stacked(np.eye(y_ini.size), 1, y_ini.size, y_ini.name),
            ]
        )
        prediction = stacked.map_stacked(
            predictor.G_future, layout.horizon, layout.p, f"G_future@{stacked.label}"
        ) + history.map_stacked(predictor.G_ini, layout.horizon, layout.p, "G_ini@history")
        self.constrain(output == prediction, name=f"{name}.prediction")
        block = DataBlock(name, predictor, u_ini, y_ini)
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
    ) -> DeePCBlock:
        """Classic (regularised, slacked) DeePC with ``g`` as a decision variable.

        Adds variables ``"<name>.g"`` (one entry per Hankel column) and
        ``"<name>.sigma"`` (slack on ``y_ini``), parameters ``"<name>.u_ini"``,
        ``"<name>.y_ini"``, the equalities ``U_p g = u_ini``,
        ``Y_p g - sigma = y_ini``, ``U_f g = vec(inputs)``, ``Y_f g = vec(outputs)``
        and the costs ``lambda_g ||g||^2 + lambda_y ||sigma||^2`` (thesis eq. 2.11).

        Parameters
        ----------
        data : Trajectory or sequence of Trajectory
            Hankel data (mosaic for several), persistently exciting of order
            ``t_ini + steps of inputs``.
        t_ini : int
        inputs, outputs : Affine or sequence of Affine
            Future inputs ``(steps, m)`` and outputs ``(steps, p)``.
        lambda_g, lambda_y : float
            Positive regularisation weights.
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
        lambda_g = positive_scalar(lambda_g, f"DeePC block '{name}': lambda_g", ModelError)
        lambda_y = positive_scalar(lambda_y, f"DeePC block '{name}': lambda_y", ModelError)
        depth = t_ini + steps
        report = persistency_of_excitation([piece.u for piece in pieces], depth)
        if not report.ok:
            raise report.error(f"DeePC block '{name}' (order t_ini + horizon = {depth})")
        hu = hankel_mosaic([piece.u for piece in pieces], depth)
        hy = hankel_mosaic([piece.y for piece in pieces], depth)
        columns = hu.shape[1]
        g = self.variable(f"{name}.g", steps=1, dim=columns)
        sigma = self.variable(f"{name}.sigma", steps=1, dim=p * t_ini)
        u_ini = self.parameter(f"{name}.u_ini", dim=m, steps=t_ini)
        y_ini = self.parameter(f"{name}.y_ini", dim=p, steps=t_ini)

        def flat(expr: Affine) -> Affine:
            return expr.map_stacked(np.eye(expr.size), 1, expr.size, expr.label)

        split_u, split_y = m * t_ini, p * t_ini
        self.constrain(hu[:split_u] @ g == flat(u_ini), name=f"{name}.u_ini_fit")
        self.constrain(hy[:split_y] @ g - sigma == flat(y_ini), name=f"{name}.y_ini_fit")
        self.constrain(hu[split_u:] @ g == flat(u_future), name=f"{name}.u_future_fit")
        self.constrain(hy[split_y:] @ g == flat(y_future), name=f"{name}.y_future_fit")
        self.minimize(g, lambda_g, name=f"{name}.g_regulariser")
        self.minimize(sigma, lambda_y, name=f"{name}.slack_penalty")
        block = DeePCBlock(name, g, sigma, u_ini, y_ini)
        self.deepc_blocks.append(block)
        return block
