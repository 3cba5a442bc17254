"""Open-loop replay of a hop plan in MuJoCo: how physically consistent the plan is.

The plan's thrust is turned into zero-order-hold commands at the control
period (:meth:`~problems.pogox.planning.hop_plan.HopPlan.thrust_schedule`: the mean
of the piecewise-linear thrust over each period) and applied, without
feedback, to the MuJoCo plant started at rest at the plan's apex. After one
touchdown and one liftoff (measured by the foot contact switch) the first
sample where the velocity stops being positive ends the hop; the highest
height sampled on the way up is the reached apex. A plan whose ground
model matches the terrain returns close to its apex; the difference is the
*open-loop apex error* (sampled at 200 Hz, it resolves the apex to about
``g dt^2 / 8`` = 3e-5 m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from problems.pogox.planning.hop_plan import HopPlan
from problems.pogox.planning.nlp import PlanError
from problems.pogox.robot.mjcf import make_plant
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.robot.terrains import Terrain
from problems.pogox.types import VerticalMeasurement


@dataclass(frozen=True)
class OpenLoopReplay:
    """One open-loop hop in MuJoCo.

    Attributes
    ----------
    apex_target : float
        The plan's apex (m).
    apex_reached : float
        Highest sampled height after liftoff (m).
    apex_time : float
        Time of that sample (s).
    touchdown_time, liftoff_time : float
        First contact sample and first flight sample after it (s).
    time, z, zdot, force, thrust : numpy.ndarray, shape (T,)
        Samples of the replay (s, m, m/s, N leg force on the body, N command).
    contact : numpy.ndarray of bool, shape (T,)
        Foot contact switch.
    """

    apex_target: float
    apex_reached: float
    apex_time: float
    touchdown_time: float
    liftoff_time: float
    time: np.ndarray
    z: np.ndarray
    zdot: np.ndarray
    force: np.ndarray
    thrust: np.ndarray
    contact: np.ndarray

    @property
    def apex_error(self) -> float:
        """``apex_reached - apex_target`` (m)."""
        return self.apex_reached - self.apex_target


def replay_open_loop(
    plan: HopPlan,
    terrain: Terrain,
    robot: RobotParams | None = None,
    sim: SimulationParams | None = None,
    max_periods: float = 2.0,
) -> OpenLoopReplay:
    """Apply the plan's thrust open loop from the apex for one hop.

    Parameters
    ----------
    plan : HopPlan
    terrain : Terrain
        Terrain of the simulation (the plan's ground model was fitted on one).
    robot, sim : optional
        Robot and simulation parameters (defaults if omitted).
    max_periods : float
        Give up after this many plan periods (the thrust repeats periodically).

    Returns
    -------
    OpenLoopReplay

    Raises
    ------
    PlanError
        If the robot does not touch down, lift off and reach an apex in time.
    """
    robot, sim = robot or RobotParams(), sim or SimulationParams()
    thrust = plan.thrust_schedule(sim.dt, max_periods * plan.period)
    rows: list[tuple[float, float, float, float, float, bool]] = []
    touchdown = liftoff = None
    with make_plant(robot, terrain, sim) as plant:
        measurement = VerticalMeasurement.of(plant.reset({"z": plan.apex}))
        for k, command in enumerate(thrust):
            truth = plant.ground_truth()
            touching = measurement.contact
            rows.append((truth.time, truth.z, truth.zdot, truth.leg_force, command, touching))
            if touchdown is None and touching:
                touchdown = k
            elif touchdown is not None and liftoff is None and not touching:
                liftoff = k
            elif liftoff is not None and truth.zdot <= 0:
                break
            plant.step(command)
            measurement = VerticalMeasurement.of(plant.observe())
        else:
            stage = "touch down" if touchdown is None else "lift off" if liftoff is None else "apex"
            raise PlanError(
                f"open-loop replay on '{terrain.name}' did not {stage} within "
                f"{max_periods} plan periods ({max_periods * plan.period:.2f} s)"
            )
    time_, z, zdot, force, command, contact = (
        np.array(column) for column in zip(*rows, strict=True)
    )
    top = liftoff + int(np.argmax(z[liftoff:]))
    return OpenLoopReplay(
        apex_target=plan.apex,
        apex_reached=float(z[top]),
        apex_time=float(time_[top]),
        touchdown_time=float(time_[touchdown]),
        liftoff_time=float(time_[liftoff]),
        time=time_,
        z=z,
        zdot=zdot,
        force=force,
        thrust=command,
        contact=contact.astype(bool),
    )
