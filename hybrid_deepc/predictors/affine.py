"""The interface every predictor of a data-augmented block offers: ``y_future = G b + offset``.

:meth:`~hybrid_deepc.model.HybridMPC.data_dynamics` ties signals to any
:class:`AffinePredictor`: the Hankel-data predictors of
:mod:`hybrid_deepc.predictors.linear` (history, no offset) and the memoryless
per-step law of :mod:`hybrid_deepc.predictors.law` (no history, an offset).
The compiled QP keeps the *structure* of ``G`` (:attr:`AffinePredictor.structure`,
which entries may be non-zero) in the pattern of its constraint matrix, so a
predictor with new values and the same structure replaces the old one without
recompiling (:meth:`~hybrid_deepc.control.MPCSolver.update_predictor`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.predictors.layout import PredictorLayout


class AffinePredictor(ABC):
    """A predictor ``y_future = G b + offset`` with ``b = [u_ini; y_ini; u_future]``.

    Attributes
    ----------
    layout : PredictorLayout
        Sizes ``m, p, t_ini, horizon`` and the layout of ``b`` (``t_ini`` may be 0).
    """

    layout: PredictorLayout

    @property
    @abstractmethod
    def G(self) -> FloatArray:
        """The predictor matrix, shape ``(p * horizon, (m + p) * t_ini + m * horizon)``."""

    @property
    def offset(self) -> FloatArray:
        """Constant part of the prediction, shape ``(p * horizon,)`` (time-major); zeros here."""
        return np.zeros(self.layout.n_output)

    @property
    def structure(self) -> NDArray[np.bool_]:
        """Which entries of :attr:`G` may be non-zero, shape of ``G``; all of them here.

        The compiled QP reserves a matrix entry for each: a replacement
        predictor must be zero wherever this is False.
        """
        return np.ones((self.layout.n_output, self.layout.n_regressor), dtype=bool)

    @property
    def G_ini(self) -> FloatArray:
        """Columns of ``G`` that multiply the history ``[vec(u_ini); vec(y_ini)]``.

        Shape ``(p * horizon, (m + p) * t_ini)``; ``vec`` is time-major with the
        oldest sample first: column ``j * m + i`` multiplies channel ``i`` of
        ``u_ini[j]``, column ``m * t_ini + j * p + i`` channel ``i`` of ``y_ini[j]``.
        """
        return self.G[:, : self.layout.n_history]

    @property
    def G_future(self) -> FloatArray:
        """Columns of ``G`` that multiply the future inputs ``u_future``."""
        return self.G[:, self.layout.n_history :]

    @property
    def t_ini(self) -> int:
        """History length (samples)."""
        return self.layout.t_ini

    @property
    def horizon(self) -> int:
        """Prediction horizon (samples)."""
        return self.layout.horizon

    def predict(self, u_ini: ArrayLike, y_ini: ArrayLike, u_future: ArrayLike) -> FloatArray:
        """Predict the future outputs.

        Parameters
        ----------
        u_ini : array_like, shape (t_ini, m)
            Past inputs, oldest first.
        y_ini : array_like, shape (t_ini, p)
            Past outputs, oldest first.
        u_future : array_like, shape (horizon, m)
            Future inputs.

        Returns
        -------
        numpy.ndarray, shape (horizon, p)

        Raises
        ------
        PredictorError
            On a wrong shape or a non-finite value (naming the window).
        """
        b = self.layout.regressor(u_ini, y_ini, u_future)
        return (self.G @ b + self.offset).reshape(self.layout.horizon, self.layout.p)


__all__ = ["AffinePredictor"]
