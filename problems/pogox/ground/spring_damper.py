"""The conventional static spring-damper ground model, fitted by least squares.

In contact, ``F = k (z_nominal - z) + c (-zdot)``: a spring of stiffness
``k`` compressed by the body's drop below touchdown height and a damper on
its velocity, with no memory. It is fitted on the same contact-gated
interaction data as the data transition matrix (inputs
``(z - z_nominal, zdot)``, output ``F``, zeros in flight): flight rows are
``0 = k * 0 + c * 0`` and do not change the least-squares solution, so the
fit is over the contact samples.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, Self

import numpy as np

from hybrid_deepc.data import Trajectory
from hybrid_deepc.errors import DataError
from hybrid_deepc.model import Affine, HybridMPC
from problems.pogox.data.dataset import PogoXDataset
from problems.pogox.data.interaction import interaction_trajectories


@dataclass(frozen=True)
class SpringDamperModel:
    """``F = k (z_nominal - z) + c (-zdot)`` in contact.

    Attributes
    ----------
    stiffness : float
        ``k`` (N/m).
    damping : float
        ``c`` (N s/m).
    """

    stiffness: float
    damping: float

    @classmethod
    def fit(cls, trajectories: Sequence[Trajectory]) -> Self:
        """Least-squares fit on interaction trajectories.

        Parameters
        ----------
        trajectories : sequence of Trajectory
            ``u = (z - z_nominal, zdot)`` shaped (T, 2), ``y = F`` shaped (T, 1).

        Raises
        ------
        DataError
            If there are no contact samples, or ``u`` is not two-channel.
        """
        u = np.vstack([t.u for t in trajectories])
        y = np.vstack([t.y for t in trajectories])[:, 0]
        if u.shape[1] != 2:
            raise DataError(f"spring-damper fit needs u = (z - z_nominal, zdot), got {u.shape}")
        contact = np.any(u != 0.0, axis=1)
        if np.count_nonzero(contact) < 2:
            raise DataError("spring-damper fit needs at least two contact samples")
        (k, c), *_ = np.linalg.lstsq(-u[contact], y[contact], rcond=None)
        return cls(float(k), float(c))

    def force(self, u: np.ndarray) -> np.ndarray:
        """Force (N) for inputs ``u = (z - z_nominal, zdot)`` shaped (..., 2); shape (...)."""
        return -(self.stiffness * u[..., 0] + self.damping * u[..., 1])


@dataclass(frozen=True)
class SpringDamperGround:
    """The static spring-damper law as a block-diagonal force matrix.

    Parameters
    ----------
    model : SpringDamperModel
        Stiffness ``k`` (N/m) and damping ``c`` (N s/m).
    """

    name: ClassVar[str] = "spring-damper"
    history_length: ClassVar[int] = 0
    model: SpringDamperModel

    @classmethod
    def from_dataset(cls, dataset: PogoXDataset) -> Self:
        """Least-squares fit on every cycle of ``dataset``."""
        return cls(SpringDamperModel.fit(interaction_trajectories(dataset)))

    def force_matrix(self, n2: int) -> np.ndarray:
        """``kron(I_n2, [-k, -c])``, shape ``(n2, 2 n2)``."""
        return np.kron(np.eye(n2), [[-self.model.stiffness, -self.model.damping]])

    def declare(self, mpc: HybridMPC, zg: Affine, zdotg: Affine, Fg: Affine) -> None:
        """``Fg = -k zg - c zdotg`` as an always-active equality."""
        k, c = self.model.stiffness, self.model.damping
        mpc.constrain(Fg == -k * zg - c * zdotg, name="spring_damper")

    def describe(self) -> dict[str, float | int | str]:
        """Name, stiffness and damping."""
        return {
            "name": self.name,
            "stiffness": self.model.stiffness,
            "damping": self.model.damping,
        }
