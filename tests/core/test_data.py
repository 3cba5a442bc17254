"""Trajectories, Hankel matrices and persistency of excitation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from hybrid_deepc import (
    DataError,
    Trajectory,
    hankel,
    hankel_mosaic,
    persistency_of_excitation,
)

pytestmark = pytest.mark.core  # needs only the core install


def reference_hankel(w: np.ndarray, depth: int) -> np.ndarray:
    """Definition-by-loop of the time-major block-Hankel matrix."""
    steps, q = w.shape
    out = np.empty((q * depth, steps - depth + 1))
    for column in range(steps - depth + 1):
        for lag in range(depth):
            for channel in range(q):
                out[lag * q + channel, column] = w[column + lag, channel]
    return out


def test_trajectory_accepts_one_dimensional_signals() -> None:
    trajectory = Trajectory(np.arange(5.0), np.arange(5.0) * 2, dt=0.005)
    assert trajectory.u.shape == (5, 1)
    assert trajectory.y.shape == (5, 1)
    assert (trajectory.m, trajectory.p, len(trajectory)) == (1, 1, 5)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_trajectory_rejects_non_finite_naming_signal_and_index(bad: float) -> None:
    y = np.zeros((20, 2))
    y[13, 1] = bad
    with pytest.raises(DataError, match=r"signal 'y'.*time index 13, channel 1"):
        Trajectory(np.zeros((20, 1)), y)


def test_trajectory_rejects_mismatched_lengths_and_empty() -> None:
    with pytest.raises(DataError, match="same length, got 10 and 9"):
        Trajectory(np.zeros(10), np.zeros(9))
    with pytest.raises(DataError, match="signal 'u' is empty"):
        Trajectory(np.zeros((0, 1)), np.zeros((0, 1)))
    with pytest.raises(DataError, match="dt must be a positive"):
        Trajectory(np.zeros(3), np.zeros(3), dt=0.0)


def test_hankel_small_example_is_time_major() -> None:
    w = np.array([[0.0, 10.0], [1.0, 11.0], [2.0, 12.0], [3.0, 13.0]])
    expected = np.array(
        [
            [0.0, 1.0, 2.0],
            [10.0, 11.0, 12.0],
            [1.0, 2.0, 3.0],
            [11.0, 12.0, 13.0],
        ]
    )
    np.testing.assert_array_equal(hankel(w, 2), expected)


@given(
    steps=st.integers(1, 40),
    channels=st.integers(1, 4),
    depth_fraction=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_hankel_shape_and_layout(
    steps: int, channels: int, depth_fraction: float, seed: int
) -> None:
    depth = 1 + int(depth_fraction * (steps - 1))
    w = np.random.default_rng(seed).standard_normal((steps, channels))
    h = hankel(w, depth)
    assert h.shape == (channels * depth, steps - depth + 1)
    np.testing.assert_array_equal(h, reference_hankel(w, depth))


@given(
    lengths=st.lists(st.integers(3, 25), min_size=1, max_size=4),
    channels=st.integers(1, 3),
    depth=st.integers(1, 3),
    seed=st.integers(0, 2**32 - 1),
)
def test_mosaic_is_pieces_side_by_side(
    lengths: list[int], channels: int, depth: int, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    pieces = [rng.standard_normal((length, channels)) for length in lengths]
    mosaic = hankel_mosaic(pieces, depth)
    start = 0
    for piece in pieces:
        width = piece.shape[0] - depth + 1
        np.testing.assert_array_equal(
            mosaic[:, start : start + width], reference_hankel(piece, depth)
        )
        start += width
    assert start == mosaic.shape[1]


def test_mosaic_rejects_short_piece_and_channel_mismatch() -> None:
    with pytest.raises(DataError, match=r"pieces\[1\]' has 2 samples, fewer than the depth 3"):
        hankel_mosaic([np.zeros((5, 1)), np.zeros((2, 1))], 3)
    with pytest.raises(DataError, match=r"pieces\[1\]' has 2 channels"):
        hankel_mosaic([np.zeros((5, 1)), np.zeros((5, 2))], 3)
    with pytest.raises(DataError, match="depth must be a positive integer"):
        hankel(np.zeros(5), 0)


def test_random_input_is_persistently_exciting() -> None:
    u = np.random.default_rng(0).standard_normal((200, 2))
    report = persistency_of_excitation(u, 20)
    assert report.ok
    assert report.rank == report.required == 40
    assert report.additional_samples == 0


def test_constant_input_is_not_persistently_exciting() -> None:
    report = persistency_of_excitation(np.ones((500, 1)), 5)
    assert not report.ok
    assert report.rank == 1
    assert report.required == 5
    assert report.additional_samples == 0


@given(
    m=st.integers(1, 3),
    order=st.integers(1, 8),
    shortfall=st.integers(1, 10),
    seed=st.integers(0, 2**32 - 1),
)
def test_additional_samples_is_exactly_enough_for_random_input(
    m: int, order: int, shortfall: int, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    columns = m * order - shortfall
    assume(columns >= 1)
    u = rng.standard_normal((columns + order - 1, m))
    report = persistency_of_excitation(u, order)
    assert not report.ok
    assert report.additional_samples == m * order - columns
    longer = np.vstack([u, rng.standard_normal((report.additional_samples, m))])
    assert persistency_of_excitation(longer, order).ok


def test_too_short_signal_reports_missing_samples() -> None:
    report = persistency_of_excitation(np.random.default_rng(1).standard_normal((3, 2)), 5)
    assert not report.ok
    assert report.rank == 0
    # 2 samples to reach the first column, then 9 more columns for rank 10
    assert report.additional_samples == 11
    longer = np.random.default_rng(2).standard_normal((3 + 11, 2))
    assert persistency_of_excitation(longer, 5).ok


def test_mosaic_excitation_combines_pieces() -> None:
    rng = np.random.default_rng(3)
    pieces = [rng.standard_normal((8, 1)) for _ in range(3)]  # 4 columns each, order 5
    assert not persistency_of_excitation(pieces[0], 5).ok
    assert persistency_of_excitation(pieces, 5).ok
