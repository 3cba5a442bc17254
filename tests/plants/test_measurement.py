"""The generic measurement (named channels) and the named initial state of Plant.reset."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hybrid_deepc.plants import Measurement, PlantError
from hybrid_deepc.plants.base import VERTICAL_CHANNELS, initial_state
from hybrid_deepc.plants.point_mass import VerticalPointMass

pytestmark = pytest.mark.core

names = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=8)
readings = st.floats(allow_nan=True, allow_infinity=False)


@given(st.dictionaries(names, readings, min_size=1, max_size=6), names)
def test_channels_are_read_by_name_and_a_missing_one_is_a_plant_error(
    channels: dict[str, float], other: str
) -> None:
    measurement = Measurement(0.5, channels)
    for name, value in channels.items():
        assert measurement.scalar(name) == value or (
            math.isnan(value) and math.isnan(measurement[name])
        )
    if other not in channels:
        with pytest.raises(PlantError, match=f"no channel '{other}'") as caught:
            measurement[other]
        assert all(name in str(caught.value) for name in channels)


def test_a_vector_channel_reads_as_an_array() -> None:
    measurement = Measurement(0.0, {"attitude": np.array([1.0, 0.0, 0.0, 0.0]), "z": 2.0})
    np.testing.assert_array_equal(measurement.vector("attitude"), [1.0, 0.0, 0.0, 0.0])
    assert measurement.vector("z").shape == ()


def test_the_point_mass_reports_the_vertical_channels_and_starts_where_asked() -> None:
    body = VerticalPointMass(mass=2.0, dt=0.01)
    first = body.reset({"z": 0.7})
    assert set(first.channels) == set(VERTICAL_CHANNELS)
    assert (first.time, first["z"], first["zdot"], first["contact"]) == (0.0, 0.7, 0.0, 0.0)
    assert body.reset()["z"] == 0.0  # the plant's own initial state: on the ground
    assert body.reset()["contact"] == 1.0


@pytest.mark.parametrize(
    ("initial", "message"),
    [
        ({"zdot": 1.0}, "cannot set 'zdot'; it sets z"),
        ({"z": math.nan}, "initial z=nan must be finite"),
        ({"z": -0.1}, "must be >= 0"),
    ],
)
def test_an_initial_state_the_plant_cannot_take_is_a_plant_error(
    initial: dict[str, float], message: str
) -> None:
    with pytest.raises(PlantError, match=message):
        VerticalPointMass().reset(initial)


def test_initial_state_passes_the_known_channels_through() -> None:
    assert initial_state(None, ("z",), "P") == {}
    assert initial_state({"z": 1}, ("z", "zdot"), "P") == {"z": 1.0}
    with pytest.raises(PlantError, match=r"P\.reset: cannot set 'z'; it sets nothing"):
        initial_state({"z": 1.0}, (), "P")
