"""The plant protocol: what a controller can do with a simulator or a robot.

A plant advances one control period per :meth:`Plant.step` and returns what a
real robot could measure from :meth:`Plant.observe`. Simulators additionally
expose ground truth (forces a robot cannot measure) through their own
``ground_truth()`` method, kept apart from :class:`Measurement` on purpose.

Frames and units: world frame z-up, SI units (m, m/s, m/s^2, N, s).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, Self, runtime_checkable

from hybrid_deepc.errors import HybridDeepcError


class PlantError(HybridDeepcError, RuntimeError):
    """A plant cannot go on (bad command, closed plant, lost simulation or link)."""


class SimulationDiverged(PlantError):
    """The simulation produced NaN/inf or MuJoCo raised a warning (instability)."""


class LinkLost(PlantError):
    """The link to the autopilot went silent for longer than the allowed threshold."""


@dataclass(frozen=True)
class Measurement:
    """What the robot's sensors report at one control step.

    Attributes
    ----------
    time : float
        Time of the measurement (s).
    z : float
        Height of the body's centre of mass above the nominal ground (m, world z-up).
    zdot : float
        Vertical velocity of the body (m/s).
    contact : bool
        Foot contact switch.
    leg_compression : float
        Compression of the leg spring, ``L_max - leg length`` (m, >= 0 when compressed).
    accel_z : float
        IMU-like specific force along the world z axis (m/s^2): ``zddot + g``,
        so it reads about +9.81 at rest (plus the sensor's bias and noise).

    A reading a sensor lost (a dropout) is NaN in ``z``, ``zdot`` or ``accel_z``.
    attitude : tuple of float
        Body attitude quaternion ``(w, x, y, z)``; identity for the 1-D robot.
    range_m : float or None
        Downward range sensor reading (m), if the plant has one.
    """

    time: float
    z: float
    zdot: float
    contact: bool
    leg_compression: float
    accel_z: float
    attitude: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    range_m: float | None = None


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


@runtime_checkable
class Plant(Protocol):
    """A system driven at a fixed control period ``dt``.

    Usable as a context manager: ``with plant: ...`` calls :meth:`close` on exit.
    """

    dt: float

    def reset(self, z0: float | None = None, seed: int | None = None) -> Measurement:
        """Put the plant in its initial state (body at height ``z0``, m) and measure."""
        ...

    def step(self, u: float) -> None:
        """Apply the command ``u`` (thrust, N) for one control period ``dt``."""
        ...

    def observe(self) -> Measurement:
        """The latest measurement."""
        ...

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
