"""The rows of a data-augmented block as a function of its predictor, on a fixed pattern.

A block ``vec(output) = G_future vec(inputs) + G_ini h + offset``
(:meth:`~hybrid_deepc.model.HybridMPC.data_dynamics`, ``h`` the history
parameters) compiles to the equality rows ``X x + Theta theta + c = 0`` with

    X     = X_output - G_future X_inputs
    Theta = Theta_output - G_future Theta_inputs - G_ini H
    c     = c_output - G_future c_inputs - offset

where ``X_*``, ``Theta_*``, ``c_*`` are the parts of the affine expressions
``output`` and ``inputs`` and ``H`` selects the history parameters. ``X``
lives in the constraint matrix ``A``, whose pattern a solver is set up
with; its pattern is therefore taken from the *structure* of ``G_future``
(:attr:`~hybrid_deepc.predictors.AffinePredictor.structure`), not from its
values: an entry is kept (possibly an explicit zero) wherever some allowed
entry of ``G_future`` meets a non-zero of ``X_inputs``, or ``X_output`` is
non-zero. A new predictor of the same layout and structure then changes
only values of ``A`` (:meth:`DataRows.matrix_values`), and ``Theta`` and
``c`` only the parameter maps and constant bounds, which a compiled QP
rebuilds (:meth:`~hybrid_deepc.compile.sparse.CompiledQP.with_predictor`).
:func:`~hybrid_deepc.compile.compile_problem` builds the block's rows with
the same :meth:`DataRows.evaluate` as every later update.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from hybrid_deepc.arrays import FloatArray, IntArray
from hybrid_deepc.errors import PredictorError
from hybrid_deepc.model.expressions import pad_columns
from hybrid_deepc.model.problem import DataBlock
from hybrid_deepc.predictors.affine import AffinePredictor
from hybrid_deepc.predictors.layout import PredictorLayout


@dataclass(frozen=True)
class DataRows:
    """The rows of one data block and how they follow its predictor.

    Attributes
    ----------
    name : str
        The block's name.
    rows : slice
        Its rows in ``A`` (the constraint ``"<name>.prediction"``).
    layout : PredictorLayout
        The layout every predictor of the block must have.
    structure : numpy.ndarray of bool, shape (p * horizon, n_regressor)
        Where ``G`` may be non-zero (the declared predictor's structure).
    predictor : AffinePredictor
        The predictor whose values the compiled QP holds.
    entry_rows, entry_columns : numpy.ndarray of int, shape (k,)
        The block's entries of ``A`` (row within the block, column), row-major.
    positions : numpy.ndarray of int, shape (k,)
        Where each entry sits in ``A.data`` (CSC); set once ``A`` is assembled.
    """

    name: str
    rows: slice
    layout: PredictorLayout
    structure: NDArray[np.bool_]
    predictor: AffinePredictor
    entry_rows: IntArray
    entry_columns: IntArray
    _X_output: FloatArray = field(repr=False)
    _X_inputs: sp.csr_matrix = field(repr=False)
    _Theta_output: FloatArray = field(repr=False)
    _Theta_inputs: FloatArray = field(repr=False)
    _history: FloatArray | None = field(repr=False)
    _c_output: FloatArray = field(repr=False)
    _c_inputs: FloatArray = field(repr=False)
    positions: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @classmethod
    def of(cls, block: DataBlock, row: int, n: int, n_theta: int) -> DataRows:
        """The rows of ``block`` starting at row ``row`` of ``A`` (``n`` variables, ``n_theta``)."""
        predictor, layout = block.predictor, block.predictor.layout
        X_inputs = pad_columns(block.inputs.X, n)
        X_output = pad_columns(block.output.X, n).toarray()
        structure = np.asarray(predictor.structure, dtype=bool)
        future = structure[:, layout.n_history :].astype(float)
        reached = future @ (X_inputs != 0).astype(float).toarray()
        entry_rows, entry_columns = np.nonzero((reached > 0) | (X_output != 0))
        history = None
        if block.history is not None:
            history = pad_columns(block.history.Theta, n_theta).toarray()
        return cls(
            name=block.name,
            rows=slice(row, row + layout.n_output),
            layout=layout,
            structure=structure,
            predictor=predictor,
            entry_rows=entry_rows.astype(np.int64),
            entry_columns=entry_columns.astype(np.int64),
            _X_output=X_output,
            _X_inputs=sp.csr_matrix(X_inputs),
            _Theta_output=pad_columns(block.output.Theta, n_theta).toarray(),
            _Theta_inputs=pad_columns(block.inputs.Theta, n_theta).toarray(),
            _history=history,
            _c_output=np.asarray(block.output.c, dtype=float),
            _c_inputs=np.asarray(block.inputs.c, dtype=float),
        )

    def check(self, predictor: object) -> AffinePredictor:
        """``predictor`` if it can replace the block's: same layout, finite, within the structure.

        Raises
        ------
        PredictorError
            Naming the block: not an :class:`AffinePredictor`, another layout
            or shape, a non-finite entry, or a non-zero where the compiled
            structure has no entry.
        """
        what = f"data block '{self.name}'"
        if not isinstance(predictor, AffinePredictor):
            raise PredictorError(
                f"{what}: the predictor must be an AffinePredictor, got {type(predictor).__name__}"
            )
        old, new = self.layout, predictor.layout
        sizes = (old.m, old.p, old.t_ini, old.horizon)
        if (new.m, new.p, new.t_ini, new.horizon) != sizes:
            raise PredictorError(
                f"{what}: the new predictor has (m, p, t_ini, horizon) = "
                f"({new.m}, {new.p}, {new.t_ini}, {new.horizon}), the block was compiled "
                f"for {sizes}"
            )
        G, offset = np.asarray(predictor.G), np.asarray(predictor.offset)
        if G.shape != self.structure.shape or offset.shape != (old.n_output,):
            raise PredictorError(
                f"{what}: the new predictor's G must be shaped {self.structure.shape} and its "
                f"offset ({old.n_output},), got {G.shape} and {offset.shape}"
            )
        for label, values in (("G", G), ("offset", offset)):
            bad = np.argwhere(~np.isfinite(values))
            if bad.size:
                raise PredictorError(
                    f"{what}: the new predictor's {label} has a non-finite entry at "
                    f"{tuple(int(i) for i in bad[0])}"
                )
        outside = np.argwhere((G != 0) & ~self.structure)
        if outside.size:
            row, column = (int(i) for i in outside[0])
            raise PredictorError(
                f"{what}: the predictor's G[{row}, {column}] = {G[row, column]:g} lies "
                "outside the structure of the block (the compiled matrix keeps no entry "
                "there): declare the block with a predictor whose structure allows it"
            )
        return predictor

    def evaluate(self, predictor: AffinePredictor) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The block's rows for ``predictor`` (assumed :meth:`check`-ed).

        Returns
        -------
        values : numpy.ndarray, shape (k,)
            ``X`` at the entries ``(entry_rows, entry_columns)``.
        Theta : numpy.ndarray, shape (p * horizon, n_theta)
        c : numpy.ndarray, shape (p * horizon,)
        """
        layout = self.layout
        G = np.asarray(predictor.G)
        G_future, G_ini = G[:, layout.n_history :], G[:, : layout.n_history]
        product = np.asarray((self._X_inputs.T @ G_future.T).T)
        X = self._X_output - product
        Theta = self._Theta_output - G_future @ self._Theta_inputs
        if self._history is not None:
            Theta = Theta - G_ini @ self._history
        c = self._c_output - G_future @ self._c_inputs - np.asarray(predictor.offset)
        return X[self.entry_rows, self.entry_columns], Theta, c

    def matrix(self, values: FloatArray, n: int) -> sp.csr_matrix:
        """The block's rows of ``A`` with ``values`` on its fixed pattern (explicit zeros kept)."""
        indptr = np.searchsorted(self.entry_rows, np.arange(self.layout.n_output + 1))
        return sp.csr_matrix(
            (values, self.entry_columns.copy(), indptr), shape=(self.layout.n_output, n)
        )

    def located(self, A: sp.csc_matrix) -> DataRows:
        """The block with :attr:`positions` found in the assembled ``A`` (canonical CSC)."""
        columns = np.repeat(np.arange(A.shape[1]), np.diff(A.indptr))
        keys = columns.astype(np.int64) * A.shape[0] + A.indices
        wanted = self.entry_columns * A.shape[0] + (self.rows.start + self.entry_rows)
        positions = np.searchsorted(keys, wanted)
        if positions.size and (
            positions.max() >= keys.size or not np.array_equal(keys[positions], wanted)
        ):
            raise AssertionError(f"data block '{self.name}': entries missing from A")
        return replace(self, positions=positions)

    def with_predictor(self, predictor: AffinePredictor) -> DataRows:
        """The block holding ``predictor``'s values."""
        return replace(self, predictor=predictor)
