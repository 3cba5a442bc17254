"""Backends whose solver structure depends on the row types: one set-up instance per pattern."""

from __future__ import annotations

from abc import abstractmethod
from typing import Any, ClassVar, Generic

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.backends.base import QPBackend
from hybrid_deepc.backends.cache import Entry, PatternCache
from hybrid_deepc.backends.rows import row_types


class PatternCachedBackend(QPBackend, Generic[Entry]):
    """A backend whose solver structure depends on the row types: one instance per pattern.

    :meth:`update` classifies the rows
    (:func:`~hybrid_deepc.backends.rows.row_types`), looks the pattern up in a
    :class:`~hybrid_deepc.backends.cache.PatternCache` and either refreshes
    that instance's vectors (``_refresh``) or builds a new one (``_build``,
    which counts its setups).
    Subclasses implement ``_prepare`` (keep what every pattern needs from
    ``P``, ``A``), ``_build``, ``_refresh`` and ``_solve`` on ``_current``.

    Parameters
    ----------
    max_patterns : int
        Most set-up instances kept (least recently used evicted).
    **settings
        Passed through to the solver.

    Attributes
    ----------
    merge_inequalities : bool
        Class constant: patterns distinguish only free / inequality / equality
        rows (see :func:`~hybrid_deepc.backends.rows.row_types`).
    """

    merge_inequalities: ClassVar[bool] = False
    _current: Entry  # the instance of the latest update's pattern (set by setup)

    def __init__(self, max_patterns: int = 128, **settings: Any) -> None:
        super().__init__(**settings)
        self._cache: PatternCache[Entry] = PatternCache(max_patterns)

    @property
    def patterns_cached(self) -> int:
        """Number of row patterns with a set-up instance."""
        return len(self._cache)

    def _setup(
        self, P: sp.csc_matrix, q: FloatArray, A: sp.csc_matrix, l: FloatArray, u: FloatArray
    ) -> None:
        self._prepare(P, A)
        self._cache.clear()
        self._update(q, l, u)

    def _update(self, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        pattern = row_types(l, u, merge_inequalities=self.merge_inequalities)
        entry = self._cache.lookup(pattern)
        if entry is None:
            entry = self._cache.store(pattern, self._build(pattern, q, l, u))
        else:
            self._refresh(entry, q, l, u)
        self._current = entry

    @abstractmethod
    def _prepare(self, P: sp.csc_matrix, A: sp.csc_matrix) -> None:
        """Keep the matrix data every pattern's instance is built from."""

    @abstractmethod
    def _build(
        self, pattern: NDArray[np.int8], q: FloatArray, l: FloatArray, u: FloatArray
    ) -> Entry:
        """Set up a new instance for ``pattern`` with the current vectors."""

    @abstractmethod
    def _refresh(self, entry: Entry, q: FloatArray, l: FloatArray, u: FloatArray) -> None:
        """Give an existing instance the current vectors."""
