"""Moving horizon estimation against exact and batch (full-information) references."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from hybrid_deepc.errors import DataError
from hybrid_deepc.estimation import LinearModel, MovingHorizonEstimator

pytestmark = pytest.mark.core  # needs only the core install

DT = 0.01
# height, velocity, accelerometer bias; measured: height and (acceleration-free) velocity + bias
MODEL = LinearModel(
    A=np.array([[1.0, DT, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
    B=np.array([[0.5 * DT**2], [DT], [0.0]]),
    H=np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]]),
    d=np.array([0.0, -9.81 * DT, 0.0]),
)
Q = np.diag([1e-8, 1e-6, 1e-8])
R = np.diag([1e-6, 1e-4])
TIGHT = {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True, "max_iter": 20000}


def simulate(
    steps: int, seed: int, noise: bool, start: tuple[float, float, float] = (1.0, 0.5, 0.2)
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.zeros((steps, 3))
    x[0] = start
    u = 9.81 + rng.normal(0.0, 2.0, (steps - 1, 1))
    for j in range(steps - 1):
        w = rng.multivariate_normal(np.zeros(3), Q) if noise else 0.0
        x[j + 1] = MODEL.A @ x[j] + MODEL.B @ u[j] + MODEL.d + w
    v = rng.multivariate_normal(np.zeros(2), R, steps) if noise else 0.0
    return x, u, x @ MODEL.H.T + v


def batch_estimate(u: np.ndarray, y: np.ndarray, x0: np.ndarray, P0: np.ndarray) -> np.ndarray:
    """Full-information weighted least squares over all steps (numpy only); returns x_T."""
    steps, n = y.shape[0], 3
    rows, rhs = [], []

    def add(weight: np.ndarray, block: np.ndarray, target: np.ndarray) -> None:
        root = np.linalg.cholesky(np.linalg.inv(weight)).T
        rows.append(root @ block)
        rhs.append(root @ target)

    select = lambda j: np.eye(n, n * steps, n * j)  # noqa: E731
    add(P0, select(0), x0)
    for j in range(steps - 1):
        add(Q, select(j + 1) - MODEL.A @ select(j), MODEL.B @ u[j] + MODEL.d)
    for j in range(steps):
        valid = np.isfinite(y[j])
        add(R[np.ix_(valid, valid)], MODEL.H[valid] @ select(j), y[j][valid])
    solution, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)
    return solution[-n:]


def run(estimator: MovingHorizonEstimator, u: np.ndarray, y: np.ndarray) -> list:
    results = [estimator.update(None, y[0])]
    results += [estimator.update(u[j - 1], y[j]) for j in range(1, y.shape[0])]
    return results


def test_exact_recovery_on_noiseless_data() -> None:
    x, u, y = simulate(40, seed=0, noise=False)
    estimator = MovingHorizonEstimator(MODEL, 10, Q, R, x0=x[0], **TIGHT)
    results = run(estimator, u, y)
    assert [r.source for r in results[9:]] == ["mhe"] * 31
    for j in range(9, 40):
        np.testing.assert_allclose(results[j].x, x[j], atol=1e-6)


def test_arrival_cost_recursion_matches_batch_full_information() -> None:
    x, u, y = simulate(25, seed=1, noise=True)
    x0 = x[0] + np.array([0.01, -0.02, 0.05])
    estimator = MovingHorizonEstimator(MODEL, 6, Q, R, x0=x0, **TIGHT)
    results = run(estimator, u, y)
    P_inf = scipy.linalg.solve_discrete_are(MODEL.A.T, MODEL.H.T, Q, R)
    for T in range(5, 25):
        expected = batch_estimate(u[:T], y[: T + 1], x0, P_inf)
        np.testing.assert_allclose(results[T].x, expected, rtol=1e-5, atol=1e-6)


def test_states_far_from_the_origin_in_noise_units_are_estimated_at_default_settings() -> None:
    """Heights of 1 km on a 1 mm sensor: the window QP's optimum is a few standard deviations
    from its origin (deviations from the nominal trajectory), not 1e6 of them, so OSQP at the
    backend's defaults, its answer residual-checked, gives the batch estimate (was: scaled
    absolute states, a QP value of -1e12 cancelling against the data's constant)."""
    x, u, y = simulate(30, seed=7, noise=True, start=(1000.0, 0.5, 0.2))
    x0 = x[0] + np.array([0.001, -0.002, 0.005])
    estimator = MovingHorizonEstimator(MODEL, 6, Q, R, x0=x0, verify_residuals=True)
    results = run(estimator, u, y)
    assert [r.source for r in results[5:]] == ["mhe"] * 25
    P_inf = scipy.linalg.solve_discrete_are(MODEL.A.T, MODEL.H.T, Q, R)
    for T in range(5, 30):
        expected = batch_estimate(u[:T], y[: T + 1], x0, P_inf)
        np.testing.assert_allclose(results[T].x, expected, rtol=1e-9, atol=1e-5)


def test_missing_measurements_are_skipped_and_counted() -> None:
    x, u, y = simulate(20, seed=2, noise=True)
    y = y.copy()
    y[12, 0] = np.nan
    y[15, 1] = np.inf
    y[16] = np.nan
    x0 = x[0]
    estimator = MovingHorizonEstimator(MODEL, 6, Q, R, x0=x0, **TIGHT)
    results = run(estimator, u, y)
    assert estimator.skipped_measurements == 4
    assert results[12].skipped.tolist() == [True, False]
    P_inf = scipy.linalg.solve_discrete_are(MODEL.A.T, MODEL.H.T, Q, R)
    for T in (12, 14, 16):  # windows that still hold the missing channels
        expected = batch_estimate(u[:T], np.where(np.isinf(y), np.nan, y)[: T + 1], x0, P_inf)
        np.testing.assert_allclose(results[T].x, expected, rtol=1e-4, atol=1e-5)
    assert all(np.isfinite(r.x).all() for r in results)


def test_state_bounds_hold() -> None:
    x, u, y = simulate(60, seed=3, noise=True)
    y = y.copy()
    y[:, 1] -= 3.0  # pushes the bias estimate negative
    bounded = MovingHorizonEstimator(
        MODEL, 8, Q, R, x0=x[0], lower=[-np.inf, -np.inf, 0.0], **TIGHT
    )
    free = MovingHorizonEstimator(MODEL, 8, Q, R, x0=x[0], **TIGHT)
    with_bound, without = run(bounded, u, y), run(free, u, y)
    mhe = [r for r in with_bound if r.source == "mhe"]
    assert len(mhe) == 53
    assert min(r.x[2] for r in mhe) >= -1e-7
    assert without[-1].x[2] < -0.5  # unconstrained, the bias goes clearly negative
    assert with_bound[-1].x[2] == pytest.approx(0.0, abs=1e-6)  # the bound is active


def test_bad_arguments_raise() -> None:
    with pytest.raises(DataError, match="window must be an integer >= 2"):
        MovingHorizonEstimator(MODEL, 1, Q, R, x0=np.zeros(3))
    with pytest.raises(DataError, match="covariance 'R' must be finite and shaped"):
        MovingHorizonEstimator(MODEL, 5, Q, np.eye(3), x0=np.zeros(3))
    for bounds, message in (
        ({"lower": [0.0, 0.0]}, r"state bound 'lower' must be shaped \(3,\)"),
        ({"upper": [np.nan, 0.0, 1.0]}, "state bound 'upper' .* without NaN"),
        ({"lower": [np.inf, 0.0, 0.0]}, "state bound 'lower' .* without NaN or inf"),
        ({"upper": [-np.inf, 0.0, 0.0]}, "state bound 'upper' .* without NaN or -inf"),
        ({"lower": [0.0, 2.0, 0.0], "upper": [1.0, 1.0, 1.0]}, "'lower' above 'upper' at index 1"),
    ):
        with pytest.raises(DataError, match=message):
            MovingHorizonEstimator(MODEL, 5, Q, R, x0=np.zeros(3), **bounds)
    estimator = MovingHorizonEstimator(MODEL, 5, Q, R, x0=np.zeros(3))
    estimator.update(None, [1.0, 0.0])
    with pytest.raises(DataError, match="u_previous is required"):
        estimator.update(None, [1.0, 0.0])
    with pytest.raises(DataError, match=r"'u_previous' must be finite"):
        estimator.update([np.nan], [1.0, 0.0])


def test_reset_restarts_from_a_new_prior_with_the_same_solver() -> None:
    x, u, y = simulate(30, seed=4, noise=True)
    reused = MovingHorizonEstimator(MODEL, 6, Q, R, x0=x[0] + 1.0, **TIGHT)
    run(reused, u, y)
    reused.reset(x[0])
    fresh = MovingHorizonEstimator(MODEL, 6, Q, R, x0=x[0], **TIGHT)
    again, expected = run(reused, u, y), run(fresh, u, y)
    np.testing.assert_allclose([r.x for r in again], [r.x for r in expected], atol=1e-8)
    assert reused.solver.setup_calls == 1


def test_a_wide_prior_keeps_the_kalman_estimate_until_the_filter_has_narrowed() -> None:
    x, u, y = simulate(40, seed=5, noise=True)
    P0 = np.diag([1.0, 1.0, 1.0])  # far wider than P_inf
    wide = MovingHorizonEstimator(MODEL, 6, Q, R, x0=x[0], P0=P0, **TIGHT)
    results = run(wide, u, y)
    sources = [r.source for r in results]
    first = sources.index("mhe")
    assert first > 5 and set(sources[first:]) == {"mhe"}
    ratios = np.diag(wide._P_pred) / np.diag(wide.P_inf)
    assert ratios.max() <= 100.0
    eager = MovingHorizonEstimator(MODEL, 6, Q, R, x0=x[0], P0=P0, warmup_ratio=np.inf, **TIGHT)
    assert [r.source for r in run(eager, u, y)].index("mhe") == 5
    with pytest.raises(DataError, match="warmup_ratio must be at least 1"):
        MovingHorizonEstimator(MODEL, 6, Q, R, x0=x[0], warmup_ratio=0.5)


def test_kalman_estimates_are_projected_onto_the_bounds() -> None:
    x, u, y = simulate(8, seed=6, noise=True)
    y = y.copy()
    y[:, 1] -= 30.0  # the filtered bias goes negative
    free = run(MovingHorizonEstimator(MODEL, 6, Q, R, x0=x[0], **TIGHT), u, y)
    bounded = MovingHorizonEstimator(
        MODEL, 6, Q, R, x0=x[0], lower=[-np.inf, -np.inf, 0.0], **TIGHT
    )
    results = run(bounded, u, y)
    assert [r.source for r in results[:5]] == ["kalman"] * 5
    assert max(r.x[2] for r in free[1:5]) < -0.05
    assert [r.x[2] for r in results[1:5]] == [0.0] * 4
    np.testing.assert_array_equal([r.x[:2] for r in results[:5]], [r.x[:2] for r in free[:5]])
