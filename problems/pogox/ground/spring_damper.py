"""The conventional static spring-damper force model, fitted by least squares.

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
from typing import Self

import numpy as np

from hybrid_deepc.data import Trajectory
from hybrid_deepc.errors import DataError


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
