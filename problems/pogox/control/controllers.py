"""The PogoX controllers by name, with the ground models they share.

``dapc`` (the hybrid MPC on the data-augmented ground model), ``sd-mpc`` (the
same MPC on the spring-damper law) and ``pd`` (the data-collection PD height
controller aiming at the plan's apex). The MPCs' ground models are fitted on
the same data (:func:`fit_models`): a fixed number of samples taken
round-robin over the dataset's height levels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_deepc.data import Trajectory
from problems.pogox.control.dapc import DapcConfig, HybridMPCController
from problems.pogox.control.pd import PDGains, PDHeightController, PDTracker
from problems.pogox.data.dataset import PogoXDataset
from problems.pogox.data.interaction import interaction_trajectories
from problems.pogox.ground.data_augmented import DataAugmentedGround
from problems.pogox.ground.model import GroundModel
from problems.pogox.ground.spring_damper import (
    DEFAULT_FIT,
    SpringDamperGround,
    SpringDamperModel,
)
from problems.pogox.planning.nlp import HopSettings
from problems.pogox.planning.pipeline import PERIOD_BOUNDS, hop_settings
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.types import PogoXError, TrackedHop

#: Controller names accepted by :func:`make_controller`.
CONTROLLERS = ("dapc", "sd-mpc", "pd")


def diverse_cycles(dataset: PogoXDataset, samples: int) -> set[int]:
    """Cycles taken round-robin over the height levels until they hold ``samples`` samples."""
    by_level: dict[float, list[int]] = {}
    for cycle, level in sorted(dataset.cycle_levels.items()):
        by_level.setdefault(level, []).append(cycle)
    counts = np.bincount(dataset.samples["cycle"].astype(int))
    chosen: set[int] = set()
    total = 0
    queues = [list(cycles) for _, cycles in sorted(by_level.items())]
    while total < samples and any(queues):
        for queue in queues:
            if queue and total < samples:
                cycle = queue.pop(0)
                chosen.add(cycle)
                total += int(counts[cycle])
    return chosen


@dataclass(frozen=True)
class FittedModels:
    """The ground models the MPC controllers use, fitted on the same data.

    Attributes
    ----------
    data_augmented : DataAugmentedGround
        The data transition matrix (DAPC); fitted at a horizon when first asked.
    spring_damper : SpringDamperGround
        The static law (sd-mpc).
    samples : int
        Data samples both were fitted on.
    hop_settings : HopSettings
        The hop NLP's settings for these data (DAMP's, for a re-plan).
    """

    data_augmented: DataAugmentedGround
    spring_damper: SpringDamperGround
    samples: int
    hop_settings: HopSettings

    @property
    def trajectories(self) -> list[Trajectory]:
        """The interaction data both models were fitted on."""
        return list(self.data_augmented.trajectories)

    def ground(self, controller: str) -> GroundModel:
        """The ground model of MPC controller ``controller`` (``"dapc"`` or ``"sd-mpc"``).

        Raises
        ------
        PogoXError
            For another name.
        """
        grounds: dict[str, GroundModel] = {
            "dapc": self.data_augmented,
            "sd-mpc": self.spring_damper,
        }
        if controller not in grounds:
            raise PogoXError(
                f"unknown hybrid MPC controller '{controller}'; choose 'dapc' or 'sd-mpc'"
            )
        return grounds[controller]


def fit_models(
    dataset: PogoXDataset,
    config: DapcConfig,
    samples: int,
    lambda_g: float,
    lambda_y: float,
    spring_damper_fit: str = DEFAULT_FIT,
) -> FittedModels:
    """Fit both ground models on ``samples`` samples (the predictor's history ``config.t_ini``).

    ``spring_damper_fit`` is one of
    :data:`~problems.pogox.ground.spring_damper.FITS` (default: a free offset).
    """
    trajectories = interaction_trajectories(dataset, diverse_cycles(dataset, samples))
    used = sum(len(trajectory) for trajectory in trajectories)
    return FittedModels(
        DataAugmentedGround(trajectories, config.t_ini, lambda_g, lambda_y),
        SpringDamperGround(SpringDamperModel.fit(trajectories, spring_damper_fit)),
        used,
        hop_settings(dataset, PERIOD_BOUNDS),
    )


def make_controller(
    name: str,
    robot: RobotParams,
    sim: SimulationParams,
    reference: TrackedHop,
    models: FittedModels,
    config: DapcConfig,
) -> HybridMPCController | PDTracker:
    """The controller ``name`` (one of :data:`CONTROLLERS`) for the given plan."""
    if name == "pd":
        pd = PDHeightController(
            PDGains(), robot.mass, sim.gravity, (robot.thrust_min, robot.thrust_max(sim.gravity))
        )
        return PDTracker(pd, reference)
    return HybridMPCController(robot, sim, reference, models.ground(name), config)
