"""The ground-law fits against exact laws and an independent least-squares fit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_deepc.errors import DataError
from problems.pogox.checks.ground_law import ground_law

coefficient = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)


def contact_log(z: np.ndarray, zdot: np.ndarray, force: np.ndarray) -> dict[str, np.ndarray]:
    """A log whose every second sample is in contact (the flight samples carry NaN force)."""
    contact = (np.arange(z.size) % 2).astype(int)
    return {
        "z": z,
        "zdot": zdot,
        "contact": contact,
        "force_true": np.where(contact == 1, force, np.nan),
    }


def states(samples: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Heights around 0.45 m (a few cm) and velocities within 1 m/s."""
    rng = np.random.default_rng(seed)
    return 0.45 + 0.03 * rng.uniform(-1, 1, samples), rng.uniform(-1, 1, samples)


@settings(max_examples=25, deadline=None)
@given(
    k=st.floats(100.0, 5000.0),
    c=st.floats(0.0, 50.0),
    offset=coefficient,
    cubic=st.floats(1e4, 1e6),
    samples=st.integers(40, 400),
)
def test_an_affine_law_fits_exactly_and_a_cubic_term_shows_only_in_the_affine_fit(
    k: float, c: float, offset: float, cubic: float, samples: int
) -> None:
    z, zdot = states(samples, samples)
    affine = -k * (z - 0.5) - c * zdot + offset
    law = ground_law([contact_log(z, zdot, affine)])
    assert law["affine_nrmse"] < 1e-9 and law["cubic_nrmse"] < 1e-9
    assert law["samples"] == samples // 2
    contact = np.arange(samples) % 2 == 1
    assert law["height_span_mm"] == pytest.approx(1e3 * np.ptp(z[contact]))

    force = affine + cubic * (0.5 - z) ** 3
    law = ground_law([contact_log(z, zdot, force)])
    assert law["cubic_nrmse"] < 1e-9
    # independent reference: numpy's least squares on the raw affine design
    design = np.column_stack([np.ones(contact.sum()), z[contact], zdot[contact]])
    fit, *_ = np.linalg.lstsq(design, force[contact], rcond=None)
    expected = np.sqrt(np.mean((design @ fit - force[contact]) ** 2)) / np.ptp(force[contact])
    assert law["affine_nrmse"] == pytest.approx(expected, rel=1e-6, abs=1e-12)
    assert law["affine_nrmse"] > 0


def test_memory_is_what_no_memoryless_law_explains() -> None:
    z, zdot = states(400, 1)
    lagged = np.r_[0.0, z[:-1]]  # the force follows the previous step's height
    law = ground_law([contact_log(z, zdot, -1000.0 * (lagged - 0.5))])
    assert law["cubic_nrmse"] > 0.05 and law["affine_nrmse"] >= law["cubic_nrmse"]


def test_logs_are_pooled_and_a_flat_force_is_refused() -> None:
    z, zdot = states(100, 2)
    force = -900.0 * (z - 0.5)
    split = ground_law(
        [contact_log(z[:50], zdot[:50], force[:50]), contact_log(z[50:], zdot[50:], force[50:])]
    )
    assert split["samples"] == 50
    with pytest.raises(DataError, match="10 contact samples"):
        ground_law([contact_log(z, zdot, np.full(100, 3.0))])
    with pytest.raises(DataError, match="got 0"):
        ground_law([])
