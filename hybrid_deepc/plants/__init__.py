"""Plants: the protocol shared by simulators and hardware, and its adapters."""

from hybrid_deepc.plants.base import (
    GroundTruth,
    LinkLost,
    Measurement,
    Plant,
    PlantError,
    SimulationDiverged,
    SteppedPlant,
)

__all__ = [
    "GroundTruth",
    "LinkLost",
    "Measurement",
    "Plant",
    "PlantError",
    "SimulationDiverged",
    "SteppedPlant",
]
