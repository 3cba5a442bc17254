"""State sources for the PogoX controllers.

* :class:`OracleEstimator` (simulation only): height and velocity as measured,
  and the leg force from the simulator's ground truth. It isolates controller
  performance from estimation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hybrid_deepc.plants.base import Measurement
from problems.pogox.dapc import EstimatedState


@dataclass
class OracleEstimator:
    """Measured ``z``, ``zdot`` and the true leg force of a simulated plant."""

    plant: Any
    name: str = "oracle"

    def update(self, thrust: float | None, measurement: Measurement) -> EstimatedState:
        """The measurement with the simulator's leg force (``thrust`` is not needed)."""
        truth = self.plant.ground_truth()
        return EstimatedState(
            measurement.time, measurement.z, measurement.zdot, truth.leg_force, measurement.contact
        )
