"""Trajectories, block-Hankel matrices and persistency-of-excitation checks.

Conventions (DESIGN.md): time on axis 0, signals shaped ``(T, channels)``.
A block-Hankel matrix of depth ``L`` of a signal ``w(0..T-1)`` in ``R^q`` has
``q*L`` rows and ``T-L+1`` columns; column ``j`` stacks
``w(j), w(j+1), ..., w(j+L-1)`` *time-major* (all channels of one step, then
the next step), i.e. row ``k*q + c`` holds channel ``c`` at lag ``k``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.errors import DataError, NotPersistentlyExcitingError
from hybrid_deepc.validation import positive_scalar, real_array


def as_signal(name: str, values: ArrayLike, channels: int | None = None) -> FloatArray:
    """Validate a signal and return it as a float array shaped ``(T, channels)``.

    Parameters
    ----------
    name : str
        Name of the signal, used in error messages.
    values : array_like, shape (T,) or (T, channels)
        Samples over time; a 1-D array is one channel.
    channels : int, optional
        Required number of channels.

    Returns
    -------
    numpy.ndarray, shape (T, channels)

    Raises
    ------
    DataError
        If the signal is not real numbers (strings, ragged lists, complex),
        is empty, not 1-D/2-D, has the wrong number of channels, or contains
        NaN/inf (the message names the first bad time index and channel).
    """
    array = real_array(values, f"signal '{name}'", DataError)
    if array.ndim == 1:
        array = array[:, None]
    if array.ndim != 2:
        raise DataError(f"signal '{name}' must be shaped (T, channels), got shape {array.shape}")
    if array.shape[0] == 0 or array.shape[1] == 0:
        raise DataError(f"signal '{name}' is empty (shape {array.shape})")
    if channels is not None and array.shape[1] != channels:
        raise DataError(f"signal '{name}' must have {channels} channel(s), got shape {array.shape}")
    finite = np.isfinite(array)
    if not finite.all():
        step, channel = np.argwhere(~finite)[0]
        raise DataError(
            f"signal '{name}' has a non-finite value ({array[step, channel]}) "
            f"at time index {step}, channel {channel}"
        )
    return array


@dataclass(frozen=True)
class Trajectory:
    """One input/output trajectory.

    Parameters
    ----------
    u : array_like, shape (T, m) or (T,)
        Inputs.
    y : array_like, shape (T, p) or (T,)
        Outputs.
    dt : float, optional
        Sampling period in seconds.

    Raises
    ------
    DataError
        On NaN/inf (naming the signal and first bad index), empty data,
        mismatched lengths or a non-positive ``dt``.
    """

    u: FloatArray
    y: FloatArray
    dt: float | None = None

    def __post_init__(self) -> None:
        u = as_signal("u", self.u)
        y = as_signal("y", self.y)
        if u.shape[0] != y.shape[0]:
            raise DataError(
                f"signals 'u' and 'y' must have the same length, got {u.shape[0]} and {y.shape[0]}"
            )
        if self.dt is not None:
            object.__setattr__(self, "dt", positive_scalar(self.dt, "dt", DataError))
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "y", y)

    def __len__(self) -> int:
        return self.u.shape[0]

    @property
    def m(self) -> int:
        """Number of input channels."""
        return self.u.shape[1]

    @property
    def p(self) -> int:
        """Number of output channels."""
        return self.y.shape[1]


def hankel_columns(w: FloatArray, depth: int) -> FloatArray:
    """Transpose of :func:`hankel` for a validated signal: one Hankel column per row.

    Parameters
    ----------
    w : numpy.ndarray, shape (T, q)
    depth : int

    Returns
    -------
    numpy.ndarray, shape (T - depth + 1, q * depth)
    """
    w = np.ascontiguousarray(w)
    # column j is the contiguous run of rows j .. j + depth - 1: a strided view, then a copy
    windows = np.lib.stride_tricks.as_strided(
        w, (w.shape[0] - depth + 1, depth * w.shape[1]), (w.strides[0], w.itemsize), writeable=False
    )
    return windows.copy()


def _check_depth(name: str, length: int, depth: int) -> None:
    if not isinstance(depth, int | np.integer) or depth < 1:
        raise DataError(f"Hankel depth must be a positive integer, got {depth!r}")
    if length < depth:
        raise DataError(f"signal '{name}' has {length} samples, fewer than the depth {depth}")


def hankel(w: ArrayLike, depth: int) -> FloatArray:
    """Block-Hankel matrix of one signal, time-major.

    Parameters
    ----------
    w : array_like, shape (T, q) or (T,)
        The signal.
    depth : int
        Number of block rows ``L`` (1 <= L <= T).

    Returns
    -------
    numpy.ndarray, shape (q * depth, T - depth + 1)
    """
    signal = as_signal("w", w)
    _check_depth("w", signal.shape[0], depth)
    return np.ascontiguousarray(hankel_columns(signal, depth).T)


def hankel_mosaic(pieces: Sequence[ArrayLike], depth: int) -> FloatArray:
    """Mosaic block-Hankel matrix: the Hankel matrices of several trajectories side by side.

    Parameters
    ----------
    pieces : sequence of array_like, each shaped (T_i, q) or (T_i,)
        Trajectories with the same number of channels, each at least ``depth`` long.
    depth : int
        Number of block rows ``L``.

    Returns
    -------
    numpy.ndarray, shape (q * depth, sum_i (T_i - depth + 1))
    """
    if len(pieces) == 0:
        raise DataError("hankel_mosaic needs at least one trajectory, got none")
    signals = [as_signal(f"pieces[{i}]", piece) for i, piece in enumerate(pieces)]
    channels = signals[0].shape[1]
    for i, signal in enumerate(signals):
        if signal.shape[1] != channels:
            raise DataError(
                f"signal 'pieces[{i}]' has {signal.shape[1]} channels, pieces[0] has {channels}"
            )
        _check_depth(f"pieces[{i}]", signal.shape[0], depth)
    return np.ascontiguousarray(np.vstack([hankel_columns(signal, depth) for signal in signals]).T)


@dataclass(frozen=True)
class ExcitationReport:
    """Result of :func:`persistency_of_excitation`.

    Attributes
    ----------
    rank : int
        Numerical rank of ``H_order(u)``.
    required : int
        ``m * order``, the rank for persistency of excitation.
    ok : bool
        ``rank == required``.
    columns : int
        Number of Hankel columns available.
    additional_samples : int
        When not ok: a lower bound on how many more samples are needed
        (``required - columns`` when there are too few columns; 0 when the data
        is long enough but the input is not rich enough, e.g. constant).
    """

    rank: int
    required: int
    ok: bool
    columns: int
    additional_samples: int

    def error(self, what: str) -> NotPersistentlyExcitingError:
        """Build the typed error describing this (failed) report for ``what``."""
        hint = (
            f"at least {self.additional_samples} more samples are needed"
            if self.additional_samples
            else "the data is long enough but the input is not rich enough (e.g. constant)"
        )
        return NotPersistentlyExcitingError(
            f"{what}: input is not persistently exciting: Hankel rank found {self.rank}, "
            f"rank needed {self.required} ({self.columns} columns); {hint}",
            rank=self.rank,
            required=self.required,
            additional_samples=self.additional_samples,
        )


def default_rank_rtol(rows: int) -> float:
    """Relative singular-value tolerance used for numerical ranks of Hankel matrices.

    The rank is computed from the eigenvalues of the Gram matrix ``H H'``
    (cost linear in the number of samples). Rounding in the Gram matrix perturbs
    its eigenvalues by about ``rows * eps * lambda_max``, i.e. singular values of
    ``H`` are resolved down to ``sqrt(rows * eps) * sigma_max``. The tolerance is
    ten times that: singular values below ``10 * sqrt(rows * eps) * sigma_max``
    count as zero (about ``1.5e-6 * sigma_max`` for 100 rows).
    """
    return 10.0 * float(np.sqrt(rows * np.finfo(float).eps))


def rank_from_gram(gram: FloatArray, rtol: float | None = None) -> int:
    """Numerical rank of ``H`` from its Gram matrix ``H H'``.

    Parameters
    ----------
    gram : numpy.ndarray, shape (r, r)
        Symmetric positive semi-definite Gram matrix.
    rtol : float, optional
        Relative tolerance on singular values; default :func:`default_rank_rtol`.

    Returns
    -------
    int
    """
    rows = gram.shape[0]
    tolerance = default_rank_rtol(rows) if rtol is None else rtol
    eigenvalues = np.linalg.eigvalsh(gram)
    singular = np.sqrt(np.clip(eigenvalues, 0.0, None))
    if singular[-1] == 0.0:
        return 0
    return int(np.count_nonzero(singular > tolerance * singular[-1]))


def excitation_report(
    gram: FloatArray, m: int, order: int, columns: int, rtol: float | None = None
) -> ExcitationReport:
    """Persistency-of-excitation report from the Gram matrix of ``H_order(u)``.

    Parameters
    ----------
    gram : numpy.ndarray, shape (m * order, m * order)
        ``H H'`` of the (mosaic) input Hankel matrix of depth ``order``.
    m : int
        Number of input channels.
    order : int
        Order of excitation checked.
    columns : int
        Number of Hankel columns behind ``gram``.
    rtol : float, optional
        See :func:`rank_from_gram`.
    """
    required = m * order
    rank = rank_from_gram(gram, rtol)
    ok = rank == required
    additional = 0 if ok else max(0, required - columns)
    return ExcitationReport(rank, required, ok, columns, additional)


def persistency_of_excitation(
    u: ArrayLike | Sequence[ArrayLike], order: int, rtol: float | None = None
) -> ExcitationReport:
    """Check whether an input is persistently exciting of a given order.

    ``u`` is PE of order ``L`` if ``rank H_L(u) = m * L``. Several trajectories
    (a list of arrays) are checked through their mosaic Hankel matrix.

    Parameters
    ----------
    u : array_like, shape (T, m) or (T,), or a sequence of such arrays
        The input signal(s).
    order : int
        The order ``L``.
    rtol : float, optional
        Relative singular-value tolerance of the numerical rank; default
        :func:`default_rank_rtol` (documented there).

    Returns
    -------
    ExcitationReport
        ``rank``, ``required``, ``ok`` and, when not ok, ``additional_samples``.
        Too short a signal is reported (not raised): all its samples count as
        missing columns.
    """
    pieces = [u] if isinstance(u, np.ndarray) or not isinstance(u, Sequence) else list(u)
    if len(pieces) == 0:
        raise DataError("persistency_of_excitation needs at least one input trajectory")
    if not isinstance(order, int | np.integer) or order < 1:
        raise DataError(f"excitation order must be a positive integer, got {order!r}")
    signals = [as_signal(f"u[{i}]" if len(pieces) > 1 else "u", p) for i, p in enumerate(pieces)]
    m = signals[0].shape[1]
    long_enough = [s for s in signals if s.shape[0] >= order]
    if not long_enough:
        longest = max(s.shape[0] for s in signals)
        # a single piece needs order - longest more samples to form its first column,
        # then m*order - 1 more to reach m*order columns
        missing = order - longest + m * order - 1
        return ExcitationReport(0, m * order, False, 0, missing)
    columns = np.vstack([hankel_columns(s, order) for s in long_enough])
    return excitation_report(columns.T @ columns, m, order, columns.shape[0], rtol)
