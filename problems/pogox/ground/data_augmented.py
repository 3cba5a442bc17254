"""Ground-phase force models of the hop planner, behind one interface.

Both models give the leg force on the body over the ``N2`` ground samples
of a hop as a *linear* function of the body's relative height and velocity
over the same samples:

    F = M_N2 @ vec([z_k - z_nominal, zdot_k] for k = 1..N2)        (N2,) = (N2, 2 N2) @ (2 N2,)

with ``vec`` time-major (``d_1, zdot_1, d_2, zdot_2, ...``), the layout of
the predictors' future inputs. ``M_N2`` is

* :class:`DataAugmentedGround`: ``G_future`` of the data transition matrix
  (thesis eq. 3.4) fitted with horizon ``N2`` on the contact-gated
  interaction data, with *zero history*: the ``t_ini`` samples before the
  first ground sample are flight samples, which the data gate to
  ``u = 0``, ``F = 0``, so the ``G_ini`` block multiplies zeros and drops
  out. The force at ground sample ``k`` may depend on the whole deformation
  history since touchdown (the mattress's Maxwell branch);
* :class:`SpringDamperGround`: the conventional static law
  ``F_k = -k (z_k - z_nominal) - c zdot_k`` (block diagonal: no memory),
  ``k`` and ``c`` fitted by least squares on the same data.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar, Protocol, Self

import numpy as np

from hybrid_deepc.data import Trajectory
from hybrid_deepc.predictors import DataTransitionMatrix
from problems.pogox.data.dataset import PogoXDataset
from problems.pogox.data.interaction import interaction_trajectories
from problems.pogox.ground.spring_damper import SpringDamperModel
from problems.pogox.robot.params import PogoXError

DEFAULT_T_INI = 30
DEFAULT_LAMBDA_G = 1.0
DEFAULT_LAMBDA_Y = 1e4


class GroundModel(Protocol):
    """A linear ground-phase force model (see the module docstring)."""

    name: ClassVar[str]

    def force_matrix(self, n2: int) -> np.ndarray:
        """``M_N2``, shape ``(n2, 2 n2)``: ground forces (N) from ``vec([z - z_nominal, zdot])``."""
        ...

    def describe(self) -> dict[str, float | int | str]:
        """JSON-ready name and parameters of the model."""
        ...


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
    """

    name: ClassVar[str] = "data-augmented"
    trajectories: Sequence[Trajectory]
    t_ini: int = DEFAULT_T_INI
    lambda_g: float = DEFAULT_LAMBDA_G
    lambda_y: float = DEFAULT_LAMBDA_Y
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
                self.trajectories, self.t_ini, n2, lambda_g=self.lambda_g, lambda_y=self.lambda_y
            )
        return self._fits[n2]

    def force_matrix(self, n2: int) -> np.ndarray:
        """``G_future`` of the horizon-``n2`` predictor, shape ``(n2, 2 n2)``."""
        return self.predictor(n2).G_future

    def describe(self) -> dict[str, float | int | str]:
        """Name, ``t_ini`` and regularisation weights."""
        return {
            "name": self.name,
            "t_ini": self.t_ini,
            "lambda_g": self.lambda_g,
            "lambda_y": self.lambda_y,
        }


@dataclass(frozen=True)
class SpringDamperGround:
    """The static spring-damper law as a block-diagonal force matrix.

    Parameters
    ----------
    model : SpringDamperModel
        Stiffness ``k`` (N/m) and damping ``c`` (N s/m).
    """

    name: ClassVar[str] = "spring-damper"
    model: SpringDamperModel

    @classmethod
    def from_dataset(cls, dataset: PogoXDataset) -> Self:
        """Least-squares fit on every cycle of ``dataset``."""
        return cls(SpringDamperModel.fit(interaction_trajectories(dataset)))

    def force_matrix(self, n2: int) -> np.ndarray:
        """``kron(I_n2, [-k, -c])``, shape ``(n2, 2 n2)``."""
        return np.kron(np.eye(n2), [[-self.model.stiffness, -self.model.damping]])

    def describe(self) -> dict[str, float | int | str]:
        """Name, stiffness and damping."""
        return {
            "name": self.name,
            "stiffness": self.model.stiffness,
            "damping": self.model.damping,
        }


#: Contacts of the data that must last at least ``N2`` samples for ``N2`` to
#: count as supported (:func:`contact_support`).
MIN_SUPPORTING_CONTACTS = 5


def contact_support(dataset: PogoXDataset, min_contacts: int = MIN_SUPPORTING_CONTACTS) -> int:
    """The longest ground phase (samples) that at least ``min_contacts`` contacts of the data last.

    This is the *support* of both ground models in ``N2``: a ground phase
    longer than the data's contacts asks the data transition matrix for
    forces at horizon steps that no data window with a contact that long
    ever showed (and the static fit was never checked against one). A length
    that only one or two contacts reach is supported no better: on mattress
    data collected at a 0.1 ms MuJoCo step (contacts of 29, 30 and, twice, 31
    samples) DAMP chose ``N2 = 31`` and planned a liftoff 5 ms later than any
    the robot then made, which cost both MPCs 10 mm in every flight.

    Raises
    ------
    PogoXError
        If fewer than ``min_contacts`` contacts are in the dataset.
    """
    contact = np.r_[0, dataset.samples["contact"].astype(bool).astype(int), 0]
    edges = np.flatnonzero(np.diff(contact))
    lengths = np.sort(edges[1::2] - edges[::2])[::-1]
    if lengths.size < min_contacts:
        raise PogoXError(
            f"the dataset has {lengths.size} contacts; the ground models need at least "
            f"{min_contacts} to support a ground phase"
        )
    return int(lengths[min_contacts - 1])
