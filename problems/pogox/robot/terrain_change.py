"""A MuJoCo PogoX plant whose terrain changes during a run: the scenario of a surface that changes.

:class:`TerrainSwitchingPlant` is the plant of :func:`~problems.pogox.robot.mjcf.make_plant`
with one more method, :meth:`TerrainSwitchingPlant.switch_terrain`: it builds
the plant of the new terrain and carries the robot over
(:meth:`~hybrid_deepc.plants.mujoco.MujocoPlant.continue_from`: the time, the
body and leg joints' positions and velocities, the thrust command, the noise
generator and bias), the new terrain at rest. The switch is exact for the
robot only in flight, where no terrain acts on it; the closed loop switches at
an apex (:class:`TerrainChange`), the most slack of a hop. Until the switch the
plant is the plain plant of the first terrain, step for step.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from hybrid_deepc.plants.base import ClosedOnExit, GroundTruth, Measurement
from hybrid_deepc.plants.mujoco import MeasurementNoise, MujocoPlant
from problems.pogox.robot.mjcf import ROBOT_JOINTS, make_plant
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.robot.terrains import Terrain
from problems.pogox.types import PogoXError


class TerrainSwitchingPlant(ClosedOnExit):
    """The MuJoCo plant of PogoX on a terrain that :meth:`switch_terrain` can replace.

    Parameters
    ----------
    robot : RobotParams
        The simulated robot.
    terrain : Terrain
        The terrain at :meth:`reset`.
    sim : SimulationParams
    noise : MeasurementNoise, optional
        Sensor noise (carried over a switch with its generator).

    Attributes
    ----------
    terrain : Terrain
        The terrain the robot is on now.
    switched_at : float or None
        Plant time (s) of the last switch; None before any.
    """

    def __init__(
        self,
        robot: RobotParams,
        terrain: Terrain,
        sim: SimulationParams,
        noise: MeasurementNoise | None = None,
    ) -> None:
        self._robot, self._sim, self._noise = robot, sim, noise
        self._initial = terrain
        self.terrain = terrain
        self.plant: MujocoPlant = make_plant(robot, terrain, sim, noise)
        self.dt = self.plant.dt
        self.switched_at: float | None = None

    def reset(
        self, initial: Mapping[str, float] | None = None, seed: int | None = None
    ) -> Measurement:
        """Back on the first terrain, reset as :meth:`MujocoPlant.reset`."""
        if self.terrain != self._initial:
            self.plant.close()
            self.plant = make_plant(self._robot, self._initial, self._sim, self._noise)
            self.terrain = self._initial
        self.switched_at = None
        return self.plant.reset(initial, seed)

    def step(self, u: float) -> None:
        """Hold the thrust ``u`` (N) for one control period."""
        self.plant.step(u)

    def observe(self) -> Measurement:
        """The newest measurement."""
        return self.plant.observe()

    def ground_truth(self) -> GroundTruth:
        """Simulator-only quantities of the current plant."""
        return self.plant.ground_truth()

    def close(self) -> None:
        """Close the current plant (idempotent)."""
        self.plant.close()

    def switch_terrain(self, terrain: Terrain) -> None:
        """Replace the terrain now, the robot carried over exactly and the new terrain at rest.

        Raises
        ------
        PogoXError
            If the foot touches the ground (switch in flight only).
        """
        if self.plant.observe().scalar("contact"):
            raise PogoXError(
                f"the terrain can change only in flight; the foot touches "
                f"'{self.terrain.name}' at t = {self.plant.time:.4f} s"
            )
        new = make_plant(self._robot, terrain, self._sim, self._noise)
        new.continue_from(self.plant, ROBOT_JOINTS)
        self.plant.close()
        self.plant, self.terrain, self.switched_at = new, terrain, new.time


@dataclass(frozen=True)
class TerrainChange:
    """The terrain of a run changes to ``terrain`` at the apex that starts cycle ``cycle``.

    Attributes
    ----------
    cycle : int
        The cycle (>= 1; cycle 0 starts at the run's first apex) whose apex switches.
    terrain : Terrain
        The terrain from then on.
    """

    cycle: int
    terrain: Terrain

    def __post_init__(self) -> None:
        if self.cycle < 1:
            raise PogoXError(
                f"--terrain-change-at must be a cycle >= 1 (the apex that starts it), "
                f"got {self.cycle}"
            )

    def hook(self, plant: TerrainSwitchingPlant) -> ApexSwitch:
        """The apex hook of the closed loop that makes this change on ``plant``."""
        return ApexSwitch(self, plant)


@dataclass(frozen=True)
class ApexSwitch:
    """Called by the closed loop at each apex with the cycle it starts; switches at the change's."""

    change: TerrainChange
    plant: TerrainSwitchingPlant

    def __call__(self, cycle: int) -> None:
        """Switch the terrain when ``cycle`` is the change's."""
        if cycle == self.change.cycle:
            self.plant.switch_terrain(self.change.terrain)
