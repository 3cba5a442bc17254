"""Guarded online refits: new samples in, a better predictor out, or the current one kept.

A :class:`GuardedRefit` holds the predictor in use and the Gram sums of a
refit. Samples arrive in windows (:meth:`GuardedRefit.add`); each new
regression column (a Hankel column ``[b; y_future]`` of a
:class:`~hybrid_deepc.predictors.LinearPredictor`, one per sample once
``t_ini + horizon`` samples are there; ``[u_k; 1; y_k]`` of a
:class:`~hybrid_deepc.predictors.StaticLaw`) passes two stages:

1. **Residual gate.** The column's prediction error under the predictor in
   use, ``rms(y - prediction)``, must not exceed ``gate`` times the larger
   of the median of the last ``gate_memory`` columns' errors (rejected ones
   included, so that a lasting change of the plant opens the gate after
   about half that many columns, while a spike or a short sensor fault
   stays out) and the starting fit's RMS error on its own data
   (:attr:`GuardedRefit.fit_error`; so that columns with exactly zero error,
   such as flight samples of a contact-gated predictor, do not close the
   gate), nor ``max_residual`` when given. Rejected columns never enter the sums.
2. **Held set.** Accepted columns first wait in a held set of the most recent
   ``held`` columns; the oldest one leaves it into the Gram sums. The held
   set is what a refreshed predictor is judged on, so it never saw it.

The sums forget: with ``window=N`` only the last ``N`` columns count (exact
recomputation every ``N`` columns, so rounding does not drift), with
``forgetting=lambda`` every older column's weight is multiplied by
``lambda`` per new column. The fit behind the predictor given at the start
enters with weight ``prior_weight`` (0 drops it): forgotten like any old
column under ``forgetting``, kept as a constant part under ``window``.

:meth:`GuardedRefit.refresh` solves the sums and returns the new predictor
only if its normal matrix is well conditioned (reciprocal condition at
least ``min_rcond``) and it predicts the held set better than the predictor
in use (RMS error lower by the fraction ``min_improvement``); otherwise the
predictor in use stays. Every decision is counted with its reason
(:attr:`GuardedRefit.counts`).

>>> refit = GuardedRefit(predictor, forgetting=0.999)
>>> refit.add(u_contact, y_contact)            # (T, m), (T, p): one contact's samples
>>> result = refit.refresh()                   # at the apex
>>> if result.accepted:
...     solver.update_predictor("ground", result.predictor)
"""

from __future__ import annotations

import statistics
from collections import Counter, deque
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.data import as_signal
from hybrid_deepc.errors import DataError, NotPersistentlyExcitingError
from hybrid_deepc.predictors.affine import AffinePredictor
from hybrid_deepc.predictors.layout import PredictorLayout
from hybrid_deepc.validation import real_scalar


class Refittable(Protocol):
    """What a predictor offers to be refitted from Gram sums (both predictor kinds do)."""

    layout: PredictorLayout

    @property
    def sample_depth(self) -> int:
        """Consecutive samples behind one regression column."""
        ...

    @property
    def n_targets(self) -> int:
        """Entries of the target part of a regression column."""
        ...

    def regression_columns(self, u: FloatArray, y: FloatArray) -> FloatArray:
        """Regression columns ``[regressor; target]`` of samples ``u`` (T, m), ``y`` (T, p)."""
        ...

    def column_residuals(self, columns: FloatArray) -> FloatArray:
        """Target minus prediction of each column, shape ``(k, n_targets)``."""
        ...

    def prior_gram(self) -> tuple[FloatArray | None, float]:
        """Gram sums behind the predictor's fit and their weight (``None``: none kept)."""
        ...

    def from_gram(self, gram: FloatArray, count: float) -> tuple[AffinePredictor, float]:
        """The predictor of Gram sums and the reciprocal condition of its normal matrix."""
        ...


#: Reasons of :meth:`GuardedRefit.refresh`.
ACCEPTED = "accepted"
NO_HELD_SAMPLES = "no held samples"
ILL_CONDITIONED = "ill conditioned"
NOT_EXCITING = "not persistently exciting"
NOT_BETTER = "not better on the held samples"


@dataclass(frozen=True)
class RefreshResult:
    """What :meth:`GuardedRefit.refresh` decided.

    Attributes
    ----------
    accepted : bool
        Whether :attr:`predictor` is a new predictor, now in use.
    reason : str
        :data:`ACCEPTED`, :data:`NO_HELD_SAMPLES`, :data:`ILL_CONDITIONED`,
        :data:`NOT_EXCITING` or :data:`NOT_BETTER`.
    predictor : AffinePredictor
        The predictor in use after the call (the previous one unless accepted).
    rcond : float
        Reciprocal condition estimate of the candidate's normal matrix (NaN
        when none was solved).
    current_error, candidate_error : float
        RMS prediction errors on the held samples (NaN when not computed).
    candidate : AffinePredictor or None
        The refit that was judged (accepted or not; None when none was solved).
    """

    accepted: bool
    reason: str
    predictor: AffinePredictor
    rcond: float = float("nan")
    current_error: float = float("nan")
    candidate_error: float = float("nan")
    candidate: AffinePredictor | None = None


class GuardedRefit:
    """Online refits of a predictor behind a residual gate and a held-out test.

    Parameters
    ----------
    predictor : LinearPredictor or StaticLaw
        The predictor in use at the start (and its fit's Gram sums, when it has them).
    window : int, optional
        Keep only the last ``window`` accepted columns in the sums.
    forgetting : float
        Weight factor per new column in (0, 1]; 1 keeps every column.
    prior_weight : float
        Weight (>= 0) of the starting predictor's own Gram sums.
    gate : float
        Residual gate factor (> 0; ``numpy.inf`` turns the gate off).
    gate_memory : int
        How many recent columns' errors the gate's median is taken over.
    max_residual : float, optional
        Absolute bound on a column's RMS error (in the outputs' units).
    held : int
        Size of the held set (>= 1).
    min_rcond : float
        Least reciprocal condition number of a refit's normal matrix.
    min_improvement : float
        Fraction in [0, 1) by which a refit must lower the held set's RMS error.

    Raises
    ------
    DataError
        On a predictor that cannot be refitted or a bad setting (naming it).
    """

    def __init__(
        self,
        predictor: Refittable,
        *,
        window: int | None = None,
        forgetting: float = 1.0,
        prior_weight: float = 1.0,
        gate: float = 5.0,
        gate_memory: int = 100,
        max_residual: float | None = None,
        held: int = 50,
        min_rcond: float = 1e-12,
        min_improvement: float = 0.0,
    ) -> None:
        needed = ("regression_columns", "column_residuals", "prior_gram", "from_gram")
        if not isinstance(predictor, AffinePredictor) or not all(
            hasattr(predictor, name) for name in needed
        ):
            raise DataError(
                f"GuardedRefit needs a LinearPredictor or StaticLaw, got {type(predictor).__name__}"
            )
        forgetting = real_scalar(forgetting, "forgetting factor", DataError)
        if not 0.0 < forgetting <= 1.0:
            raise DataError(f"forgetting factor must be in (0, 1], got {forgetting}")
        if window is not None and (not isinstance(window, int | np.integer) or window < 1):
            raise DataError(f"window must be a positive number of columns, got {window!r}")
        if window is not None and forgetting != 1.0:
            raise DataError("use either a sliding window or a forgetting factor, not both")
        for name, value, least in (("gate_memory", gate_memory, 1), ("held", held, 1)):
            if not isinstance(value, int | np.integer) or value < least:
                raise DataError(f"{name} must be a positive integer, got {value!r}")
        checks = {
            "prior_weight": (prior_weight, lambda v: v >= 0.0 and np.isfinite(v)),
            "gate": (gate, lambda v: v > 0.0),
            "min_rcond": (min_rcond, lambda v: 0.0 <= v < 1.0),
            "min_improvement": (min_improvement, lambda v: 0.0 <= v < 1.0),
        }
        for setting, (number, valid) in checks.items():
            if not valid(real_scalar(number, setting, DataError)):
                raise DataError(f"{setting} out of range, got {number!r}")
        if (
            max_residual is not None
            and not real_scalar(max_residual, "max_residual", DataError) > 0
        ):
            raise DataError(f"max_residual must be positive, got {max_residual!r}")
        self.predictor: Refittable = predictor
        self.window: int | None = window
        self.forgetting = float(forgetting)
        self.gate = float(gate)
        self.max_residual = max_residual
        self.min_rcond = float(min_rcond)
        self.min_improvement = float(min_improvement)
        self.counts: Counter[str] = Counter()
        layout_size = predictor.regression_columns(
            np.zeros((predictor.sample_depth, predictor.layout.m)),
            np.zeros((predictor.sample_depth, predictor.layout.p)),
        ).shape[1]
        prior, prior_count = predictor.prior_gram()
        if prior is None:
            prior, prior_count = np.zeros((layout_size, layout_size)), 0.0
        #: RMS error of the starting fit on its own data: the least scale of the gate
        self.fit_error = _fit_error(predictor, prior, prior_count)
        prior, prior_count = prior * float(prior_weight), prior_count * float(prior_weight)
        self._constant = prior if window is not None else np.zeros_like(prior)
        self._constant_count = prior_count if window is not None else 0.0
        # the sums are _scale * _sums: forgetting scales the number, not the matrix, per column
        self._sums = np.zeros_like(prior) if window is not None else prior.copy()
        self._scale = 1.0
        self._count = 0.0 if window is not None else prior_count
        self._in_sums: deque[FloatArray] = deque()
        self._since_recompute = 0
        self._held: deque[FloatArray] = deque(maxlen=held)
        self._recent_errors: deque[float] = deque(maxlen=gate_memory)
        self._tail_u = np.empty((0, predictor.layout.m))
        self._tail_y = np.empty((0, predictor.layout.p))

    # -- samples --------------------------------------------------------------------------

    @property
    def current(self) -> AffinePredictor:
        """The predictor in use."""
        return self.predictor  # type: ignore[return-value]

    @property
    def held_columns(self) -> int:
        """Columns in the held set now."""
        return len(self._held)

    def add(self, u: ArrayLike, y: ArrayLike, continues: bool = True) -> int:
        """Gate new samples and queue the accepted ones; returns how many columns were accepted.

        Parameters
        ----------
        u : array_like, shape (T, m)
        y : array_like, shape (T, p)
            New samples, oldest first (1-D for one channel).
        continues : bool
            Whether they continue the previous window in time (a Hankel
            column then spans both); False starts a new piece (e.g. the next
            contact), so no column mixes the two.

        Raises
        ------
        DataError
            On malformed or non-finite samples, or ``u`` and ``y`` of different lengths.
        """
        layout = self.predictor.layout
        u_new, y_new = as_signal("u", u, layout.m), as_signal("y", y, layout.p)
        if u_new.shape[0] != y_new.shape[0]:
            raise DataError(
                f"u and y must have the same number of samples, got {u_new.shape[0]} and "
                f"{y_new.shape[0]}"
            )
        if continues:
            u_new, y_new = np.vstack([self._tail_u, u_new]), np.vstack([self._tail_y, y_new])
        first = max(0, u_new.shape[0] - (self.predictor.sample_depth - 1))
        self._tail_u, self._tail_y = u_new[first:], y_new[first:]
        columns = self.predictor.regression_columns(u_new, y_new)
        if not columns.shape[0]:
            return 0
        residuals = self.predictor.column_residuals(columns)
        errors = np.sqrt(np.einsum("ij,ij->i", residuals, residuals) / residuals.shape[1])
        accepted = 0
        for column, error in zip(columns, errors, strict=True):
            if self._passes_gate(float(error)):
                self._queue(column)
                accepted += 1
            self._recent_errors.append(float(error))
        self.counts["accepted samples"] += accepted
        self.counts["rejected samples"] += columns.shape[0] - accepted
        return accepted

    def _passes_gate(self, error: float) -> bool:
        if self.max_residual is not None and error > self.max_residual:
            return False
        if self.gate == np.inf:
            return True
        recent = statistics.median(self._recent_errors) if self._recent_errors else 0.0
        scale = max(recent, self.fit_error)
        return scale == 0.0 or error <= self.gate * scale

    def _queue(self, column: FloatArray) -> None:
        """Into the held set; the oldest held column (when full) into the sums."""
        if len(self._held) == self._held.maxlen:
            self._accumulate(self._held[0])
        self._held.append(column)

    def _accumulate(self, column: FloatArray) -> None:
        """One column into the Gram sums (forgetting or window), in place.

        With forgetting the sums are kept as ``_scale * _sums``: a column
        multiplies ``_scale`` by the factor and adds ``column column' /
        _scale`` (one BLAS rank-one update, no pass over the matrix for the
        forgetting); the scale is folded into the matrix before it underflows.
        """
        if self.window is None:
            if self.forgetting != 1.0:
                self._scale *= self.forgetting
                if self._scale < _FOLD_SCALE_BELOW:
                    self._sums *= self._scale
                    self._scale = 1.0
            _add_outer(self._sums, column, 1.0 / self._scale)
            self._count = self.forgetting * self._count + 1.0
            return
        self._in_sums.append(column)
        _add_outer(self._sums, column, 1.0)
        if len(self._in_sums) > self.window:
            old = self._in_sums.popleft()
            _add_outer(self._sums, old, -1.0)
        self._since_recompute += 1
        if self._since_recompute >= self.window:
            stacked = np.asarray(self._in_sums)
            self._sums = stacked.T @ stacked
            self._since_recompute = 0
        self._count = float(len(self._in_sums))

    # -- refresh --------------------------------------------------------------------------

    def refresh(self) -> RefreshResult:
        """A new predictor from the sums if it passes the guards, else the current one.

        Returns
        -------
        RefreshResult
            ``accepted`` with the new predictor (now in use), or the reason it
            was not (the predictor in use unchanged).
        """
        current = self.current
        if not self._held:
            return self._decide(RefreshResult(False, NO_HELD_SAMPLES, current))
        gram = self._scale * self._sums + self._constant
        count = self._count + self._constant_count
        try:
            candidate, rcond = self.predictor.from_gram(gram, count)
        except NotPersistentlyExcitingError:
            return self._decide(RefreshResult(False, NOT_EXCITING, current))
        except DataError:  # sums not finite
            return self._decide(RefreshResult(False, ILL_CONDITIONED, current))
        if not rcond >= self.min_rcond:
            return self._decide(
                RefreshResult(False, ILL_CONDITIONED, current, rcond, candidate=candidate)
            )
        current_error = self.held_error(self.predictor)
        candidate_error = self.held_error(candidate)  # type: ignore[arg-type]
        judged = (rcond, current_error, candidate_error, candidate)
        if not candidate_error < (1.0 - self.min_improvement) * current_error:
            return self._decide(RefreshResult(False, NOT_BETTER, current, *judged))
        self.predictor = candidate  # type: ignore[assignment]
        return self._decide(RefreshResult(True, ACCEPTED, candidate, *judged))

    def held_error(self, predictor: Refittable) -> float:
        """RMS prediction error of ``predictor`` on the held samples (NaN when none is held).

        The held-out test of :meth:`refresh`; ``predictor`` of this refit's
        layout (the current one, a candidate, an earlier one).
        """
        if not self._held:
            return float("nan")
        return _rms(predictor.column_residuals(np.asarray(self._held)))

    def _decide(self, result: RefreshResult) -> RefreshResult:
        self.counts[f"refresh {result.reason}"] += 1
        return result


#: The forgetting's scale of the sums is folded into them below this (far above underflow).
_FOLD_SCALE_BELOW = 1e-100


def _add_outer(matrix: FloatArray, column: FloatArray, weight: float) -> None:
    """``matrix += weight * column column'`` in place (BLAS ``dger`` on the C-ordered square)."""
    # the transpose is Fortran-ordered: dger updates it in place; the update is symmetric
    updated = scipy.linalg.blas.dger(weight, column, column, a=matrix.T, overwrite_a=True)
    assert np.shares_memory(updated, matrix)


def _fit_error(predictor: Refittable, gram: FloatArray, count: float) -> float:
    """RMS error per target entry of the fit of ``gram`` (0 without data).

    The residual is linear in a column, so its sum of squares over the
    columns is that over any factor ``C`` of ``gram = C' C``: the rows of
    ``V sqrt(Lambda)`` of its eigen-decomposition.
    """
    if count <= 0.0 or not np.isfinite(gram).all():
        return 0.0
    eigenvalues, vectors = np.linalg.eigh(gram)
    factor = (vectors * np.sqrt(np.maximum(eigenvalues, 0.0))).T
    squares = float(np.sum(predictor.column_residuals(factor) ** 2))
    return float(np.sqrt(max(squares, 0.0) / (count * predictor.n_targets)))


def _rms(residuals: FloatArray) -> float:
    return float(np.sqrt(np.mean(residuals**2)))


__all__ = [
    "ACCEPTED",
    "ILL_CONDITIONED",
    "NOT_BETTER",
    "NOT_EXCITING",
    "NO_HELD_SAMPLES",
    "GuardedRefit",
    "Refittable",
    "RefreshResult",
]
