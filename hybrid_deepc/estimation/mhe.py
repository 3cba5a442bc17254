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
channels), so the solver is never set up again.

Arrival cost: its mean ``xbar`` follows a Kalman filter that runs ``M - 1``
steps behind the window (prediction of the window's first state from all older
measurements); its weight is the inverse of the stationary predicted covariance
``Pinf`` (discrete algebraic Riccati equation), which keeps the QP's Hessian
fixed. Without active bounds and with every measurement present this equals the
full-information (batch) estimate with prior ``N(x0, Pinf)`` exactly. The
lagging filter uses only the channels that were measured; the QP weight stays
``Pinf`` (an approximation after missing data).

Until ``M`` measurements have arrived the estimator returns the Kalman filter's
filtered estimate (``EstimateResult.source == "kalman"``).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from itertools import combinations
from typing import Any, Literal

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from hybrid_deepc.backends import SolveStatus
from hybrid_deepc.control.solver import MPCSolver
from hybrid_deepc.data import FloatArray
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
        State estimate at the newest measurement.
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
        **settings: Any,
    ) -> None:
        if not isinstance(window, int) or window < 2:
            raise DataError(f"MHE window must be an integer >= 2, got {window!r}")
        n, p = model.n, model.p
        self.model = model
        self.window = window
        self.Q = self._covariance("Q", Q, n)
        self.R = self._covariance("R", R, p)
        if not np.allclose(self.R, np.diag(np.diag(self.R))):
            raise DataError("measurement covariance R must be diagonal")
        self.P_inf = scipy.linalg.solve_discrete_are(model.A.T, model.H.T, self.Q, self.R)
        self._x_pred = self._vector("x0", x0, n)
        self._P_pred = self.P_inf.copy() if P0 is None else self._covariance("P0", P0, n)
        self._inputs: deque[FloatArray] = deque(maxlen=window - 1)
        self._measurements: deque[FloatArray] = deque(maxlen=window)
        self.skipped_measurements = 0
        self._masks = [
            tuple(i in subset for i in range(p))
            for size in range(p + 1)
            for subset in combinations(range(p), size)
        ]
        self._codes = {mask: index for index, mask in enumerate(self._masks)}
        mpc = self._declare(lower, upper)
        self._solver = MPCSolver(mpc.compile(), solver, **settings)
        self._solver.set(x_bar=self._x_pred)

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

    def _declare(self, lower: ArrayLike | None, upper: ArrayLike | None) -> HybridMPC:
        model, M = self.model, self.window
        n, m, p = model.n, model.m, model.p
        mpc = HybridMPC(horizon=M, modes=tuple(_mode_name(mask) for mask in self._masks))
        x = mpc.variable("x", steps=M, dim=n, lb=lower, ub=upper, kind="state")
        w = mpc.variable("w", steps=M - 1, dim=n, kind="input")
        v = mpc.auxiliary("v", dim=p)
        u = mpc.parameter("u", dim=m, steps=M - 1)
        y = mpc.parameter("y", dim=p, steps=M)
        x_bar = mpc.parameter("x_bar", dim=n)
        mpc.constrain(x[1:] == model.A @ x[:-1] + model.B @ u + model.d + w, name="dynamics")
        for channel in range(p):
            modes = [_mode_name(mask) for mask in self._masks if mask[channel]]
            mpc.constrain(
                v[:, channel] == y[:, channel] - model.H[channel : channel + 1] @ x,
                when=modes,
                name=f"measurement{channel}",
            )
        mpc.minimize(x[:1] - x_bar, np.linalg.inv(self.P_inf), name="arrival")
        mpc.minimize(w, np.linalg.inv(self.Q), name="process")
        mpc.minimize(v, np.linalg.inv(self.R), name="measurement")
        return mpc

    def _kalman_update(
        self, x: FloatArray, P: FloatArray, y: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Measurement update with the finite channels of ``y`` only."""
        valid = np.isfinite(y)
        if not valid.any():
            return x, P
        H, R = self.model.H[valid], self.R[np.ix_(valid, valid)]
        gain = scipy.linalg.solve(H @ P @ H.T + R, H @ P, assume_a="pos").T
        return x + gain @ (y[valid] - H @ x), (np.eye(self.model.n) - gain @ H) @ P

    def _predict(
        self, x: FloatArray, P: FloatArray, u: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        model = self.model
        return model.A @ x + model.B @ u + model.d, model.A @ P @ model.A.T + self.Q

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
        model = self.model
        measurement = np.asarray(y, dtype=float).ravel()
        if measurement.shape != (model.p,):
            raise DataError(f"measurement 'y' must be shaped ({model.p},), got {np.shape(y)}")
        measurement = np.where(np.isfinite(measurement), measurement, np.nan)
        skipped = np.isnan(measurement)
        if self._measurements and u_previous is None:
            raise DataError("u_previous is required after the first measurement")
        u_new = self._vector("u_previous", u_previous, model.m) if self._measurements else None
        self.skipped_measurements += int(skipped.sum())
        if len(self._measurements) == self.window:
            # the window slides: the oldest measurement leaves it and enters the arrival filter
            oldest, first_input = self._measurements[0], self._inputs[0]
            x_filtered, P_filtered = self._kalman_update(self._x_pred, self._P_pred, oldest)
            self._x_pred, self._P_pred = self._predict(x_filtered, P_filtered, first_input)
        if u_new is not None:
            self._inputs.append(u_new)
        self._measurements.append(measurement)
        if len(self._measurements) < self.window:
            return EstimateResult(
                self._filtered_newest(), SolveStatus.SOLVED, "kalman", skipped, 0.0
            )
        window_y = np.array(self._measurements)
        schedule = np.array(
            [self._codes[tuple(np.isfinite(row))] for row in window_y], dtype=np.int64
        )
        self._solver.set(x_bar=self._x_pred, u=np.array(self._inputs), y=np.nan_to_num(window_y))
        solution = self._solver.solve(schedule=schedule)
        if not solution.found:
            return EstimateResult(
                self._filtered_newest(), solution.status, "kalman", skipped, solution.total_time
            )
        return EstimateResult(
            solution["x"][-1].copy(), solution.status, "mhe", skipped, solution.total_time
        )

    def _filtered_newest(self) -> FloatArray:
        """Kalman estimate of the newest state from the lagging filter and the window data."""
        x, P = self._x_pred, self._P_pred
        inputs = list(self._inputs)
        for index, measurement in enumerate(self._measurements):
            x, P = self._kalman_update(x, P, measurement)
            if index < len(inputs):
                x, P = self._predict(x, P, inputs[index])
        return x
