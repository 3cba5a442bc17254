"""Linear data-driven predictors ``y_future = G b`` fitted from Hankel data.

Both predictors of this module solve the ridge regression (DESIGN.md, "The
math that must be right")

    G = argmin ||G Z - Y_f||^2 + rho ||G E||^2  =  Y_f Z' (Z Z' + rho E)^-1

where the columns of ``Z = [U_p; Y_p; U_f]`` and ``Y_f`` are the Hankel
columns of the data and ``E`` selects the ``Y_p`` rows:

* :class:`DataTransitionMatrix`: the slacked PEM-MPC closed form of the thesis
  (eqs. 2.12-2.14), ``rho = lambda_g / lambda_y``;
* :class:`LeastSquaresPredictor`: the subspace (SPC) predictor ``G = Y_f Z^+``,
  the ``rho -> 0`` limit (minimum-norm solution when ``Z`` is rank deficient).

The data enter only through the Gram sums ``Z Z'`` and ``Y_f Z'``, so a fit
costs time linear in the number of samples and :meth:`update` adds new
samples without rebuilding the Hankel matrix. Solving never forms an inverse:
a Cholesky solve of ``Z Z' + rho E`` when it is well conditioned; otherwise
(exact, noiseless data with a tiny ``rho``) a QR least-squares solve of the
equivalent augmented problem ``[Z'; sqrt(rho) E] G' = [Y_f'; 0]`` on the data
inside :meth:`fit`, or, inside :meth:`update` where only the Gram sums are
kept, a symmetric eigen-decomposition pseudo-solve.
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Sequence
from typing import Literal, Self

import numpy as np
import scipy.linalg

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.data import Trajectory, excitation_report, persistency_of_excitation
from hybrid_deepc.errors import DataError, PredictorError
from hybrid_deepc.predictors.affine import AffinePredictor
from hybrid_deepc.predictors.layout import PredictorLayout
from hybrid_deepc.validation import positive_scalar, real_scalar

SolveMethod = Literal["cholesky", "qr", "eigh"]

#: Reciprocal condition number of ``Z Z' + rho E`` (LAPACK ``dpocon`` estimate)
#: below which the Cholesky solve is not trusted and the QR / eigen fallback is used.
CHOLESKY_MIN_RCOND = 1e3 * np.finfo(float).eps


def _as_trajectories(trajectories: Trajectory | Sequence[Trajectory]) -> list[Trajectory]:
    items = [trajectories] if isinstance(trajectories, Trajectory) else list(trajectories)
    if not items:
        raise DataError("no trajectories given: need at least one Trajectory")
    for index, item in enumerate(items):
        if not isinstance(item, Trajectory):
            raise DataError(f"trajectories[{index}] is a {type(item).__name__}, not a Trajectory")
        if (item.m, item.p) != (items[0].m, items[0].p):
            raise DataError(
                f"trajectories[{index}] has (m, p) = ({item.m}, {item.p}), "
                f"trajectories[0] has ({items[0].m}, {items[0].p})"
            )
        if item.dt != items[0].dt:
            raise DataError(
                f"trajectories[{index}] has dt = {item.dt}, trajectories[0] has dt = {items[0].dt}"
            )
    return items


class LinearPredictor(AffinePredictor):
    """Common machinery of the Hankel-data predictors ``y_future = G b``.

    Use the subclasses' ``fit`` class methods to construct one. The fit has
    no offset (:attr:`offset` is zero) and a dense :attr:`structure`: data
    with a constant part belong in the inputs' nominal values, or in a
    :class:`~hybrid_deepc.predictors.law.StaticLaw` when memoryless.

    Attributes
    ----------
    layout : PredictorLayout
        Sizes ``m, p, t_ini, horizon`` and the layout of ``b``.
    dt : float or None
        Sampling period of the data (s).
    method : {"cholesky", "qr", "eigh"}
        How the last (re)fit was solved.
    """

    def __init__(
        self,
        layout: PredictorLayout,
        rho: float,
        dt: float | None,
        window: int | None,
        forgetting: float,
    ) -> None:
        rho = real_scalar(rho, "regularisation ratio rho", DataError)
        if not (np.isfinite(rho) and rho >= 0.0):
            raise DataError(f"regularisation ratio rho must be finite and >= 0, got {rho}")
        forgetting = real_scalar(forgetting, "forgetting factor", DataError)
        if window is not None and (not isinstance(window, int | np.integer) or window < 1):
            raise DataError(f"window must be a positive number of Hankel columns, got {window!r}")
        if not (0.0 < forgetting <= 1.0):
            raise DataError(f"forgetting factor must be in (0, 1], got {forgetting}")
        if window is not None and forgetting != 1.0:
            raise DataError("use either a sliding window or a forgetting factor, not both")
        self.layout = layout
        self.rho = float(rho)
        self.dt = dt
        self.window = window
        self.forgetting = float(forgetting)
        self.method: SolveMethod = "cholesky"
        size = layout.n_regressor + layout.n_output
        self._gram = np.zeros((size, size))
        self._regulariser = np.zeros(layout.n_regressor)
        self._regulariser[layout.y_past] = self.rho
        self._columns: deque[FloatArray] = deque()
        self._since_recompute = 0
        self._n_columns = 0.0
        self._tail_u = np.empty((0, layout.m))
        self._tail_y = np.empty((0, layout.p))
        self._G = np.zeros((layout.n_output, layout.n_regressor))

    # -- construction -------------------------------------------------------------------

    @classmethod
    def _from_data(
        cls,
        trajectories: Trajectory | Sequence[Trajectory],
        t_ini: int,
        horizon: int,
        rho: float,
        window: int | None,
        forgetting: float,
    ) -> Self:
        items = _as_trajectories(trajectories)
        if not isinstance(t_ini, int | np.integer) or isinstance(t_ini, bool) or t_ini < 1:
            raise DataError(f"predictor t_ini must be a positive integer, got {t_ini!r}")
        layout = PredictorLayout(items[0].m, items[0].p, t_ini, horizon)
        predictor = cls.__new__(cls)
        LinearPredictor.__init__(predictor, layout, rho, items[0].dt, window, forgetting)
        for index, item in enumerate(items):
            if len(item) < layout.depth:
                raise persistency_of_excitation(item.u, layout.depth).error(
                    f"trajectories[{index}] has {len(item)} samples, fewer than "
                    f"t_ini + horizon = {layout.depth}"
                )
        data = np.vstack([layout.data_columns(item.u, item.y) for item in items])
        if window is not None:
            data = data[-window:]
            predictor._columns.extend(data)
        weights = predictor.forgetting ** np.arange(data.shape[0] - 1, -1, -1.0)
        weighted = data * np.sqrt(weights)[:, None]
        with np.errstate(over="ignore", invalid="ignore"):  # overflow: _require_finite
            gram = weighted.T @ weighted
        count = float(weights.sum())
        predictor._require_excitation(gram, data.shape[0])
        predictor._G, predictor.method = predictor._solve(gram, count, weighted)
        predictor._gram = gram
        predictor._n_columns = count
        last = items[-1]
        predictor._tail_u = last.u[-(layout.depth - 1) :] if layout.depth > 1 else last.u[:0]
        predictor._tail_y = last.y[-(layout.depth - 1) :] if layout.depth > 1 else last.y[:0]
        return predictor

    def _solve(
        self, gram: FloatArray, count: float, data: FloatArray | None
    ) -> tuple[FloatArray, SolveMethod]:
        """Solve for ``G`` from the Gram sums of ``count`` columns (and the data rows if kept)."""
        G, method, _ = self._solve_conditioned(gram, count, data)
        return G, method

    def _solve_conditioned(
        self, gram: FloatArray, count: float, data: FloatArray | None
    ) -> tuple[FloatArray, SolveMethod, float]:
        """:meth:`_solve` and the reciprocal condition estimate of ``Z Z' + rho E``."""
        self._require_finite(gram)
        nz = self.layout.n_regressor
        regularised = gram[:nz, :nz] + np.diag(self._regulariser)
        cross = gram[nz:, :nz]
        try:
            factor = scipy.linalg.cho_factor(regularised, check_finite=False)
            norm = np.abs(regularised).sum(axis=0).max()
            rcond, _ = scipy.linalg.lapack.dpocon(factor[0], norm, uplo="L" if factor[1] else "U")
        except np.linalg.LinAlgError:
            rcond = 0.0
        if rcond >= CHOLESKY_MIN_RCOND:
            G = scipy.linalg.cho_solve(factor, cross.T, check_finite=False).T
            return G, "cholesky", float(rcond)
        self._require_excitation(gram, count)
        if data is not None:
            return self._solve_qr(data), "qr", float(rcond)
        return self._solve_eigh(regularised, cross), "eigh", float(rcond)

    @staticmethod
    def _require_finite(gram: FloatArray) -> None:
        """Raise :class:`DataError` when the Gram sums overflowed (data too large to square)."""
        if not np.isfinite(gram).all():
            raise DataError(
                "the data's Gram sums overflow (samples near or above 1e154 in magnitude): "
                "scale the data"
            )

    def _require_excitation(self, gram: FloatArray, count: float) -> None:
        """Raise :class:`NotPersistentlyExcitingError` unless the inputs are PE of order L."""
        self._require_finite(gram)
        rows = self.layout.input_rows
        report = excitation_report(
            gram[np.ix_(rows, rows)], self.layout.m, self.layout.depth, round(count)
        )
        if not report.ok:
            raise report.error(
                f"{type(self).__name__} (order t_ini + horizon = {self.layout.depth})"
            )

    def _solve_qr(self, data: FloatArray) -> FloatArray:
        nz = self.layout.n_regressor
        selected = np.flatnonzero(self._regulariser)
        penalty = np.zeros((selected.size, nz))
        penalty[np.arange(selected.size), selected] = np.sqrt(self._regulariser[selected])
        matrix = np.vstack([data[:, :nz], penalty])
        rhs = np.vstack([data[:, nz:], np.zeros((selected.size, self.layout.n_output))])
        solution, *_ = scipy.linalg.lstsq(matrix, rhs, lapack_driver="gelsy", check_finite=False)
        return solution.T

    @staticmethod
    def _solve_eigh(regularised: FloatArray, cross: FloatArray) -> FloatArray:
        eigenvalues, vectors = np.linalg.eigh(regularised)
        keep = eigenvalues > eigenvalues[-1] * regularised.shape[0] * np.finfo(float).eps
        basis = vectors[:, keep]
        return ((cross @ basis) / eigenvalues[keep]) @ basis.T

    # -- online data ----------------------------------------------------------------------

    def update(self, new_data: Trajectory, continues: bool = True) -> None:
        """Append samples and refit from the running Gram sums.

        Parameters
        ----------
        new_data : Trajectory
            New samples with the same ``m``, ``p`` (and ``dt``) as the fit.
        continues : bool
            True when ``new_data`` continues the last trajectory in time (new
            Hankel columns then span the boundary, using the last
            ``t_ini + horizon - 1`` samples kept from before); False to start a
            new piece of the mosaic.

        Notes
        -----
        With a forgetting factor ``lambda`` every older column's weight is
        multiplied by ``lambda`` for each new column. With a sliding window the
        oldest columns leave the Gram sums; the sums are recomputed exactly from
        the window buffer every ``window`` new columns so that rounding does not
        drift. The update is atomic: if the refit raises (e.g. the window is
        no longer persistently exciting), the predictor keeps its previous state.
        """
        (item,) = _as_trajectories([new_data])
        layout = self.layout
        if (item.m, item.p) != (layout.m, layout.p):
            raise DataError(
                f"new data has (m, p) = ({item.m}, {item.p}), the predictor has "
                f"({layout.m}, {layout.p})"
            )
        if item.dt != self.dt:
            raise DataError(f"new data has dt = {item.dt}, the predictor was fitted with {self.dt}")
        u = np.vstack([self._tail_u, item.u]) if continues else item.u
        y = np.vstack([self._tail_y, item.y]) if continues else item.y
        new = layout.data_columns(u, y)
        gram, count = self._gram, self._n_columns
        columns = self._columns
        if self.window is not None:
            columns = deque(self._columns)
            columns.extend(new)
            leaving = [columns.popleft() for _ in range(max(0, len(columns) - self.window))]
            since = self._since_recompute + new.shape[0]
            if since >= self.window:
                stacked = np.asarray(columns)
                gram, since = stacked.T @ stacked, 0
            else:
                gram = gram + new.T @ new
                if leaving:
                    old = np.asarray(leaving)
                    gram = gram - old.T @ old
            count = float(len(columns))
        else:
            weights = self.forgetting ** np.arange(new.shape[0] - 1, -1, -1.0)
            weighted = new * np.sqrt(weights)[:, None]
            decay = self.forgetting ** new.shape[0]
            with np.errstate(over="ignore", invalid="ignore"):  # overflow: _require_finite
                gram = decay * gram + weighted.T @ weighted
            count = decay * count + float(weights.sum())
        if new.shape[0]:
            G, method = self._solve(gram, count, None)
            self._G, self.method, self._gram, self._n_columns = G, method, gram, count
            self._columns = columns
            if self.window is not None:
                self._since_recompute = since
        keep = layout.depth - 1
        self._tail_u, self._tail_y = u[u.shape[0] - keep :], y[y.shape[0] - keep :]

    # -- prediction -----------------------------------------------------------------------

    @property
    def G(self) -> FloatArray:
        """The predictor matrix, shape ``(p * horizon, (m + p) * t_ini + m * horizon)``."""
        return self._G

    @property
    def n_columns(self) -> float:
        """Effective number of Hankel columns behind the fit (weighted by forgetting)."""
        return self._n_columns

    # -- refit hooks (hybrid_deepc.predictors.adaptation) -----------------------------------

    @property
    def sample_depth(self) -> int:
        """Consecutive samples behind one regression (Hankel) column: ``t_ini + horizon``."""
        return self.layout.depth

    @property
    def n_targets(self) -> int:
        """Entries of the target part of a column (``y_future``): ``p * horizon``."""
        return self.layout.n_output

    def regression_columns(self, u: FloatArray, y: FloatArray) -> FloatArray:
        """Hankel columns ``[b; y_future]`` of samples (:meth:`PredictorLayout.data_columns`)."""
        return self.layout.data_columns(u, y)

    def column_residuals(self, columns: FloatArray) -> FloatArray:
        """``y_future - G b`` of each column, shape ``(k, p * horizon)``."""
        nz = self.layout.n_regressor
        return columns[:, nz:] - columns[:, :nz] @ self._G.T

    def prior_gram(self) -> tuple[FloatArray | None, float]:
        """The Gram sums ``[Z; Y_f] [Z; Y_f]'`` behind the fit and their number of columns."""
        return self._gram, self._n_columns

    def from_gram(self, gram: FloatArray, count: float) -> tuple[LinearPredictor, float]:
        """The predictor of Gram sums (same layout and ``rho``) and the reciprocal condition.

        Parameters
        ----------
        gram : numpy.ndarray, shape (n_regressor + n_output, n_regressor + n_output)
        count : float
            Effective number of columns behind ``gram``.

        Returns
        -------
        predictor : LinearPredictor
            A new predictor (this one is unchanged).
        rcond : float
            LAPACK estimate of the reciprocal condition number of
            ``Z Z' + rho E`` (0 when it is not positive definite).

        Raises
        ------
        NotPersistentlyExcitingError
            When ``Z Z' + rho E`` is ill conditioned and the inputs are not
            persistently exciting.
        DataError
            When the Gram sums are not finite.
        """
        G, method, rcond = self._solve_conditioned(gram, count, None)
        predictor = copy.copy(self)
        predictor._G, predictor.method = G, method
        predictor._gram, predictor._n_columns = gram.copy(), float(count)
        predictor._columns = deque()
        return predictor, rcond


class DataTransitionMatrix(LinearPredictor):
    """Data transition matrix of the slacked PEM-MPC formulation (thesis eqs. 2.12-2.14).

    ``G = B W^-1 A' (A W^-1 A')^-1 = Y_f Z' (Z Z' + (lambda_g / lambda_y) E)^-1``.
    """

    @classmethod
    def fit(
        cls,
        trajectories: Trajectory | Sequence[Trajectory],
        t_ini: int,
        horizon: int,
        lambda_g: float = 1.0,
        lambda_y: float = 1.0,
        window: int | None = None,
        forgetting: float = 1.0,
    ) -> Self:
        """Fit from one trajectory or a list of them (mosaic Hankel).

        Parameters
        ----------
        trajectories : Trajectory or sequence of Trajectory
            Data, each at least ``t_ini + horizon`` samples long, same ``m, p, dt``.
        t_ini : int
            History length (samples).
        horizon : int
            Prediction horizon (samples).
        lambda_g : float
            Weight of ``||g||^2`` (> 0).
        lambda_y : float
            Weight of the slack ``||sigma_y||^2`` on ``y_ini`` (> 0). Only the
            ratio ``lambda_g / lambda_y`` matters; small ratios trust ``y_ini``
            (ratios down to 1e-12 on exact data are handled by the QR path).
            ``numpy.inf`` matches ``y_ini`` exactly: the ratio 0, the
            least-squares limit ``G = Y_f Z^+`` (the same ``G`` as
            :class:`LeastSquaresPredictor`).
        window : int, optional
            Keep only the last ``window`` Hankel columns (also for :meth:`update`).
        forgetting : float
            Exponential forgetting factor in (0, 1] per Hankel column.

        Raises
        ------
        NotPersistentlyExcitingError
            If the inputs are not persistently exciting of order ``t_ini + horizon``.
        DataError
            On malformed data or parameters.
        """
        lambda_g = positive_scalar(lambda_g, "lambda_g", DataError)
        lambda_y = real_scalar(lambda_y, "lambda_y", DataError)
        if lambda_y == 0.0:
            raise DataError(
                "lambda_y must be positive: 0 would leave the slack on y_ini free (the history "
                "ignored); lambda_y=numpy.inf matches y_ini exactly (the least-squares limit, "
                "also LeastSquaresPredictor.fit)"
            )
        if lambda_y != np.inf:
            lambda_y = positive_scalar(lambda_y, "lambda_y", DataError)
        return cls._from_data(trajectories, t_ini, horizon, lambda_g / lambda_y, window, forgetting)


class LeastSquaresPredictor(LinearPredictor):
    """Subspace (SPC) least-squares predictor ``G = Y_f Z^+``, the ``lambda -> 0`` limit."""

    @classmethod
    def fit(
        cls,
        trajectories: Trajectory | Sequence[Trajectory],
        t_ini: int,
        horizon: int,
        window: int | None = None,
        forgetting: float = 1.0,
    ) -> Self:
        """Fit from one trajectory or a list of them; see :meth:`DataTransitionMatrix.fit`."""
        return cls._from_data(trajectories, t_ini, horizon, 0.0, window, forgetting)


__all__ = [
    "CHOLESKY_MIN_RCOND",
    "DataTransitionMatrix",
    "LeastSquaresPredictor",
    "LinearPredictor",
    "PredictorError",
]
