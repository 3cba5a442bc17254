"""A memoryless per-step affine law ``y_k = K u_k + offset`` as a predictor.

A spring-damper ``F = -k d - c d' + F0`` is the law with inputs ``(d, d')``,
gain ``K = [-k, -c]`` and offset ``F0``. As a predictor of horizon ``N`` it
has no history (``t_ini = 0``), the block-diagonal matrix
``G = kron(I_N, K)`` (its :attr:`~StaticLaw.structure`: only the diagonal
blocks may be non-zero) and the offset repeated at every step. Declared
through :meth:`~hybrid_deepc.model.HybridMPC.data_dynamics` like a data
transition matrix, its gain and offset can be replaced without recompiling
(:meth:`~hybrid_deepc.control.MPCSolver.update_predictor`) and refitted
online (:class:`~hybrid_deepc.predictors.adaptation.GuardedRefit`).

The fit is ordinary least squares on the samples, ``[K, offset] =
argmin sum_k ||y_k - K u_k - offset||^2``, from the Gram sums of the
columns ``[u_k; 1; y_k]`` (``[u_k; y_k]`` without the offset).
"""

from __future__ import annotations

from typing import Self

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.data import as_signal
from hybrid_deepc.errors import DataError
from hybrid_deepc.predictors.affine import AffinePredictor
from hybrid_deepc.predictors.layout import PredictorLayout
from hybrid_deepc.validation import real_array


class StaticLaw(AffinePredictor):
    """``y_k = gain @ u_k + offset`` at every step of a horizon, no memory.

    Parameters
    ----------
    gain : array_like, shape (p, m)
        ``K``.
    offset : array_like, shape (p,)
        Constant part (zeros when omitted).
    horizon : int
        Steps of the prediction (the block's number of steps).
    fit_offset : bool
        Whether refits (:meth:`from_gram`) estimate the offset; when False it
        stays zero.

    Raises
    ------
    DataError
        On a non-finite or wrongly shaped gain or offset.
    """

    def __init__(
        self,
        gain: ArrayLike,
        offset: ArrayLike | None = None,
        horizon: int = 1,
        fit_offset: bool = True,
    ) -> None:
        K = np.atleast_2d(real_array(gain, "static law gain", DataError))
        if K.ndim != 2 or not np.isfinite(K).all():
            raise DataError(f"static law gain must be a finite (p, m) matrix, got shape {K.shape}")
        p, m = K.shape
        b = np.zeros(p) if offset is None else np.ravel(real_array(offset, "offset", DataError))
        if b.shape != (p,) or not np.isfinite(b).all():
            raise DataError(
                f"static law offset must be finite and shaped ({p},), got shape {b.shape}"
            )
        if not fit_offset and b.any():
            raise DataError("a static law without a fitted offset must have a zero offset")
        self.layout = PredictorLayout(p=p, m=m, t_ini=0, horizon=horizon)
        self.gain, self.law_offset, self.fit_offset = K, b, bool(fit_offset)
        self._gram: FloatArray | None = None
        self._count = 0.0

    # -- the predictor --------------------------------------------------------------------

    @property
    def G(self) -> FloatArray:
        """``kron(I_horizon, gain)``, shape ``(p * horizon, m * horizon)``."""
        return np.asarray(np.kron(np.eye(self.layout.horizon), self.gain), dtype=float)

    @property
    def offset(self) -> FloatArray:
        """The law's offset at every step, shape ``(p * horizon,)``."""
        return np.tile(self.law_offset, self.layout.horizon)

    @property
    def structure(self) -> NDArray[np.bool_]:
        """The diagonal blocks: step ``k``'s output depends on step ``k``'s input only."""
        p, m = self.gain.shape
        return np.kron(np.eye(self.layout.horizon, dtype=bool), np.ones((p, m), dtype=bool))

    def with_horizon(self, horizon: int) -> StaticLaw:
        """The same law over ``horizon`` steps."""
        law = StaticLaw(self.gain, self.law_offset, horizon, self.fit_offset)
        law._gram, law._count = self._gram, self._count
        return law

    # -- fitting ----------------------------------------------------------------------------

    @classmethod
    def fit(cls, u: ArrayLike, y: ArrayLike, horizon: int = 1, fit_offset: bool = True) -> Self:
        """Least-squares fit on samples.

        Parameters
        ----------
        u : array_like, shape (T, m)
        y : array_like, shape (T, p)
        horizon : int
        fit_offset : bool
            Estimate the offset (else it is zero).

        Raises
        ------
        DataError
            On malformed samples or too few independent ones (fewer than the
            number of coefficients, or collinear inputs).
        """
        u_array, y_array = as_signal("u", u), as_signal("y", y)
        if u_array.shape[0] != y_array.shape[0]:
            raise DataError(
                f"u and y must have the same number of samples, got {u_array.shape[0]} "
                f"and {y_array.shape[0]}"
            )
        template = cls(np.zeros((y_array.shape[1], u_array.shape[1])), None, horizon, fit_offset)
        columns = template.regression_columns(u_array, y_array)
        law, rcond = template.from_gram(columns.T @ columns, float(columns.shape[0]))
        if rcond <= 0.0:
            raise DataError(
                f"static law fit: the {columns.shape[0]} samples do not determine the "
                f"{template.n_coefficients} coefficients (inputs collinear or too few samples)"
            )
        return law  # type: ignore[return-value]

    @property
    def n_coefficients(self) -> int:
        """Coefficients per output: ``m`` (+ 1 with an offset)."""
        return self.layout.m + int(self.fit_offset)

    # -- refit hooks (hybrid_deepc.predictors.adaptation) -----------------------------------

    @property
    def sample_depth(self) -> int:
        """Consecutive samples behind one regression column: 1."""
        return 1

    @property
    def n_targets(self) -> int:
        """Entries of the target part of a regression column: ``p``."""
        return self.layout.p

    def regression_columns(self, u: FloatArray, y: FloatArray) -> FloatArray:
        """``[u_k; 1; y_k]`` per sample (without the 1 unless the offset is fitted).

        Parameters
        ----------
        u : numpy.ndarray, shape (T, m)
        y : numpy.ndarray, shape (T, p)

        Returns
        -------
        numpy.ndarray, shape (T, n_coefficients + p)
        """
        parts = [u, np.ones((u.shape[0], 1)), y] if self.fit_offset else [u, y]
        return np.hstack(parts)

    def column_residuals(self, columns: FloatArray) -> FloatArray:
        """Target minus prediction of each column, shape ``(k, p)`` (linear in the column).

        The offset multiplies the column's constant entry (1 in a sample's column).
        """
        m = self.layout.m
        predicted = columns[:, :m] @ self.gain.T
        if self.fit_offset:
            predicted += columns[:, m : m + 1] * self.law_offset
        return columns[:, self.n_coefficients :] - predicted

    def prior_gram(self) -> tuple[FloatArray | None, float]:
        """Gram sums of the fit behind this law (``None`` for a law given by value)."""
        return self._gram, self._count

    def from_gram(self, gram: FloatArray, count: float) -> tuple[StaticLaw, float]:
        """The least-squares law of Gram sums, and the reciprocal condition of its normal matrix.

        Parameters
        ----------
        gram : numpy.ndarray, shape (n_coefficients + p, n_coefficients + p)
        count : float
            Effective number of samples behind ``gram``.

        Returns
        -------
        law : StaticLaw
            This law unchanged when the normal matrix is singular.
        rcond : float
            LAPACK estimate, 0 when not positive definite.
        """
        k = self.n_coefficients
        normal, cross = gram[:k, :k], gram[k:, :k]
        try:
            factor = scipy.linalg.cho_factor(normal, check_finite=True)
            norm = np.abs(normal).sum(axis=0).max()
            rcond = float(
                scipy.linalg.lapack.dpocon(factor[0], norm, uplo="L" if factor[1] else "U")[0]
            )
        except (np.linalg.LinAlgError, ValueError):
            return self, 0.0
        coefficients = scipy.linalg.cho_solve(factor, cross.T, check_finite=False).T
        offset = coefficients[:, self.layout.m] if self.fit_offset else None
        law = StaticLaw(
            coefficients[:, : self.layout.m], offset, self.layout.horizon, self.fit_offset
        )
        law._gram, law._count = gram.copy(), float(count)
        return law, rcond


__all__ = ["StaticLaw"]
