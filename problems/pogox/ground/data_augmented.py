"""The data-augmented ground model: the data transition matrix on the interaction data.

``Fg = G_future [zg; zdotg] + G_ini [u_ini; y_ini]`` (thesis eqs. 2.14, 3.4),
fitted with horizon ``n`` on the contact-gated interaction data
(:mod:`problems.pogox.data.interaction`) and refitted (once, then cached) for
each horizon asked for. The force at ground sample ``k`` may depend on the
whole deformation history since touchdown (the mattress's Maxwell branch).

The planner uses ``G_future`` with *zero history*: the ``t_ini`` samples
before the first ground sample are flight samples, which the data gate to
``u = 0``, ``F = 0``, so the ``G_ini`` block multiplies zeros and drops out.
The online MPC declares the whole predictor, history included.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar, Self

import numpy as np

from hybrid_deepc.data import Trajectory
from hybrid_deepc.model import Affine, HybridMPC
from hybrid_deepc.predictors import DataTransitionMatrix
from problems.pogox.data.dataset import PogoXDataset
from problems.pogox.data.interaction import interaction_trajectories

DEFAULT_T_INI = 30
DEFAULT_LAMBDA_G = 1.0
DEFAULT_LAMBDA_Y = 1e4


@dataclass
class DataAugmentedGround:
    """Data transition matrix with zero history, refitted for each horizon ``N2``.

    Parameters
    ----------
    trajectories : sequence of Trajectory
        Contact-gated interaction data: ``u = (z - z_nominal, zdot)`` shaped
        (T, 2), ``y = F`` shaped (T, 1).
    t_ini : int
        History length of the fit (samples). With zero history it shapes
        ``G_future`` only through the fit.
    lambda_g, lambda_y : float
        Regularisation weights of the data transition matrix.
    forgetting : float
        Forgetting factor per Hankel column of the fits, in (0, 1]: the
        trajectories are in time order, the newest last, and older columns
        weigh less (1: all alike).
    """

    name: ClassVar[str] = "data-augmented"
    trajectories: Sequence[Trajectory]
    t_ini: int = DEFAULT_T_INI
    lambda_g: float = DEFAULT_LAMBDA_G
    lambda_y: float = DEFAULT_LAMBDA_Y
    forgetting: float = 1.0
    _fits: dict[int, DataTransitionMatrix] = field(default_factory=dict, init=False, repr=False)

    @classmethod
    def from_dataset(
        cls,
        dataset: PogoXDataset,
        t_ini: int = DEFAULT_T_INI,
        lambda_g: float = DEFAULT_LAMBDA_G,
        lambda_y: float = DEFAULT_LAMBDA_Y,
    ) -> Self:
        """The model on every cycle of ``dataset``."""
        return cls(interaction_trajectories(dataset), t_ini, lambda_g, lambda_y)

    def predictor(self, n2: int) -> DataTransitionMatrix:
        """The data transition matrix of horizon ``n2`` (fitted once, then cached).

        Raises
        ------
        NotPersistentlyExcitingError
            If the data are not rich enough for ``t_ini + n2``.
        """
        if n2 not in self._fits:
            self._fits[n2] = DataTransitionMatrix.fit(
                self.trajectories,
                self.t_ini,
                n2,
                lambda_g=self.lambda_g,
                lambda_y=self.lambda_y,
                forgetting=self.forgetting,
            )
        return self._fits[n2]

    @property
    def history_length(self) -> int:
        """``t_ini``: the history samples the predictor reads."""
        return self.t_ini

    @property
    def force_offset(self) -> float:
        """0: the data transition matrix is linear in its inputs."""
        return 0.0

    def force_matrix(self, n2: int) -> np.ndarray:
        """``G_future`` of the horizon-``n2`` predictor, shape ``(n2, 2 n2)``."""
        return self.predictor(n2).G_future

    def declare(self, mpc: HybridMPC, zg: Affine, zdotg: Affine, Fg: Affine) -> None:
        """``Fg`` tied to the horizon-``mpc.horizon`` predictor (always-active equality).

        The history enters as the parameters ``ground.u_ini``, shape
        ``(t_ini, 2)``, and ``ground.y_ini``, shape ``(t_ini, 1)``.
        """
        mpc.data_dynamics("ground", self.predictor(mpc.horizon), inputs=[zg, zdotg], output=Fg)

    def describe(self) -> dict[str, float | int | str]:
        """Name, ``t_ini``, regularisation weights (and the forgetting factor, when not 1)."""
        description: dict[str, float | int | str] = {
            "name": self.name,
            "t_ini": self.t_ini,
            "lambda_g": self.lambda_g,
            "lambda_y": self.lambda_y,
        }
        if self.forgetting != 1.0:
            description["forgetting"] = self.forgetting
        return description
