"""Vector layout shared by the linear data-driven predictors.

A predictor with ``m`` inputs, ``p`` outputs, history length ``t_ini`` and
horizon ``horizon`` maps

    b = [u_ini; y_ini; u_future]    (time-major blocks)

of length ``(m + p) * t_ini + m * horizon`` to the stacked future outputs
``y_future`` of length ``p * horizon`` (time-major). One Hankel column of the
data is laid out the same way followed by its future outputs:
``[u_past; y_past; u_future; y_future]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.data import as_signal, hankel_columns
from hybrid_deepc.errors import DataError, PredictorError


@dataclass(frozen=True)
class PredictorLayout:
    """Sizes and index ranges of a predictor's regressor ``b`` and output.

    Parameters
    ----------
    m, p : int
        Numbers of input and output channels.
    t_ini : int
        History length (samples); 0 for a predictor without memory.
    horizon : int
        Prediction horizon (samples).
    """

    m: int
    p: int
    t_ini: int
    horizon: int

    def __post_init__(self) -> None:
        for name in ("m", "p", "t_ini", "horizon"):
            value = getattr(self, name)
            least = 0 if name == "t_ini" else 1
            if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < least:
                kind = "a non-negative" if least == 0 else "a positive"
                raise DataError(f"predictor {name} must be {kind} integer, got {value!r}")

    @property
    def depth(self) -> int:
        """Hankel depth ``L = t_ini + horizon``."""
        return self.t_ini + self.horizon

    @property
    def n_history(self) -> int:
        """Length of ``[u_ini; y_ini]``: ``(m + p) * t_ini``."""
        return (self.m + self.p) * self.t_ini

    @property
    def n_regressor(self) -> int:
        """Length of ``b``: ``(m + p) * t_ini + m * horizon``."""
        return self.n_history + self.m * self.horizon

    @property
    def n_output(self) -> int:
        """Length of ``y_future``: ``p * horizon``."""
        return self.p * self.horizon

    @property
    def y_past(self) -> slice:
        """Index range of ``y_ini`` inside ``b`` (the slacked rows)."""
        return slice(self.m * self.t_ini, self.n_history)

    @property
    def input_rows(self) -> np.ndarray:
        """Indices of ``b`` that hold inputs (``u_ini`` then ``u_future``), time order."""
        return np.r_[0 : self.m * self.t_ini, self.n_history : self.n_regressor]

    def data_columns(self, u: FloatArray, y: FloatArray) -> FloatArray:
        """Hankel columns ``[u_past; y_past; u_future; y_future]`` of one trajectory.

        Parameters
        ----------
        u : numpy.ndarray, shape (T, m)
        y : numpy.ndarray, shape (T, p)

        Returns
        -------
        numpy.ndarray, shape (T - depth + 1, n_regressor + n_output)
            One row per Hankel column (empty when ``T < depth``).
        """
        count = u.shape[0] - self.depth + 1
        if count <= 0:
            return np.empty((0, self.n_regressor + self.n_output))
        hu = hankel_columns(u, self.depth)
        hy = hankel_columns(y, self.depth)
        split_u, split_y = self.m * self.t_ini, self.p * self.t_ini
        return np.hstack([hu[:, :split_u], hy[:, :split_y], hu[:, split_u:], hy[:, split_y:]])

    def regressor(self, u_ini: ArrayLike, y_ini: ArrayLike, u_future: ArrayLike) -> FloatArray:
        """Validate the three windows and stack them into ``b``.

        Parameters
        ----------
        u_ini : array_like, shape (t_ini, m)
        y_ini : array_like, shape (t_ini, p)
        u_future : array_like, shape (horizon, m)

        Returns
        -------
        numpy.ndarray, shape (n_regressor,)
        """
        return np.concatenate(
            [
                self._window("u_ini", u_ini, self.t_ini, self.m).ravel(),
                self._window("y_ini", y_ini, self.t_ini, self.p).ravel(),
                self._window("u_future", u_future, self.horizon, self.m).ravel(),
            ]
        )

    def history(self, u_ini: ArrayLike, y_ini: ArrayLike) -> FloatArray:
        """Validate and stack the history ``[u_ini; y_ini]``, shape ``(n_history,)``."""
        return np.concatenate(
            [
                self._window("u_ini", u_ini, self.t_ini, self.m).ravel(),
                self._window("y_ini", y_ini, self.t_ini, self.p).ravel(),
            ]
        )

    @staticmethod
    def _window(name: str, values: ArrayLike, steps: int, channels: int) -> FloatArray:
        if steps == 0 and (values is None or np.size(values) == 0):
            return np.empty((0, channels))
        try:
            window = as_signal(name, values)
        except DataError as error:
            raise PredictorError(str(error)) from error
        if window.shape != (steps, channels):
            one_channel = f" or ({steps},)" if channels == 1 else ""
            raise PredictorError(
                f"'{name}' must be shaped ({steps}, {channels}){one_channel}, "
                f"got shape {np.shape(values)}"
            )
        return window
