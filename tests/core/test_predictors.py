"""Data transition matrix and least-squares predictors against independent references."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hybrid_deepc import (
    DataError,
    DataTransitionMatrix,
    LeastSquaresPredictor,
    NotPersistentlyExcitingError,
    PredictorError,
    Trajectory,
)
from tests.conftest import LTISystem

T_INI, HORIZON = 6, 10


def relative_error(actual: np.ndarray, expected: np.ndarray) -> float:
    return float(np.linalg.norm(actual - expected) / np.linalg.norm(expected))


def exact_data(system: LTISystem, steps: int, seed: int) -> Trajectory:
    u = np.random.default_rng(seed).standard_normal((steps, system.m))
    return Trajectory(u, system.simulate(u))


def noisy_data(steps: int, m: int, p: int, seed: int) -> Trajectory:
    rng = np.random.default_rng(seed)
    return Trajectory(rng.standard_normal((steps, m)), rng.standard_normal((steps, p)))


def split_hankel(trajectory: Trajectory, t_ini: int, horizon: int) -> tuple[np.ndarray, ...]:
    """U_p, Y_p, U_f, Y_f built column by column from the definition (no library code)."""
    depth = t_ini + horizon
    columns = len(trajectory) - depth + 1
    up = np.column_stack([trajectory.u[j : j + t_ini].ravel() for j in range(columns)])
    uf = np.column_stack([trajectory.u[j + t_ini : j + depth].ravel() for j in range(columns)])
    yp = np.column_stack([trajectory.y[j : j + t_ini].ravel() for j in range(columns)])
    yf = np.column_stack([trajectory.y[j + t_ini : j + depth].ravel() for j in range(columns)])
    return up, yp, uf, yf


@pytest.mark.parametrize(
    ("make", "kwargs"),
    [
        (DataTransitionMatrix.fit, {"lambda_g": 1e-6, "lambda_y": 1e6}),
        (DataTransitionMatrix.fit, {"lambda_g": 1e-4, "lambda_y": 1e4}),
        (DataTransitionMatrix.fit, {"lambda_g": 1.0, "lambda_y": np.inf}),
        (LeastSquaresPredictor.fit, {}),
    ],
)
def test_exact_lti_predictions_match_simulation(lti: LTISystem, make, kwargs) -> None:
    predictor = make(exact_data(lti, 400, seed=1), T_INI, HORIZON, **kwargs)
    for trial in range(5):
        u = np.random.default_rng(100 + trial).standard_normal((T_INI + HORIZON, lti.m))
        y = lti.simulate(u)
        predicted = predictor.predict(u[:T_INI], y[:T_INI], u[T_INI:])
        assert predicted.shape == (HORIZON, lti.p)
        assert relative_error(predicted, y[T_INI:]) < 1e-8


def test_exact_lti_from_a_mosaic_of_short_experiments(lti: LTISystem) -> None:
    pieces = [exact_data(lti, 40, seed=s) for s in range(12)]
    predictor = DataTransitionMatrix.fit(pieces, T_INI, HORIZON, lambda_g=1e-6, lambda_y=1e6)
    u = np.random.default_rng(5).standard_normal((T_INI + HORIZON, lti.m))
    y = lti.simulate(u)
    assert relative_error(predictor.predict(u[:T_INI], y[:T_INI], u[T_INI:]), y[T_INI:]) < 1e-8


@pytest.mark.parametrize(("lambda_g", "lambda_y"), [(1.0, 1.0), (0.5, 20.0), (3.0, 0.1)])
def test_closed_form_equals_qp_2_12_solved_by_cvxpy(lambda_g: float, lambda_y: float) -> None:
    m, p, t_ini, horizon = 2, 1, 3, 4
    data = noisy_data(60, m, p, seed=11)
    predictor = DataTransitionMatrix.fit(data, t_ini, horizon, lambda_g=lambda_g, lambda_y=lambda_y)
    up, yp, uf, yf = split_hankel(data, t_ini, horizon)
    rng = np.random.default_rng(12)
    for _ in range(3):
        u_ini = rng.standard_normal((t_ini, m))
        y_ini = rng.standard_normal((t_ini, p))
        u_future = rng.standard_normal((horizon, m))
        g = cp.Variable(up.shape[1])
        slack = cp.Variable(yp.shape[0])
        problem = cp.Problem(
            cp.Minimize(lambda_g * cp.sum_squares(g) + lambda_y * cp.sum_squares(slack)),
            [up @ g == u_ini.ravel(), yp @ g - slack == y_ini.ravel(), uf @ g == u_future.ravel()],
        )
        problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
        assert problem.status == cp.OPTIMAL
        reference = yf @ g.value
        predicted = predictor.predict(u_ini, y_ini, u_future).ravel()
        assert relative_error(predicted, reference) < 1e-6


def test_g_blocks_and_shapes() -> None:
    m, p, t_ini, horizon = 2, 1, 30, 20
    predictor = DataTransitionMatrix.fit(noisy_data(600, m, p, seed=0), t_ini, horizon)
    assert predictor.G.shape == (p * horizon, (m + p) * t_ini + m * horizon)
    np.testing.assert_array_equal(np.hstack([predictor.G_ini, predictor.G_future]), predictor.G)
    assert predictor.G_ini.shape == (p * horizon, (m + p) * t_ini)
    rng = np.random.default_rng(1)
    u_ini, y_ini = rng.standard_normal((t_ini, m)), rng.standard_normal((t_ini, p))
    u_future = rng.standard_normal((horizon, m))
    by_blocks = predictor.G_ini @ np.concatenate([u_ini.ravel(), y_ini.ravel()])
    by_blocks += predictor.G_future @ u_future.ravel()
    np.testing.assert_allclose(predictor.predict(u_ini, y_ini, u_future).ravel(), by_blocks)


@given(
    m=st.integers(1, 3),
    p=st.integers(1, 3),
    t_ini=st.integers(1, 5),
    horizon=st.integers(1, 5),
    seed=st.integers(0, 2**32 - 1),
)
def test_predictor_shapes_property(m: int, p: int, t_ini: int, horizon: int, seed: int) -> None:
    depth = t_ini + horizon
    data = noisy_data((m + 2) * depth + 20, m, p, seed)
    for predictor in (
        DataTransitionMatrix.fit(data, t_ini, horizon),
        LeastSquaresPredictor.fit(data, t_ini, horizon),
    ):
        assert predictor.G.shape == (p * horizon, (m + p) * t_ini + m * horizon)
        assert predictor.G_future.shape == (p * horizon, m * horizon)
        out = predictor.predict(np.zeros((t_ini, m)), np.zeros((t_ini, p)), np.ones((horizon, m)))
        assert out.shape == (horizon, p)
        assert np.isfinite(out).all()


def test_update_equals_fresh_fit_on_all_data() -> None:
    data = noisy_data(900, 2, 1, seed=3)
    first, rest = Trajectory(data.u[:500], data.y[:500]), data
    predictor = DataTransitionMatrix.fit(first, 30, 20)
    for start in range(500, 900, 40):
        predictor.update(Trajectory(rest.u[start : start + 40], rest.y[start : start + 40]))
    fresh = DataTransitionMatrix.fit(data, 30, 20)
    assert predictor.n_columns == fresh.n_columns
    assert relative_error(predictor.G, fresh.G) < 1e-8


def test_update_single_samples_equals_fresh_fit() -> None:
    data = noisy_data(400, 1, 2, seed=4)
    predictor = LeastSquaresPredictor.fit(Trajectory(data.u[:300], data.y[:300]), 8, 5)
    for k in range(300, 400):
        predictor.update(Trajectory(data.u[k : k + 1], data.y[k : k + 1]))
    fresh = LeastSquaresPredictor.fit(data, 8, 5)
    assert relative_error(predictor.G, fresh.G) < 1e-8


def test_update_new_piece_equals_mosaic_fit() -> None:
    a, b = noisy_data(300, 2, 1, seed=5), noisy_data(200, 2, 1, seed=6)
    predictor = DataTransitionMatrix.fit(a, 10, 5, lambda_g=0.1)
    predictor.update(b, continues=False)
    fresh = DataTransitionMatrix.fit([a, b], 10, 5, lambda_g=0.1)
    assert relative_error(predictor.G, fresh.G) < 1e-8


def test_sliding_window_keeps_only_recent_columns() -> None:
    data = noisy_data(1000, 2, 1, seed=7)
    window = 300
    predictor = DataTransitionMatrix.fit(
        Trajectory(data.u[:400], data.y[:400]), 10, 5, window=window
    )
    for start in range(400, 1000, 25):
        predictor.update(Trajectory(data.u[start : start + 25], data.y[start : start + 25]))
    depth = 15
    recent = Trajectory(data.u[-(window + depth - 1) :], data.y[-(window + depth - 1) :])
    fresh = DataTransitionMatrix.fit(recent, 10, 5)
    assert predictor.n_columns == window
    assert relative_error(predictor.G, fresh.G) < 1e-8


def test_forgetting_factor_matches_weighted_fit() -> None:
    data = noisy_data(600, 1, 1, seed=8)
    predictor = DataTransitionMatrix.fit(
        Trajectory(data.u[:350], data.y[:350]), 6, 4, forgetting=0.995
    )
    for start in range(350, 600, 50):
        predictor.update(Trajectory(data.u[start : start + 50], data.y[start : start + 50]))
    fresh = DataTransitionMatrix.fit(data, 6, 4, forgetting=0.995)
    assert relative_error(predictor.G, fresh.G) < 1e-8
    unforgetting = DataTransitionMatrix.fit(data, 6, 4)
    assert relative_error(predictor.G, unforgetting.G) > 1e-3


def test_update_on_exact_data_uses_gram_fallback_and_stays_accurate(lti: LTISystem) -> None:
    data = exact_data(lti, 500, seed=9)
    predictor = DataTransitionMatrix.fit(
        Trajectory(data.u[:400], data.y[:400]), T_INI, HORIZON, lambda_g=1e-6, lambda_y=1e6
    )
    assert predictor.method == "qr"
    predictor.update(Trajectory(data.u[400:], data.y[400:]))
    assert predictor.method == "eigh"
    u = np.random.default_rng(10).standard_normal((T_INI + HORIZON, lti.m))
    y = lti.simulate(u)
    assert relative_error(predictor.predict(u[:T_INI], y[:T_INI], u[T_INI:]), y[T_INI:]) < 1e-6


def test_constant_input_raises_with_rank_numbers() -> None:
    data = Trajectory(np.ones((300, 2)), np.random.default_rng(0).standard_normal((300, 1)))
    with pytest.raises(NotPersistentlyExcitingError, match="rank found 1, rank needed 32") as info:
        DataTransitionMatrix.fit(data, 6, 10)
    assert (info.value.rank, info.value.required) == (1, 32)


def test_too_few_samples_raise_with_rank_numbers() -> None:
    data = noisy_data(40, 2, 1, seed=0)  # 25 columns for order 16, rank 32 needed
    with pytest.raises(NotPersistentlyExcitingError, match="rank found 25, rank needed 32") as info:
        LeastSquaresPredictor.fit(data, 6, 10)
    assert info.value.additional_samples == 7
    with pytest.raises(NotPersistentlyExcitingError, match=r"trajectories\[0\] has 10 samples"):
        DataTransitionMatrix.fit(noisy_data(10, 2, 1, seed=0), 6, 10)


def test_update_that_loses_excitation_raises_and_keeps_state() -> None:
    data = noisy_data(80, 1, 1, seed=1)
    predictor = DataTransitionMatrix.fit(data, 3, 2, window=30)
    before = predictor.G.copy()
    with pytest.raises(NotPersistentlyExcitingError):
        predictor.update(Trajectory(np.ones(60), np.random.default_rng(2).standard_normal(60)))
    np.testing.assert_array_equal(predictor.G, before)


def test_nan_in_data_names_the_index() -> None:
    u = np.random.default_rng(0).standard_normal((100, 2))
    u[42, 0] = np.nan
    with pytest.raises(DataError, match="time index 42, channel 0"):
        DataTransitionMatrix.fit(Trajectory(u, np.zeros((100, 1))), 5, 5)


def test_predict_rejects_bad_windows() -> None:
    predictor = DataTransitionMatrix.fit(noisy_data(200, 2, 1, seed=0), 5, 4)
    with pytest.raises(PredictorError, match=r"'u_ini' must be shaped \(5, 2\)"):
        predictor.predict(np.zeros((4, 2)), np.zeros((5, 1)), np.zeros((4, 2)))
    y_ini = np.zeros((5, 1))
    y_ini[2, 0] = np.inf
    with pytest.raises(PredictorError, match="'y_ini' has a non-finite value"):
        predictor.predict(np.zeros((5, 2)), y_ini, np.zeros((4, 2)))


def test_bad_fit_arguments_raise() -> None:
    data = noisy_data(200, 2, 1, seed=0)
    with pytest.raises(DataError, match="lambda_g must be a positive"):
        DataTransitionMatrix.fit(data, 5, 4, lambda_g=0.0)
    with pytest.raises(DataError, match="t_ini must be a positive integer"):
        DataTransitionMatrix.fit(data, 0, 4)
    with pytest.raises(DataError, match=r"trajectories\[1\] has \(m, p\) = \(1, 1\)"):
        DataTransitionMatrix.fit([data, noisy_data(200, 1, 1, seed=1)], 5, 4)
    with pytest.raises(DataError, match="either a sliding window or a forgetting factor"):
        DataTransitionMatrix.fit(data, 5, 4, window=50, forgetting=0.9)


def test_an_infinite_lambda_y_is_the_least_squares_limit(lti: LTISystem) -> None:
    rng = np.random.default_rng(8)
    u = rng.standard_normal((300, lti.m))
    noisy = Trajectory(u, lti.simulate(u) + 0.05 * rng.standard_normal((300, lti.p)))
    exact_history = DataTransitionMatrix.fit(noisy, T_INI, HORIZON, lambda_y=np.inf)
    least_squares = LeastSquaresPredictor.fit(noisy, T_INI, HORIZON)
    up, yp, uf, yf = split_hankel(noisy, T_INI, HORIZON)
    ridge_free = yf @ np.linalg.pinv(np.vstack([up, yp, uf]))  # G = Y_f Z^+
    np.testing.assert_allclose(exact_history.G, ridge_free, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(exact_history.G, least_squares.G, rtol=1e-10, atol=1e-12)
    almost = DataTransitionMatrix.fit(noisy, T_INI, HORIZON, lambda_g=1.0, lambda_y=1e9)
    np.testing.assert_allclose(almost.G, exact_history.G, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("bad", [0.0, -1.0, -np.inf, np.nan])
def test_lambda_y_errors_point_to_the_exact_limit(bad: float) -> None:
    data = noisy_data(60, 1, 1, seed=2)
    match = "numpy.inf matches y_ini exactly" if bad == 0.0 else "lambda_y must be a positive"
    with pytest.raises(DataError, match=match):
        DataTransitionMatrix.fit(data, 2, 1, lambda_y=bad)
