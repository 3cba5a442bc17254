"""Injected estimator faults: a force sensor that goes wrong during a run.

:class:`ForceSensorFault` wraps any :class:`~problems.pogox.types.StateEstimator`:
from the time ``start`` on, the force it reports is ``gain * F + bias`` of the
estimate ``F`` (``gain = 0``: a dead sensor reading ``bias``). Height, velocity
and contact stay as estimated. An online adaptation must not learn the fault
(its guards reject the model it would give).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from problems.pogox.types import EstimatedState, StateEstimator, VerticalMeasurement


@dataclass
class ForceSensorFault:
    """The estimator ``estimator`` with its force wrong from ``start`` on.

    Attributes
    ----------
    estimator : StateEstimator
        The estimator whose force goes wrong.
    start : float
        Time (s, on the loop's time base) from which the force is wrong.
    gain : float
        Factor on the estimated force from ``start`` on (0: a dead sensor).
    bias : float
        Force added from ``start`` on (N).
    """

    estimator: StateEstimator
    start: float
    gain: float = 0.0
    bias: float = 0.0

    @property
    def name(self) -> str:
        """The wrapped estimator's name, marked faulty."""
        return f"{self.estimator.name}+force-fault"

    def update(self, thrust: float | None, measurement: VerticalMeasurement) -> EstimatedState:
        """The wrapped estimate, its force ``gain * F + bias`` from ``start`` on."""
        state = self.estimator.update(thrust, measurement)
        if measurement.time < self.start:
            return state
        return dataclasses.replace(state, force=self.gain * state.force + self.bias)
