"""A vertical point mass over a rigid ground: a small, exact physics core.

Not PogoX (no leg, no soft terrain): a reference plant for the loopback
autopilot and for tests that need honest, predictable dynamics. The body of
mass ``m`` moves on the world z axis (up) under the thrust ``u`` and gravity;
the ground at ``z = 0`` stops it without bouncing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from hybrid_deepc.plants.base import UPRIGHT, ClosedOnExit, Measurement, PlantError, initial_state


class VerticalPointMass(ClosedOnExit):
    """``m zddot = u - m g`` above a rigid, perfectly inelastic ground at ``z = 0``.

    Each step integrates the constant-acceleration flight exactly over ``dt``.
    If the body reaches the ground within a step it stops there (z = 0, zdot =
    0) at the end of the step; it stays on the ground while ``u <= m g``.

    Parameters
    ----------
    mass : float
        Body mass (kg).
    dt : float
        Step (s).
    gravity : float
        Gravitational acceleration (m/s^2).
    """

    def __init__(self, mass: float = 1.0, dt: float = 0.005, gravity: float = 9.81) -> None:
        if not (mass > 0.0 and dt > 0.0 and gravity >= 0.0):
            raise PlantError(
                f"VerticalPointMass needs mass > 0, dt > 0, gravity >= 0, "
                f"got {mass!r}, {dt!r}, {gravity!r}"
            )
        self.mass, self.dt, self.gravity = mass, dt, gravity
        self.time = 0.0
        self.z = 0.0
        self.zdot = 0.0
        self._specific_force = gravity

    def reset(
        self, initial: Mapping[str, float] | None = None, seed: int | None = None
    ) -> Measurement:
        """At rest at height ``initial["z"]`` (m, default 0: on the ground); ``seed`` is unused."""
        del seed
        z0 = initial_state(initial, ("z",), "VerticalPointMass").get("z", 0.0)
        if z0 < 0.0:
            raise PlantError(f"VerticalPointMass.reset: z={z0!r} m must be >= 0")
        self.time, self.z, self.zdot = 0.0, z0, 0.0
        self._specific_force = self.gravity
        return self.observe()

    def step(self, u: float) -> None:
        """Apply the thrust ``u`` (N, upwards) for ``dt``."""
        u = float(u)
        if not math.isfinite(u):
            raise PlantError(f"VerticalPointMass.step: thrust u={u!r} N is not finite")
        accel = u / self.mass - self.gravity
        dt = self.dt
        z = self.z + self.zdot * dt + 0.5 * accel * dt * dt
        if z <= 0.0 and (self.z > 0.0 or accel <= 0.0):
            self.z, self.zdot = 0.0, 0.0
            self._specific_force = max(u / self.mass, self.gravity)
        else:
            self.z, self.zdot = z, self.zdot + accel * dt
            self._specific_force = u / self.mass
        self.time += dt

    def observe(self) -> Measurement:
        """The vertical channels: contact on the ground, no leg, range = height."""
        return Measurement(
            self.time,
            {
                "z": self.z,
                "zdot": self.zdot,
                "accel_z": self._specific_force,
                "contact": float(self.z <= 0.0),
                "leg_compression": 0.0,
                "attitude": UPRIGHT,
                "range_m": self.z,
            },
        )

    def close(self) -> None:
        """Nothing to release."""
