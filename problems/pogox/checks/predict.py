"""Prediction check of the data-augmented interaction dynamics (thesis Figure 3.3).

The data transition matrix is fitted on the cycles with desired-height levels
1.0 to 1.5 m and rolled along the held-out 1.6 m cycles: at every test step
with a full ``t_ini`` history it predicts the next ``horizon`` forces from the
measured history and the true future inputs. The static spring-damper model
(least squares on the same training data) predicts the same samples. Both
are scored by the NRMSE over the predicted samples that are in contact:
RMSE divided by the range of the actual force in contact.

Regularisation: only ``rho = lambda_g / lambda_y`` matters. The default
``lambda_g = 1``, ``lambda_y = 1e4`` (``rho = 1e-4``) trusts the measured
force history (noiseless simulation data) while keeping ``Z Z' + rho E``
well conditioned for the Cholesky solve; see the README for the scan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_deepc.data import Trajectory
from hybrid_deepc.errors import DataError
from hybrid_deepc.predictors import DataTransitionMatrix, LinearPredictor
from problems.pogox.data.dataset import PogoXDataset
from problems.pogox.data.interaction import (
    cycles_at_levels,
    interaction_signals,
    interaction_trajectories,
)
from problems.pogox.ground.spring_damper import SpringDamperModel
from problems.pogox.types import PogoXError

DEFAULT_LAMBDA_G = 1.0
DEFAULT_LAMBDA_Y = 1e4


@dataclass(frozen=True)
class RollingForecast:
    """Every ``horizon``-step forecast along a trajectory.

    Attributes
    ----------
    starts : numpy.ndarray, shape (W,)
        Index of the first predicted sample of each window.
    predicted : numpy.ndarray, shape (W, horizon)
        Data-transition-matrix forecasts of ``F`` (N).
    spring_damper : numpy.ndarray, shape (W, horizon)
        Spring-damper forces from the true future inputs (N).
    actual : numpy.ndarray, shape (W, horizon)
        True ``F`` (N).
    contact : numpy.ndarray of bool, shape (W, horizon)
        Whether each predicted sample is in contact.
    """

    starts: np.ndarray
    predicted: np.ndarray
    spring_damper: np.ndarray
    actual: np.ndarray
    contact: np.ndarray


def rolling_forecast(
    predictor: LinearPredictor,
    model: SpringDamperModel,
    trajectory: Trajectory,
    contact: np.ndarray,
) -> RollingForecast:
    """Roll a single-output predictor along a trajectory, one window per step.

    Parameters
    ----------
    predictor : LinearPredictor
        Fitted with ``m = 2`` inputs and ``p = 1`` output.
    model : SpringDamperModel
    trajectory : Trajectory
        Test data, at least ``t_ini + horizon`` long.
    contact : numpy.ndarray of bool, shape (T,)
        Contact flag of each sample.

    Returns
    -------
    RollingForecast
    """
    layout = predictor.layout
    if len(trajectory) < layout.depth:
        raise DataError(
            f"test trajectory has {len(trajectory)} samples, fewer than t_ini + horizon = "
            f"{layout.depth}"
        )
    columns = layout.data_columns(trajectory.u, trajectory.y)
    regressors = columns[:, : layout.n_regressor]
    u_future = regressors[:, layout.n_history :].reshape(-1, layout.horizon, layout.m)
    windows = np.lib.stride_tricks.sliding_window_view(np.asarray(contact, bool), layout.depth)
    return RollingForecast(
        starts=np.arange(columns.shape[0]) + layout.t_ini,
        predicted=regressors @ predictor.G.T,
        spring_damper=model.force(u_future),
        actual=columns[:, layout.n_regressor :],
        contact=windows[:, layout.t_ini :],
    )


def nrmse(predicted: np.ndarray, actual: np.ndarray, mask: np.ndarray, span: float) -> float:
    """RMSE over the masked entries divided by ``span`` (the range of the actual force)."""
    if not mask.any() or span <= 0:
        raise DataError("NRMSE needs at least one contact sample with a nonzero force range")
    return float(np.sqrt(np.mean((predicted[mask] - actual[mask]) ** 2)) / span)


@dataclass(frozen=True)
class PredictionReport:
    """Result of :func:`prediction_check` (JSON fields of ``pogox predict --json``)."""

    terrain: str
    t_ini: int
    horizon: int
    dac_nrmse: float
    spring_damper_nrmse: float
    samples_train: int
    samples_test: int


@dataclass(frozen=True)
class PredictionResult:
    """Everything :func:`prediction_check` computed.

    Attributes
    ----------
    report : PredictionReport
    forecast : RollingForecast
        Along the test data.
    model : SpringDamperModel
        The fitted spring-damper model.
    predictor : DataTransitionMatrix
        The fitted data transition matrix.
    test : Trajectory
        Contact-gated test data, ``u`` (T, 2), ``y`` (T, 1).
    contact : numpy.ndarray of bool, shape (T,)
        Contact flag of the test samples.
    """

    report: PredictionReport
    forecast: RollingForecast
    model: SpringDamperModel
    predictor: DataTransitionMatrix
    test: Trajectory
    contact: np.ndarray


def prediction_check(
    dataset: PogoXDataset,
    t_ini: int = 30,
    horizon: int = 10,
    train_levels: tuple[float, float] = (1.0, 1.5),
    test_levels: tuple[float, float] = (1.6, 1.6),
    lambda_g: float = DEFAULT_LAMBDA_G,
    lambda_y: float = DEFAULT_LAMBDA_Y,
) -> PredictionResult:
    """Fit on the training levels, roll along the test levels, score both models.

    Parameters
    ----------
    dataset : PogoXDataset
    t_ini, horizon : int
        History length and horizon (samples).
    train_levels, test_levels : tuple of float
        Inclusive ranges of desired-height levels (m) of the training and test cycles.
    lambda_g, lambda_y : float
        Regularisation weights of the data transition matrix.

    Returns
    -------
    PredictionResult

    Raises
    ------
    PogoXError
        If the training or test selection is empty, overlaps, or the test
        cycles are not contiguous.
    NotPersistentlyExcitingError
        If the training inputs are not rich enough for ``t_ini + horizon``.
    """
    train_cycles = cycles_at_levels(dataset, *train_levels)
    test_cycles = cycles_at_levels(dataset, *test_levels)
    if not train_cycles or not test_cycles:
        raise PogoXError(
            f"dataset has {len(train_cycles)} training cycles at {train_levels} m and "
            f"{len(test_cycles)} test cycles at {test_levels} m; both must be non-empty"
        )
    if train_cycles & test_cycles:
        raise PogoXError(f"training and test levels overlap: {train_levels} and {test_levels}")
    train = interaction_trajectories(dataset, train_cycles)
    test_segment, *others = dataset.segments(test_cycles)
    if others:
        raise PogoXError("the test cycles must be contiguous in time")
    u, y = interaction_signals(test_segment, dataset.z_nominal)
    test = Trajectory(u, y, dataset.dt)
    contact = test_segment["contact"].astype(bool)
    predictor = DataTransitionMatrix.fit(
        train, t_ini, horizon, lambda_g=lambda_g, lambda_y=lambda_y
    )
    model = SpringDamperModel.fit(train)
    forecast = rolling_forecast(predictor, model, test, contact)
    span = float(np.ptp(y[contact, 0]))
    report = PredictionReport(
        terrain=dataset.terrain,
        t_ini=t_ini,
        horizon=horizon,
        dac_nrmse=nrmse(forecast.predicted, forecast.actual, forecast.contact, span),
        spring_damper_nrmse=nrmse(forecast.spring_damper, forecast.actual, forecast.contact, span),
        samples_train=sum(len(t) for t in train),
        samples_test=len(test),
    )
    return PredictionResult(report, forecast, model, predictor, test, contact)
