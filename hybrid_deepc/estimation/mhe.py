"""Moving horizon estimation (MHE) of a linear model, written with the declarative layer.

Model, for steps ``j`` (known input ``u_j``, measurement ``y_j``)::

    x_{j+1} = A x_j + B u_j + d + w_j,     w_j ~ N(0, Q)
    y_j     = H x_j + v_j,                 v_j ~ N(0, R)

Over a window of the last ``M`` measurements ``y_{T-M+1} .. y_T`` the estimator
solves the QP::

    min  ||x_0 - xbar||^2_{Pinf^-1} + sum ||w_j||^2_{Q^-1} + sum ||v_j||^2_{R^-1}
    s.t. x_{j+1} = A x_j + B u_j + d + w_j,  lower <= x_j <= upper,
         v_j = y_j - H x_j   (only for measured channels)

and reports ``x_T``. It is one compiled QP: the measurements, inputs and the
arrival mean are parameters, and a missing or NaN measurement channel switches
its residual row off through the mode schedule (one mode per subset of measured
channels), so the QP's matrices never change. (OSQP only updates its bounds;
backends that cache one set-up per row pattern or schedule, such as PIQP,
Clarabel or DAQP's condensed form, set up once per new pattern of missing data
in the window.)

Scaling: the QP is written in whitened noise variables, ``w_j = L_Q wh_j`` with
``Q = L_Q L_Q'`` and ``v_j = R^(1/2) vh_j``, and in the states' deviations from
the window's *nominal* trajectory, scaled by their stationary standard
deviations: ``x_j = xnom_j + S xh_j`` with ``S = diag(Pinf)^(1/2)`` and
``xnom_0 = xbar``, ``xnom_{j+1} = A xnom_j + B u_j + d`` (the arrival mean
propagated with the known inputs). The dynamics and measurement rows are then
in units of their noise standard deviations, the Hessian is the identity except
for the arrival block (the inverse correlation matrix of ``Pinf``), a solver's
absolute tolerances mean the same for every channel (in physical units a 1e-3
tolerance on a 1 mm sensor is a whole standard deviation), and the optimum is
a few standard deviations from the origin whatever the size of the states.
(Scaled absolute states put it thousands of standard deviations out: the QP's
value ``1/2 x'Px + q'x`` was then -2.5e7 for a cost of 23, and OSQP at
``eps = 1e-10`` broke rows by 2e-7 relative, its objective 1e-5 off.) The
dynamics rows hold no parameter; the nominal trajectory enters the
measurement residuals (as the innovations ``y_j - H xnom_j``) and the state
bounds. The problem and its solution are the same as above; the signal ``x``
of the compiled QP is the scaled deviation ``xh`` and the parameter
``x_nom`` (shape ``(M, n)``) the nominal trajectory.

Arrival cost: its mean ``xbar`` follows a Kalman filter that runs ``M - 1``
steps behind the window (prediction of the window's first state from all older
measurements); its weight is the inverse of the stationary predicted covariance
``Pinf`` (discrete algebraic Riccati equation), which keeps the QP's Hessian
fixed. Without active bounds and with every measurement present this equals the
full-information (batch) estimate with prior ``N(x0, Pinf)`` exactly. The
lagging filter uses only the channels that were measured; the QP weight stays
``Pinf`` (an approximation after missing data).

Warm-up: until ``M`` measurements have arrived, and until the lagging
filter's predicted variances are at most ``warmup_ratio`` times those of
``Pinf`` (a prior ``P0`` much wider than ``Pinf``, such as an unknown sensor
bias or a missing first reading, would otherwise be weighted as if it were
``Pinf``), the estimator returns the Kalman filter's filtered estimate
(``EstimateResult.source == "kalman"``). Once the window solves, it goes on
solving until :meth:`~MovingHorizonEstimator.reset`. When a solve fails,
the documented fallback is the same filtered estimate from the lagging filter
through the window (``source == "kalman"``, ``status`` the failure). Every
reported state is projected onto the bounds: that removes the solver's
tolerance-level violations and keeps the (unconstrained) Kalman estimates
inside them.

Hot path: one update writes the newest measurement and input into
preallocated window arrays, writes the nominal trajectory (two matrix-vector
products) into a view of the solver's parameter vector
(:meth:`MPCSolver.parameter_view`), encodes the new window row's mode with a
bit-mask lookup, runs one Kalman step of the arrival filter (numpy only) and
solves; the only per-step input checks are the shapes and the finiteness of
the measurement (NaN marks a missing channel) and of the input.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from itertools import combinations
from typing import Any, Literal

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.backends import SolveStatus
from hybrid_deepc.compile import compile_problem
from hybrid_deepc.control.solver import MPCSolver
from hybrid_deepc.errors import DataError
from hybrid_deepc.model import HybridMPC


@dataclass(frozen=True)
class LinearModel:
    """``x+ = A x + B u + d``, ``y = H x`` (shapes ``(n,n)``, ``(n,m)``, ``(n,)``, ``(p,n)``)."""

    A: FloatArray
    B: FloatArray
    H: FloatArray
    d: FloatArray | None = None

    def __post_init__(self) -> None:
        n = np.shape(self.A)[0]
        for name, value, shape in (
            ("A", self.A, (n, n)),
            ("B", self.B, (n, np.shape(self.B)[1] if np.ndim(self.B) == 2 else -1)),
            ("H", self.H, (np.shape(self.H)[0] if np.ndim(self.H) == 2 else -1, n)),
        ):
            array = np.asarray(value, dtype=float)
            if array.shape != shape or not np.isfinite(array).all():
                raise DataError(f"model matrix '{name}' must be finite and shaped {shape}")
            object.__setattr__(self, name, array)
        d = np.zeros(n) if self.d is None else np.asarray(self.d, dtype=float)
        if d.shape != (n,) or not np.isfinite(d).all():
            raise DataError(f"model offset 'd' must be finite and shaped ({n},)")
        object.__setattr__(self, "d", d)

    @property
    def n(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    @property
    def m(self) -> int:
        """Input dimension."""
        return self.B.shape[1]

    @property
    def p(self) -> int:
        """Measurement dimension."""
        return self.H.shape[0]


@dataclass
class EstimateResult:
    """One estimator update.

    Attributes
    ----------
    x : numpy.ndarray, shape (n,)
        State estimate at the newest measurement, projected onto the bounds.
    status : SolveStatus
        MHE solve status (SOLVED for Kalman warm-up steps).
    source : {"mhe", "kalman"}
        Where ``x`` came from; ``"kalman"`` during warm-up and after a failed
        solve (the documented fallback: the lagging filter's prediction,
        propagated to the newest step with the known inputs).
    skipped : numpy.ndarray of bool, shape (p,)
        Channels of the newest measurement that were missing or NaN.
    solve_time : float
        Wall time of the QP solve call (s), 0 for Kalman steps.
    """

    x: FloatArray
    status: SolveStatus
    source: Literal["mhe", "kalman"]
    skipped: FloatArray
    solve_time: float


def _mode_name(measured: tuple[bool, ...]) -> str:
    return "measured:" + "".join("1" if flag else "0" for flag in measured)


class MovingHorizonEstimator:
    """MHE with a Kalman arrival cost; see the module docstring.

    Parameters
    ----------
    model : LinearModel
    window : int
        Number of measurements ``M`` in the window (>= 2).
    Q : array_like, shape (n, n)
        Process noise covariance (symmetric positive definite).
    R : array_like, shape (p, p)
        Measurement noise covariance (diagonal: channels are skipped independently).
    x0 : array_like, shape (n,)
        Prior mean of the first state.
    P0 : array_like, shape (n, n), optional
        Prior covariance; the stationary ``Pinf`` if omitted.
    lower, upper : array_like, shape (n,), optional
        State bounds (``-inf``/``inf`` for none), e.g. a non-negative force.
    solver : str
        Backend name; ``**settings`` pass through to it.
    solver_wrapper : callable, optional
        Called once with the window QP's :class:`~hybrid_deepc.control.MPCSolver`;
        the estimator then solves through what it returns (:attr:`solver`),
        which must offer the solver's ``solve``, ``parameter_view`` and
        ``compiled``: a wrapper that records or times every window QP, say.
    warmup_ratio : float
        The window starts solving once the lagging filter's predicted
        variances are within this factor of ``Pinf``'s (see the module docstring).

    Attributes
    ----------
    P_inf : numpy.ndarray, shape (n, n)
        Stationary predicted covariance, the arrival weight's inverse.
    lower, upper : numpy.ndarray, shape (n,)
        The state bounds (``-inf`` / ``inf`` where there is none).
    mode_channels : numpy.ndarray of bool, shape (n_modes, p)
        The channels each mode of the window QP measures (row ``k``: mode ``k``
        of ``solver.compiled.modes``; a window row's schedule code picks it).
    skipped_measurements : int
        Missing or NaN measurement channels since construction or :meth:`reset`.
    """

    def __init__(
        self,
        model: LinearModel,
        window: int,
        Q: ArrayLike,
        R: ArrayLike,
        x0: ArrayLike,
        P0: ArrayLike | None = None,
        lower: ArrayLike | None = None,
        upper: ArrayLike | None = None,
        solver: str = "osqp",
        warmup_ratio: float = 100.0,
        solver_wrapper: Callable[[MPCSolver], MPCSolver] | None = None,
        **settings: Any,
    ) -> None:
        if not isinstance(window, int) or window < 2:
            raise DataError(f"MHE window must be an integer >= 2, got {window!r}")
        if not warmup_ratio >= 1:
            raise DataError(f"warmup_ratio must be at least 1, got {warmup_ratio!r}")
        n, p = model.n, model.p
        self.model = model
        self._offset = np.asarray(model.d, dtype=float)  # (n,): LinearModel fills in zeros
        self.window = window
        self.Q = self._covariance("Q", Q, n)
        self.R = self._covariance("R", R, p)
        if not np.allclose(self.R, np.diag(np.diag(self.R))):
            raise DataError("measurement covariance R must be diagonal")
        self.P_inf = scipy.linalg.solve_discrete_are(model.A.T, model.H.T, self.Q, self.R)
        masks = [
            tuple(i in subset for i in range(p))
            for size in range(p + 1)
            for subset in combinations(range(p), size)
        ]
        # mode index of each measured-channel bit mask (bit i set: channel i measured)
        self._mode_of_bits = np.zeros(2**p, dtype=np.int64)
        for index, mask in enumerate(masks):
            self._mode_of_bits[sum(1 << i for i, flag in enumerate(mask) if flag)] = index
        self._bit_weights = 1 << np.arange(p)
        self.mode_channels = np.array(masks, dtype=bool).reshape(len(masks), p)
        self._scale = np.sqrt(np.diag(self.P_inf))
        self._variances = np.diag(self.R).copy()
        self._variance_limit = warmup_ratio * np.diag(self.P_inf)
        self.lower, self.upper = self._bounds(lower, upper, n)
        compiled = compile_problem(self._declare(masks))
        self._solver = MPCSolver(compiled, solver, **settings)
        if solver_wrapper is not None:
            self._solver = solver_wrapper(self._solver)
        # the window lives in the solver's parameter vector; rows fill up, then slide
        self._y = self._solver.parameter_view("y")
        self._x_nom = self._solver.parameter_view("x_nom").reshape(-1)
        self._u = np.zeros((window - 1, model.m))
        self._nominal = self._nominal_maps()
        self._measured = np.zeros((window, p), dtype=bool)
        self._schedule = np.zeros(window, dtype=np.int64)
        self._x_index = self._solver.compiled.variables["x"].indices
        self.reset(x0, P0)

    @property
    def solver(self) -> MPCSolver:
        """The window QP's solver (``setup_calls``, ``form``, ``solver_name``)."""
        return self._solver

    def reset(self, x0: ArrayLike, P0: ArrayLike | None = None) -> None:
        """Start over from the prior ``N(x0, P0)``, keeping the compiled QP and its solver.

        The window empties (the next ``window - 1`` updates are Kalman
        warm-up steps again) and ``skipped_measurements`` restarts at 0.

        Parameters
        ----------
        x0 : array_like, shape (n,)
            Prior mean of the next measurement's state.
        P0 : array_like, shape (n, n), optional
            Prior covariance; the stationary ``Pinf`` if omitted.
        """
        n = self.model.n
        self._x_pred = self._vector("x0", x0, n)
        self._P_pred = self.P_inf.copy() if P0 is None else self._covariance("P0", P0, n)
        self._count = 0
        self._solving = False
        self.skipped_measurements = 0

    @staticmethod
    def _covariance(name: str, value: ArrayLike, size: int) -> FloatArray:
        array = np.atleast_2d(np.asarray(value, dtype=float))
        if array.shape != (size, size) or not np.isfinite(array).all():
            raise DataError(f"covariance '{name}' must be finite and shaped ({size}, {size})")
        if not np.allclose(array, array.T) or np.linalg.eigvalsh(array)[0] <= 0:
            raise DataError(f"covariance '{name}' must be symmetric positive definite")
        return array

    @staticmethod
    def _vector(name: str, value: ArrayLike, size: int) -> FloatArray:
        array = np.asarray(value, dtype=float).ravel()
        if array.shape != (size,) or not np.isfinite(array).all():
            raise DataError(f"'{name}' must be finite and shaped ({size},), got {np.shape(value)}")
        return array

    @staticmethod
    def _bounds(
        lower: ArrayLike | None, upper: ArrayLike | None, size: int
    ) -> tuple[FloatArray, FloatArray]:
        """The state bounds as arrays of shape ``(size,)``, ``-inf``/``inf`` where absent."""
        bounds = []
        for name, value, absent in (("lower", lower, -np.inf), ("upper", upper, np.inf)):
            array = np.full(size, absent) if value is None else np.asarray(value, dtype=float)
            if array.shape != (size,) or np.isnan(array).any() or (array == -absent).any():
                raise DataError(
                    f"state bound '{name}' must be shaped ({size},) without NaN or {-absent}, "
                    f"got {value!r}"
                )
            bounds.append(array)
        if (bounds[0] > bounds[1]).any():
            index = int(np.flatnonzero(bounds[0] > bounds[1])[0])
            raise DataError(f"state bound 'lower' above 'upper' at index {index}")
        return bounds[0], bounds[1]

    def _declare(self, masks: list[tuple[bool, ...]]) -> HybridMPC:
        model, M = self.model, self.window
        n, p = model.n, model.p
        mpc = HybridMPC(horizon=M, modes=tuple(_mode_name(mask) for mask in masks))
        scale = self._scale
        x = mpc.variable("x", steps=M, dim=n, kind="state")  # (x_j - xnom_j) / scale
        w = mpc.variable("w", steps=M - 1, dim=n, kind="input")  # whitened: L_Q^-1 w_j
        v = mpc.auxiliary("v", dim=p)  # whitened: R^(-1/2) v_j
        y = mpc.parameter("y", dim=p, steps=M)
        x_nom = mpc.parameter("x_nom", dim=n, steps=M)
        L_inv = scipy.linalg.solve_triangular(np.linalg.cholesky(self.Q), np.eye(n), lower=True)
        mpc.constrain(
            (L_inv * scale) @ x[1:] - (L_inv @ model.A * scale) @ x[:-1] == w, name="dynamics"
        )
        std = np.sqrt(np.diag(self.R))
        for channel in range(p):
            modes = [_mode_name(mask) for mask in masks if mask[channel]]
            h = model.H[channel : channel + 1]
            mpc.constrain(
                v[:, channel] == (y[:, channel] - h @ x_nom - (h * scale) @ x) / std[channel],
                when=modes,
                name=f"measurement{channel}",
            )
        for name, values, sense in (("lower", self.lower, 1.0), ("upper", self.upper, -1.0)):
            for i in np.flatnonzero(np.isfinite(values)).tolist():
                deviation = sense * (scale[i] * x[:, i] + x_nom[:, i] - values[i])
                mpc.constrain(deviation >= 0.0, name=f"{name}{i}")
        weight = np.linalg.inv(self.P_inf) * np.outer(scale, scale)
        mpc.minimize(x[:1], weight, name="arrival")
        mpc.minimize(w, np.eye(n), name="process")
        mpc.minimize(v, np.eye(p), name="measurement")
        return mpc

    def _nominal_maps(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``xnom = F xbar + G u + c`` over the window, flattened step-major.

        Shapes ``(M n, n)``, ``(M n, (M-1) m)`` and ``(M n,)``: ``xnom_0 = xbar``,
        ``xnom_{j+1} = A xnom_j + B u_j + d`` (see the module docstring).
        """
        model, M = self.model, self.window
        n, m = model.n, model.m
        start = np.zeros((M, n, n))
        inputs = np.zeros((M, n, M - 1, m))
        offset = np.zeros((M, n))
        start[0] = np.eye(n)
        for j in range(1, M):
            start[j] = model.A @ start[j - 1]
            inputs[j] = np.einsum("ab,bcd->acd", model.A, inputs[j - 1])
            inputs[j, :, j - 1] = model.B
            offset[j] = model.A @ offset[j - 1] + self._offset
        return start.reshape(M * n, n), inputs.reshape(M * n, (M - 1) * m), offset.ravel()

    def _kalman_update(
        self, x: FloatArray, P: FloatArray, y: FloatArray, measured: NDArray[np.bool_]
    ) -> tuple[FloatArray, FloatArray]:
        """Measurement update with the measured channels of ``y`` only.

        ``R`` is diagonal, so the channels are processed one after the other
        (scalar innovations, no matrix inverse), exactly as one joint update.
        """
        H, variances = self.model.H, self._variances
        for channel in np.flatnonzero(measured):
            h = H[channel]
            Ph = P @ h
            gain = Ph / (h @ Ph + variances[channel])
            x = x + gain * (y[channel] - h @ x)
            P = P - gain[:, None] * Ph
        return x, P

    def _predict(
        self, x: FloatArray, P: FloatArray, u: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        model = self.model
        return model.A @ x + model.B @ u + self._offset, model.A @ P @ model.A.T + self.Q

    def update(self, u_previous: ArrayLike | None, y: ArrayLike) -> EstimateResult:
        """Take the input applied since the last update and the newest measurement.

        Parameters
        ----------
        u_previous : array_like, shape (m,), or None
            Input applied between the previous measurement and this one
            (``None`` for the very first measurement).
        y : array_like, shape (p,)
            Newest measurement; NaN (or inf) entries are missing channels: their
            residuals are switched off in the window and the Kalman update
            ignores them. Each is counted in ``skipped_measurements``.

        Returns
        -------
        EstimateResult
        """
        model, M = self.model, self.window
        measurement = np.asarray(y, dtype=float).ravel()
        if measurement.shape != (model.p,):
            raise DataError(f"measurement 'y' must be shaped ({model.p},), got {np.shape(y)}")
        measured = np.isfinite(measurement)
        if self._count:
            if u_previous is None:
                raise DataError("u_previous is required after the first measurement")
            u_new = np.asarray(u_previous, dtype=float).ravel()
            if u_new.shape != (model.m,) or not np.isfinite(u_new).all():
                u_new = self._vector("u_previous", u_previous, model.m)  # raises
        skipped = ~measured
        self.skipped_measurements += int(skipped.sum())
        row = self._count
        if row == M:
            # the window slides: the oldest measurement leaves it and enters the arrival filter
            x_filtered, P_filtered = self._kalman_update(
                self._x_pred, self._P_pred, self._y[0], self._measured[0]
            )
            self._x_pred, self._P_pred = self._predict(x_filtered, P_filtered, self._u[0])
            for window in (self._y, self._u, self._measured, self._schedule):
                window[:-1] = window[1:]
            row = M - 1
        else:
            self._count += 1
        if row:
            self._u[row - 1] = u_new
        self._y[row] = np.where(measured, measurement, 0.0)
        self._measured[row] = measured
        self._schedule[row] = self._mode_of_bits[self._bit_weights @ measured]
        if not self._solving:
            self._solving = self._count == M and bool(
                np.all(np.diag(self._P_pred) <= self._variance_limit)
            )
        if not self._solving:
            return EstimateResult(
                self._filtered_newest(), SolveStatus.SOLVED, "kalman", skipped, 0.0
            )
        start, inputs, offset = self._nominal
        np.matmul(start, self._x_pred, out=self._x_nom)
        self._x_nom += inputs @ self._u.reshape(-1)
        self._x_nom += offset
        solution = self._solver.solve(schedule=self._schedule)
        if not solution.found or solution.x is None:
            return EstimateResult(
                self._filtered_newest(), solution.status, "kalman", skipped, solution.total_time
            )
        deviation = solution.x[self._x_index][-model.n :] * self._scale
        x_newest = np.clip(self._x_nom[-model.n :] + deviation, self.lower, self.upper)
        return EstimateResult(x_newest, solution.status, "mhe", skipped, solution.total_time)

    def _filtered_newest(self) -> FloatArray:
        """Kalman estimate of the newest state from the lagging filter and the window data.

        Projected onto the state bounds.
        """
        x, P = self._x_pred, self._P_pred
        for index in range(self._count):
            x, P = self._kalman_update(x, P, self._y[index], self._measured[index])
            if index < self._count - 1:
                x, P = self._predict(x, P, self._u[index])
        return np.clip(x, self.lower, self.upper)
