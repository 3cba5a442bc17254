"""The plant protocol: what a controller can do with a simulator or a robot.

A plant advances one control period per :meth:`Plant.step` and returns what a
real robot could measure from :meth:`Plant.observe`: a :class:`Measurement`,
the readings of named channels. Simulators additionally expose ground truth
(forces a robot cannot measure) through their own ``ground_truth()`` method,
kept apart from :class:`Measurement` on purpose.

Each plant documents the channels it reports. The library's plants of a body
moving on the vertical (the MuJoCo adapter, the point mass, PX4) report the
channels of :data:`VERTICAL_CHANNELS`; the initial state
:meth:`Plant.reset` takes is named the same way (``{"z": 1.3}``).

Frames and units: world frame z-up, SI units (m, m/s, m/s^2, N, s).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, Self, runtime_checkable

import numpy as np

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.errors import HybridDeepcError

#: A channel's reading: a number, or an array for a vector sensor.
Reading = float | FloatArray

#: The ``"attitude"`` of a body that only moves vertically: the identity quaternion.
UPRIGHT: FloatArray = np.array([1.0, 0.0, 0.0, 0.0])
UPRIGHT.setflags(write=False)

#: The channels of a body on the vertical, with their units:
#:
#: * ``"z"``: height of the body's centre of mass above the nominal ground (m);
#: * ``"zdot"``: its vertical velocity (m/s);
#: * ``"accel_z"``: IMU-like specific force along the world z axis,
#:   ``zddot + g`` (m/s^2, about +9.81 at rest, plus the sensor's bias and noise);
#: * ``"contact"``: the foot contact switch (1.0 in contact, 0.0 not);
#: * ``"leg_compression"``: compression of the leg spring, ``L_max - leg length``
#:   (m, >= 0 when compressed; 0.0 without a leg);
#: * ``"attitude"``: body attitude quaternion ``(w, x, y, z)``, shape ``(4,)``
#:   (:data:`UPRIGHT` for a body that does not turn);
#: * ``"range_m"``: a downward range sensor's reading (m; NaN out of range;
#:   absent without such a sensor).
VERTICAL_CHANNELS = ("z", "zdot", "accel_z", "contact", "leg_compression", "attitude", "range_m")


class PlantError(HybridDeepcError, RuntimeError):
    """A plant cannot go on (bad command, closed plant, lost simulation or link)."""


class SimulationDiverged(PlantError):
    """The simulation produced NaN/inf or MuJoCo raised a warning (instability)."""


class LinkLost(PlantError):
    """The link to the autopilot went silent for longer than the allowed threshold."""


@dataclass(frozen=True)
class Measurement:
    """What a plant's sensors report at one control step: readings by channel name.

    Attributes
    ----------
    time : float
        Time of the measurement (s).
    channels : Mapping of str to float or ndarray
        The reading of each channel the plant reports (units: the plant's
        documentation, e.g. :data:`VERTICAL_CHANNELS`); a reading the sensor
        lost (a dropout) is NaN.
    """

    time: float
    channels: Mapping[str, Reading]

    def __getitem__(self, name: str) -> Reading:
        """The reading of channel ``name``.

        Raises
        ------
        PlantError
            If the plant reports no such channel (the message lists those it reports).
        """
        try:
            return self.channels[name]
        except KeyError:
            raise PlantError(
                f"the measurement has no channel {name!r}; it has {', '.join(self.channels)}"
            ) from None

    def scalar(self, name: str) -> float:
        """The reading of the scalar channel ``name`` as a float (NaN: lost)."""
        return float(self[name])

    def vector(self, name: str) -> FloatArray:
        """The reading of the vector channel ``name`` as a float array (e.g. shape ``(4,)``)."""
        return np.asarray(self[name], dtype=float)


@dataclass(frozen=True)
class GroundTruth:
    """Quantities only a simulator knows, for checking estimators and models.

    Attributes
    ----------
    time : float
        Simulation time (s).
    z, zdot : float
        True body height (m) and vertical velocity (m/s).
    contact_force : float
        Vertical force between foot and terrain (N, >= 0, from ``mj_contactForce``).
    leg_force : float
        Vertical force the leg exerts on the body (N, positive pushes the body up).
    terrain_deflection : float
        How far the terrain surface is pushed down from rest (m, >= 0 down).
    accel_bias : float
        Bias of the accelerometer reading ``Measurement.accel_z`` (m/s^2).
    """

    time: float
    z: float
    zdot: float
    contact_force: float
    leg_force: float
    terrain_deflection: float
    accel_bias: float = 0.0


def initial_state(
    initial: Mapping[str, float] | None, accepted: tuple[str, ...], plant: str
) -> dict[str, float]:
    """The checked ``initial`` of :meth:`SteppedPlant.reset`: finite values of known channels.

    Parameters
    ----------
    initial : Mapping of str to float, optional
        What the caller asked (None: nothing).
    accepted : tuple of str
        The channels the plant can set.
    plant : str
        The plant's name, for the messages.

    Raises
    ------
    PlantError
        For a channel not in ``accepted`` or a non-finite value (naming it).
    """
    values = {name: float(value) for name, value in (initial or {}).items()}
    for name, value in values.items():
        if name not in accepted:
            raise PlantError(
                f"{plant}.reset: cannot set {name!r}; it sets {', '.join(accepted) or 'nothing'}"
            )
        if not math.isfinite(value):
            raise PlantError(f"{plant}.reset: initial {name}={value!r} must be finite")
    return values


class ClosedOnExit:
    """``with plant: ...`` returns the plant and calls its ``close()`` on exit."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()  # type: ignore[attr-defined]


class SteppedPlant(Protocol):
    """The stepping half of the :class:`Plant` protocol: what a control loop drives."""

    dt: float

    def reset(
        self, initial: Mapping[str, float] | None = None, seed: int | None = None
    ) -> Measurement:
        """Put the plant in its initial state and measure.

        Parameters
        ----------
        initial : Mapping of str to float, optional
            Initial values of named state channels (e.g. ``{"z": 1.3}``: the
            body at 1.3 m); the channels a plant accepts are its own (an
            unknown one is a :class:`PlantError`); default: the plant's own.
        seed : int, optional
            Seed of the plant's randomness (sensor noise), where it has any.
        """
        ...

    def step(self, u: float) -> None:
        """Apply the command ``u`` (thrust, N) for one control period ``dt``."""
        ...

    def observe(self) -> Measurement:
        """The latest measurement."""
        ...


@runtime_checkable
class Plant(SteppedPlant, Protocol):
    """A system driven at a fixed control period ``dt``.

    Usable as a context manager: ``with plant: ...`` calls :meth:`close` on exit.
    """

    def close(self) -> None:
        """Release resources (simulator, link); idempotent."""
        ...

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None: ...
