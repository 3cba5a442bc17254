"""The conventional static spring-damper ground model, fitted by least squares.

In contact, ``F = k (z_nominal - z) + c (-zdot) + F0``: a spring of stiffness
``k`` compressed by the body's drop below touchdown height, a damper on its
velocity and a constant offset ``F0``, with no memory. It is fitted on the
contact samples of the same contact-gated interaction data as the data
transition matrix (inputs ``(z - z_nominal, zdot)``, output ``F``).

Two fits (:data:`FITS`):

* ``offset`` (the default): ``k``, ``c`` and ``F0`` by least squares, the fit
  any user would make; the offset costs nothing in the MPC's QP (a constant
  in the ground-mode equality) nor in the planner's NLP;
* ``zero-offset``: ``F0 = 0``, the law through zero force at the touchdown
  height (the thesis's spring-damper). On the default mattress data its
  prediction NRMSE is about 0.063 against 0.040 with the offset.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, Self

import numpy as np

from hybrid_deepc.data import Trajectory
from hybrid_deepc.errors import DataError
from hybrid_deepc.model import Affine, HybridMPC
from hybrid_deepc.predictors import StaticLaw
from problems.pogox.data.dataset import PogoXDataset
from problems.pogox.data.interaction import interaction_trajectories

#: The spring-damper fits: a free offset (default) or through zero force at touchdown height.
FITS = ("offset", "zero-offset")
DEFAULT_FIT = "offset"


@dataclass(frozen=True)
class SpringDamperModel:
    """``F = k (z_nominal - z) + c (-zdot) + F0`` in contact.

    Attributes
    ----------
    stiffness : float
        ``k`` (N/m).
    damping : float
        ``c`` (N s/m).
    offset : float
        ``F0`` (N); zero for the ``zero-offset`` fit.
    """

    stiffness: float
    damping: float
    offset: float = 0.0

    @classmethod
    def fit(cls, trajectories: Sequence[Trajectory], fit: str = DEFAULT_FIT) -> Self:
        """Least-squares fit on the contact samples of interaction trajectories.

        Parameters
        ----------
        trajectories : sequence of Trajectory
            ``u = (z - z_nominal, zdot)`` shaped (T, 2), ``y = F`` shaped (T, 1).
        fit : str
            One of :data:`FITS`: ``"offset"`` fits ``F0`` too, ``"zero-offset"``
            fixes ``F0 = 0``.

        Raises
        ------
        DataError
            If there are fewer contact samples than parameters, ``u`` is not
            two-channel, or ``fit`` is unknown.
        """
        if fit not in FITS:
            raise DataError(f"unknown spring-damper fit '{fit}'; choose one of {', '.join(FITS)}")
        u = np.vstack([t.u for t in trajectories])
        y = np.vstack([t.y for t in trajectories])[:, 0]
        if u.shape[1] != 2:
            raise DataError(f"spring-damper fit needs u = (z - z_nominal, zdot), got {u.shape}")
        contact = np.any(u != 0.0, axis=1)
        columns = [-u[contact]]
        if fit == "offset":
            columns.append(np.ones((np.count_nonzero(contact), 1)))
        design = np.hstack(columns)
        if np.count_nonzero(contact) < design.shape[1]:
            raise DataError(
                f"the {fit} spring-damper fit needs at least {design.shape[1]} contact samples, "
                f"got {np.count_nonzero(contact)}"
            )
        solution, *_ = np.linalg.lstsq(design, y[contact], rcond=None)
        return cls(*(float(value) for value in solution))

    def force(self, u: np.ndarray) -> np.ndarray:
        """Force (N) in contact for ``u = (z - z_nominal, zdot)`` shaped (..., 2); shape (...)."""
        return self.offset - (self.stiffness * u[..., 0] + self.damping * u[..., 1])


@dataclass(frozen=True)
class SpringDamperGround:
    """The static spring-damper law as a block-diagonal force matrix and an offset.

    Parameters
    ----------
    model : SpringDamperModel
        Stiffness ``k`` (N/m), damping ``c`` (N s/m) and offset ``F0`` (N).
    """

    name: ClassVar[str] = "spring-damper"
    history_length: ClassVar[int] = 0
    model: SpringDamperModel

    @classmethod
    def from_dataset(cls, dataset: PogoXDataset, fit: str = DEFAULT_FIT) -> Self:
        """Least-squares fit (one of :data:`FITS`) on every cycle of ``dataset``."""
        return cls(SpringDamperModel.fit(interaction_trajectories(dataset), fit))

    @property
    def force_offset(self) -> float:
        """``F0`` (N), added to the force at every ground sample."""
        return self.model.offset

    def force_matrix(self, n2: int) -> np.ndarray:
        """``kron(I_n2, [-k, -c])``, shape ``(n2, 2 n2)``."""
        return np.kron(np.eye(n2), [[-self.model.stiffness, -self.model.damping]])

    def law(self, horizon: int) -> StaticLaw:
        """The law ``Fg_k = [-k, -c] [zg_k; zdotg_k] + F0`` over ``horizon`` steps, no memory."""
        k, c, f0 = self.model.stiffness, self.model.damping, self.model.offset
        return StaticLaw([[-k, -c]], [f0], horizon)

    def declare(self, mpc: HybridMPC, zg: Affine, zdotg: Affine, Fg: Affine) -> None:
        """``Fg = -k zg - c zdotg + F0`` as the data block ``ground`` (:meth:`law`).

        Declared as a block, the law's values can change without recompiling
        (:meth:`~hybrid_deepc.control.MPCSolver.update_predictor`).
        """
        mpc.data_dynamics("ground", self.law(mpc.horizon), inputs=[zg, zdotg], output=Fg)

    def describe(self) -> dict[str, float | int | str]:
        """Name, stiffness, damping and offset."""
        return {
            "name": self.name,
            "stiffness": self.model.stiffness,
            "damping": self.model.damping,
            "offset": self.model.offset,
        }
