"""Guarded online refits: equal to fits of the same samples, and guards that keep bad models out."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from hybrid_deepc.data import Trajectory
from hybrid_deepc.errors import DataError
from hybrid_deepc.predictors import DataTransitionMatrix, StaticLaw
from hybrid_deepc.predictors.adaptation import (
    ACCEPTED,
    ILL_CONDITIONED,
    NO_HELD_SAMPLES,
    NOT_BETTER,
    NOT_EXCITING,
    GuardedRefit,
)


def multisine(samples: int, phase: float = 0.0) -> np.ndarray:
    """A fixed two-channel multi-sine (deformation, rate), persistently exciting."""
    t = np.arange(samples) + phase
    d = sum(np.sin(w * t + w) / (1 + i) for i, w in enumerate((0.3, 0.8, 1.7, 2.6)))
    rate = sum(np.cos(w * t) / (2 + i) for i, w in enumerate((0.5, 1.1, 2.2)))
    return np.column_stack([d, rate])


def law_samples(gain: tuple[float, float], offset: float, u: np.ndarray) -> np.ndarray:
    return (u @ np.asarray(gain) + offset)[:, None]


laws = st.tuples(st.floats(-20.0, -0.5), st.floats(-3.0, 0.0))


@settings(max_examples=30, deadline=None)
@given(
    old=laws,
    new=laws,
    offset=st.floats(-5.0, 5.0),
    window=st.integers(8, 60),
    held=st.integers(1, 20),
    extra=st.integers(0, 80),
)
def test_a_windowed_law_refit_equals_least_squares_on_the_window(
    old: tuple[float, float],
    new: tuple[float, float],
    offset: float,
    window: int,
    held: int,
    extra: int,
) -> None:
    """Independent reference: numpy's least squares on the samples that left the held set."""
    law = StaticLaw([old], [0.0], horizon=4)
    refit = GuardedRefit(law, window=window, prior_weight=0.0, gate=np.inf, held=held)
    u = multisine(window + held + extra)
    y = law_samples(new, offset, u)
    for k in range(u.shape[0]):  # one sample at a time, as in the loop
        refit.add(u[k : k + 1], y[k : k + 1])
    result = refit.refresh()
    summed = slice(u.shape[0] - held - window, u.shape[0] - held)
    design = np.column_stack([u[summed], np.ones(window)])
    reference, *_ = np.linalg.lstsq(design, y[summed, 0], rcond=None)
    candidate = result.candidate
    assert isinstance(candidate, StaticLaw)
    np.testing.assert_allclose(candidate.gain[0], reference[:2], rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(candidate.law_offset, reference[2:], rtol=1e-8, atol=1e-8)
    assert result.accepted == (result.candidate_error < result.current_error)
    assert refit.current is (candidate if result.accepted else law)
    if np.abs(np.subtract(old, new)).max() + abs(offset) > 0.1:
        assert result.accepted  # the exact new law predicts the held samples better
    assert refit.counts["accepted samples"] == u.shape[0]


@settings(max_examples=25, deadline=None)
@given(
    law=laws,
    forgetting=st.floats(0.6, 0.999),
    held=st.integers(1, 20),
    summed=st.integers(20, 480),
    noise=st.floats(0.05, 1.0),
)
@example(law=(-8.0, -1.5), forgetting=0.6, held=5, summed=480, noise=0.5)  # scale folded
def test_a_forgetting_law_refit_equals_weighted_least_squares(
    law: tuple[float, float], forgetting: float, held: int, summed: int, noise: float
) -> None:
    """Independent reference: numpy's least squares weighted by the forgetting's powers."""
    samples = summed + held
    start = StaticLaw([law], [0.0], horizon=4)
    refit = GuardedRefit(
        start, forgetting=forgetting, prior_weight=0.0, gate=np.inf, held=held, min_rcond=0.0
    )
    u = multisine(samples)
    y = law_samples(law, 0.5, u) + noise * np.sin(1.3 * np.arange(samples))[:, None] ** 3
    for k in range(samples):  # one sample at a time, as in the loop
        refit.add(u[k : k + 1], y[k : k + 1])
    candidate = refit.refresh().candidate
    weights = np.sqrt(forgetting ** np.arange(summed - 1, -1, -1.0))
    design = np.column_stack([u[:summed], np.ones(summed)]) * weights[:, None]
    reference, *_ = np.linalg.lstsq(design, y[:summed, 0] * weights, rcond=None)
    assert isinstance(candidate, StaticLaw)
    np.testing.assert_allclose(candidate.gain[0], reference[:2], rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(candidate.law_offset, reference[2:], rtol=1e-7, atol=1e-7)


def test_the_held_error_is_the_rms_prediction_error_on_the_held_samples() -> None:
    """Independent reference: the law's formula on the last ``held`` samples."""
    law = StaticLaw([[-8.0, -1.5]], [0.5], horizon=4)
    refit = GuardedRefit(law, forgetting=0.99, gate=np.inf, held=12)
    assert np.isnan(refit.held_error(law))
    u = multisine(40)
    y = law_samples((-7.0, -1.0), 2.0, u)
    refit.add(u, y)
    miss = y[-12:, 0] - (u[-12:] @ np.array([-8.0, -1.5]) + 0.5)
    assert refit.held_error(law) == pytest.approx(np.sqrt(np.mean(miss**2)), rel=1e-12)


def plant(u: np.ndarray, pole: float, gain: float) -> np.ndarray:
    y = np.zeros((u.shape[0], 1))
    for k in range(1, u.shape[0]):
        y[k] = pole * y[k - 1] + gain * u[k - 1, :1]
    return y


@settings(max_examples=15, deadline=None)
@given(
    pole=st.floats(0.2, 0.9),
    gain=st.floats(0.3, 2.0),
    window=st.integers(40, 90),
    held=st.integers(1, 15),
    chunk=st.integers(1, 12),
)
def test_a_windowed_transition_matrix_refit_equals_a_fit_with_that_window(
    pole: float, gain: float, window: int, held: int, chunk: int
) -> None:
    """Reference: ``DataTransitionMatrix.fit(..., window=N)`` on the samples before the held set."""
    t_ini, horizon = 2, 3
    u = multisine(160)[:, :1]
    old = DataTransitionMatrix.fit(Trajectory(u, plant(u, 0.5, 1.0)), t_ini, horizon, 1.0, 10.0)
    refit = GuardedRefit(old, window=window, prior_weight=0.0, gate=np.inf, held=held)
    u_new = multisine(140, phase=7.0)[:, :1]
    y_new = plant(u_new, pole, gain)
    for start in range(0, u_new.shape[0], chunk):  # windows shorter or longer than a column
        refit.add(u_new[start : start + chunk], y_new[start : start + chunk])
    result = refit.refresh()
    assert result.reason in (ACCEPTED, NOT_BETTER)
    cut = u_new.shape[0] - held
    reference = DataTransitionMatrix.fit(
        Trajectory(u_new[:cut], y_new[:cut]), t_ini, horizon, 1.0, 10.0, window=window
    )
    assert isinstance(result.candidate, DataTransitionMatrix)
    np.testing.assert_allclose(result.candidate.G, reference.G, rtol=1e-7, atol=1e-8)
    assert refit.current is (result.candidate if result.accepted else old)


def contact_law() -> tuple[StaticLaw, np.ndarray, np.ndarray]:
    """A spring-damper fitted on noisy contact samples, and fresh samples of the same law."""
    rng = np.random.default_rng(3)
    u = multisine(400)
    y = law_samples((-8.0, -1.5), 2.0, u) + 0.01 * rng.standard_normal((400, 1))
    law = StaticLaw.fit(u[:200], y[:200], horizon=5)
    return law, u[200:], y[200:]


def test_a_window_of_flight_samples_only_is_rejected_as_ill_conditioned() -> None:
    """With the gate off the flight samples fill the window; the conditioning guard rejects it."""
    law, u, y = contact_law()
    refit = GuardedRefit(law, window=50, prior_weight=0.0, gate=np.inf, held=10)
    refit.add(u[:100], y[:100])
    assert refit.refresh().reason in (ACCEPTED, NOT_BETTER)
    before = refit.current
    refit.add(np.zeros((80, 2)), np.zeros((80, 1)))  # flight: no deformation, no force
    result = refit.refresh()
    assert result.reason == ILL_CONDITIONED
    assert not result.accepted and refit.current is before
    assert refit.counts["refresh ill conditioned"] == 1


def test_the_gate_rejects_flight_samples_that_the_law_with_offset_mispredicts() -> None:
    law, u, y = contact_law()
    refit = GuardedRefit(law, window=50, prior_weight=0.0, held=10, gate_memory=200)
    refit.add(u[:100], y[:100])
    refit.add(np.zeros((80, 2)), np.zeros((80, 1)))  # the law predicts F0 = 2 N, not 0
    assert refit.counts["rejected samples"] == 80  # fewer than half the gate's memory
    refit.add(np.zeros((30, 2)), np.zeros((30, 1)))  # a lasting change opens the gate
    assert refit.counts["rejected samples"] == 100
    assert refit.counts["accepted samples"] == 110


def test_a_flight_window_is_not_persistently_exciting_for_a_transition_matrix() -> None:
    u = multisine(200)[:, :1]
    predictor = DataTransitionMatrix.fit(Trajectory(u, plant(u, 0.6, 1.0)), 2, 3, 1.0, 10.0)
    refit = GuardedRefit(predictor, window=40, prior_weight=0.0, held=5)
    refit.add(np.zeros((60, 1)), np.zeros((60, 1)))
    result = refit.refresh()
    assert result.reason == NOT_EXCITING
    assert refit.current is predictor


def test_the_gate_keeps_a_sensor_fault_out_of_the_sums() -> None:
    law, u, y = contact_law()
    faulty = y[:120].copy()
    faulty[60:70] = 250.0  # the force sensor saturates for ten samples
    candidates = {}
    for gate in (5.0, np.inf):
        refit = GuardedRefit(law, forgetting=0.99, gate=gate, held=20)
        for start in range(0, 120, 10):
            refit.add(u[start : start + 10], faulty[start : start + 10])
        candidates[gate] = refit.refresh().candidate
        if gate == 5.0:
            assert refit.counts["rejected samples"] == 10
            assert refit.counts["accepted samples"] == 110
    np.testing.assert_allclose(candidates[5.0].gain, [[-8.0, -1.5]], atol=0.05)
    assert np.abs(candidates[np.inf].gain - [[-8.0, -1.5]]).max() > 1.0  # what it kept out


def test_a_refit_worse_on_the_held_samples_is_rejected() -> None:
    """Without the gate the fault reaches the sums; the held-out test still keeps it out."""
    law, u, y = contact_law()
    refit = GuardedRefit(law, forgetting=0.99, gate=np.inf, held=30)
    stuck = np.zeros((60, 1))  # the force sensor reads zero in contact
    refit.add(u[:60], stuck)
    refit.add(u[60:90], y[60:90])  # clean samples fill the held set
    assert refit.counts["rejected samples"] == 0
    result = refit.refresh()
    assert result.reason == NOT_BETTER
    assert result.candidate_error > result.current_error
    assert refit.current is law


def test_nothing_held_nothing_refreshed_and_bad_settings_are_named() -> None:
    law, _, _ = contact_law()
    refit = GuardedRefit(law)
    assert refit.refresh().reason == NO_HELD_SAMPLES
    with pytest.raises(DataError, match="either a sliding window or a forgetting factor"):
        GuardedRefit(law, window=10, forgetting=0.9)
    with pytest.raises(DataError, match="forgetting factor must be in"):
        GuardedRefit(law, forgetting=1.5)
    with pytest.raises(DataError, match="held must be a positive integer"):
        GuardedRefit(law, held=0)
    with pytest.raises(DataError, match=r"u and y must have the same number of samples"):
        refit.add(np.zeros((3, 2)), np.zeros((4, 1)))
    with pytest.raises(DataError, match="signal 'y'"):
        refit.add(np.zeros((3, 2)), np.full((3, 1), np.nan))


def test_the_gate_scale_is_the_fits_own_rms_error() -> None:
    """Reference: the residuals of the fit's own samples, computed sample by sample."""
    rng = np.random.default_rng(7)
    u = multisine(300)
    y = law_samples((-8.0, -1.5), 2.0, u) + 0.05 * rng.standard_normal((300, 1))
    law = StaticLaw.fit(u, y, horizon=3)
    direct = y[:, 0] - u @ law.gain[0] - law.law_offset[0]
    assert GuardedRefit(law).fit_error == pytest.approx(np.sqrt(np.mean(direct**2)), rel=1e-6)
    u1 = u[:, :1]
    data = Trajectory(u1, plant(u1, 0.7, 1.0) + 0.01 * rng.standard_normal((300, 1)))
    predictor = DataTransitionMatrix.fit(data, 2, 3, 1.0, 10.0)
    columns = predictor.layout.data_columns(data.u, data.y)
    nz = predictor.layout.n_regressor
    residuals = columns[:, nz:] - columns[:, :nz] @ predictor.G.T
    expected = np.sqrt(np.mean(residuals**2))
    assert GuardedRefit(predictor).fit_error == pytest.approx(expected, rel=1e-6)
