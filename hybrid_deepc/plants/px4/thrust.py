"""From the controller's thrust in newtons to PX4's normalised thrust, and back.

PX4 takes the collective thrust of SET_ATTITUDE_TARGET as a number in [0, 1].
:class:`ThrustModel` maps it to newtons with the same curve PX4's thrust model
factor ``THR_MDL_FAC`` describes, ``T = T_max ((1 - f) n + f n^2)``; ``f = 0``
is linear, ``f = 1`` is the pure quadratic rotor law. Identify ``T_max`` and
``f`` on a thrust stand, or use ``f = 0`` when PX4 itself linearises
(``THR_MDL_FAC`` set on the vehicle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hybrid_deepc.plants.base import PlantError


@dataclass(frozen=True)
class ThrustModel:
    """Normalised thrust ``n`` in [0, 1] <-> collective thrust ``T`` (N).

    Attributes
    ----------
    max_thrust_n : float
        Thrust at ``n = 1`` (N, > 0).
    quadratic_factor : float
        ``f`` in ``T = max_thrust_n ((1 - f) n + f n^2)``, in [0, 1].
    """

    max_thrust_n: float
    quadratic_factor: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_thrust_n) and self.max_thrust_n > 0.0):
            raise PlantError(
                f"ThrustModel.max_thrust_n must be finite and > 0 N, got {self.max_thrust_n!r}"
            )
        if not 0.0 <= self.quadratic_factor <= 1.0:
            raise PlantError(
                f"ThrustModel.quadratic_factor must be in [0, 1], got {self.quadratic_factor!r}"
            )

    def newtons(self, normalised: float) -> float:
        """Thrust (N) produced by the normalised command ``normalised``."""
        f = self.quadratic_factor
        return self.max_thrust_n * ((1.0 - f) * normalised + f * normalised * normalised)

    def normalised(self, thrust_n: float) -> float:
        """The normalised command that produces ``thrust_n`` (N); 0 for thrust <= 0.

        Unclamped above: thrust beyond ``max_thrust_n`` gives a value above 1.
        """
        ratio = thrust_n / self.max_thrust_n
        if ratio <= 0.0:
            return 0.0
        f = self.quadratic_factor
        linear = 1.0 - f
        # root of f n^2 + (1 - f) n - ratio = 0, in the form without cancellation for small f
        return 2.0 * ratio / (linear + math.sqrt(linear * linear + 4.0 * f * ratio))


@dataclass(frozen=True)
class ThrustLimits:
    """The safe range of the normalised thrust sent to PX4.

    Attributes
    ----------
    minimum, maximum : float
        Bounds, ``0 <= minimum < maximum <= 1``.
    """

    minimum: float = 0.0
    maximum: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.minimum < self.maximum <= 1.0:
            raise PlantError(
                "ThrustLimits need 0 <= minimum < maximum <= 1, "
                f"got ({self.minimum!r}, {self.maximum!r})"
            )


def thrust_command(thrust_n: float, model: ThrustModel, limits: ThrustLimits) -> tuple[float, bool]:
    """The normalised thrust to send for ``thrust_n`` (N), clamped to ``limits``.

    Returns
    -------
    normalised : float
        The command, in ``[limits.minimum, limits.maximum]``.
    clamped : bool
        Whether the clamp changed it (thrust outside the safe range, negative thrust included).
    """
    wanted = model.normalised(thrust_n)
    normalised = min(max(wanted, limits.minimum), limits.maximum)
    return normalised, normalised != wanted or thrust_n < 0.0
