"""The ground-force model of PogoX: one interface for the planner and the online MPC.

In contact, the leg force on the body over ``n`` ground samples is a *linear*
function of the body's height relative to touchdown and its velocity over the
same samples (and, for a model with memory, of the samples before them)::

    F = M_n @ vec([z_k - z_nominal, zdot_k] for k = 1..n) + F0 (+ G_ini history)     (n,)

with ``vec`` time-major (``d_1, zdot_1, d_2, zdot_2, ...``), the layout of the
predictors' future inputs. Two models implement :class:`GroundModel`:

* :class:`~problems.pogox.ground.data_augmented.DataAugmentedGround`: the
  data transition matrix (thesis eq. 3.4) fitted on the contact-gated
  interaction data, ``M_n = G_future`` of the horizon-``n`` fit; it reads the
  last ``t_ini`` samples of ``(z - z_nominal, zdot, F)`` as history;
* :class:`~problems.pogox.ground.spring_damper.SpringDamperGround`: the
  conventional static law ``F_k = -k (z_k - z_nominal) - c zdot_k + F0`` (block
  diagonal ``M_n``, no memory).

The planner (:mod:`problems.pogox.planning.nlp`) uses :meth:`GroundModel.force_matrix`
and :attr:`GroundModel.force_offset` with zero history (the samples before
touchdown are flight samples, zeros in the data); the online MPC
(:mod:`problems.pogox.control.dapc`) declares the model in its QP with
:meth:`GroundModel.declare`.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from hybrid_deepc.model import Affine, HybridMPC


class GroundModel(Protocol):
    """A linear ground-phase force model (see the module docstring).

    Attributes
    ----------
    name : str
        ``"data-augmented"`` or ``"spring-damper"``.
    history_length : int
        Samples of past ``(z - z_nominal, zdot, F)`` the model reads (0: none).
    """

    @property
    def name(self) -> str:
        """``"data-augmented"`` or ``"spring-damper"``."""
        ...

    @property
    def history_length(self) -> int:
        """Samples of past ``(z - z_nominal, zdot, F)`` the model reads (0: none)."""
        ...

    @property
    def force_offset(self) -> float:
        """``F0`` (N), added at every ground sample (0 for a linear model)."""
        ...

    def force_matrix(self, n2: int) -> np.ndarray:
        """``M_n2``, shape ``(n2, 2 n2)``: ground forces (N) from ``vec([z - z_nominal, zdot])``."""
        ...

    def declare(self, mpc: HybridMPC, zg: Affine, zdotg: Affine, Fg: Affine) -> None:
        """Tie the ground force ``Fg`` of ``mpc`` to ``(zg, zdotg)`` over its horizon.

        A model with history adds the parameters ``ground.u_ini`` (shape
        ``(history_length, 2)``) and ``ground.y_ini`` (``(history_length, 1)``).
        """
        ...

    def describe(self) -> dict[str, float | int | str]:
        """JSON-ready name and parameters of the model."""
        ...
