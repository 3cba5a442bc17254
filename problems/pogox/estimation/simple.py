"""State sources for the PogoX controllers.

* :class:`OracleEstimator` (simulation only): height and velocity as measured,
  and the leg force from the simulator's ground truth. It isolates controller
  performance from estimation.
* :class:`NewtonEstimator`: height and velocity as measured, and the leg force
  from Newton's law on the body (accelerometer and applied thrust). Needs only
  what a robot measures, so it runs over PX4 too; it is the stand-in until the
  PogoX MHE lands.

:func:`make_estimator` builds one by name (:data:`ESTIMATORS`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from problems.pogox.estimation.mhe import PogoXEstimator
from problems.pogox.robot.params import RobotParams
from problems.pogox.types import EstimatedState, PogoXError, StateEstimator, VerticalMeasurement

#: Estimator names accepted by :func:`make_estimator`.
ESTIMATORS = ("mhe", "oracle", "newton")


@dataclass
class OracleEstimator:
    """Measured ``z``, ``zdot`` and the true leg force of a simulated plant."""

    plant: Any
    name: str = "oracle"

    def update(self, thrust: float | None, measurement: VerticalMeasurement) -> EstimatedState:
        """The measurement with the simulator's leg force (``thrust`` is not needed)."""
        truth = self.plant.ground_truth()
        return EstimatedState(
            measurement.time, measurement.z, measurement.zdot, truth.leg_force, measurement.contact
        )


@dataclass
class NewtonEstimator:
    """Measured ``z``, ``zdot``; the leg force ``F = m_b a_z - u`` from the body's Newton equation.

    The body (mass ``m_b``) feels the thrust ``u``, its weight and the leg
    force ``F`` (N, positive up): ``m_b zddot = u + F - m_b g``. The
    accelerometer reads the specific force ``a_z = zddot + g`` (m/s^2, world
    z up), hence ``F = m_b a_z - u``. In MuJoCo this equals the simulator's leg
    force to rounding, ``u`` being the thrust held during the period that
    ends at the measurement; over a link the IMU sample and the thrust in
    effect are not exactly simultaneous, and nothing is filtered: accelerometer
    noise goes straight into ``F``.

    Attributes
    ----------
    body_mass : float
        ``m_b`` (kg).
    """

    body_mass: float
    name: str = "newton"

    def update(self, thrust: float | None, measurement: VerticalMeasurement) -> EstimatedState:
        """The measurement with ``F = m_b a_z - thrust``; 0 N before any thrust (``None``)."""
        force = 0.0 if thrust is None else self.body_mass * measurement.accel_z - thrust
        return EstimatedState(
            measurement.time, measurement.z, measurement.zdot, force, measurement.contact
        )


def make_estimator(name: str, robot: RobotParams, simulator: Any | None) -> StateEstimator:
    """The estimator ``name`` (one of :data:`ESTIMATORS`).

    Parameters
    ----------
    name : str
    robot : RobotParams
        The controller's model of the robot.
    simulator : object with ``ground_truth()``, or None
        The simulated plant (for ``oracle``); None on a real vehicle.

    Raises
    ------
    PogoXError
        Unknown name, or ``oracle`` without a simulator.
    """
    if name == "oracle":
        if simulator is None:
            raise PogoXError("the oracle estimator needs a simulator; use 'newton' on a vehicle")
        return OracleEstimator(simulator)
    if name == "newton":
        return NewtonEstimator(robot.body_mass)
    if name == "mhe":
        return PogoXEstimator(robot, keep_history=False)  # a closed loop's memory stays flat
    raise PogoXError(f"unknown estimator '{name}'; choose one of {', '.join(ESTIMATORS)}")
