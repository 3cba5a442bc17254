"""One signal's values straight from a backend's own solution: the read-out of a control loop.

A loop reads one signal after every solve (a controller its inputs ``u``).
The general path puts the backend's ``x`` in the QP's order, expands it
(condensed form: ``x = T w + t0 + T_theta theta``), unscales it and slices
the signal out. A :class:`SignalReadout` folds those steps, for one signal
of one schedule, into what it takes from the backend's own vector ``w``
(``QPSolution.native_x``, in the order ``QPSolution.x_index`` gives):

* condensed form: ``value = R w + R_theta theta + r0`` with ``R`` the rows
  of ``D T`` in the backend's variable order (``D`` the variables'
  scaling), one product ``[R, R_theta, r0] [w; theta; 1]`` (or ``R w``
  alone when the other parts are zero, as for kept inputs);
* sparse form: ``value = D_rows * w[index[rows]]``, one gather.

The values equal the general path's up to rounding (the scaling is
multiplied into the matrices, not into the result): identical where the
signal's rows of ``T`` select entries of ``w`` (a controller's inputs when
the condensed form keeps them).
"""

from __future__ import annotations

import numpy as np

from hybrid_deepc.arrays import FloatArray, IntArray
from hybrid_deepc.compile.condensed import CondensedQP
from hybrid_deepc.compile.sparse import Block, CompiledQP

_ONE = np.ones(1)


class SignalReadout:
    """The values of one signal from a backend's own ``w``; see the module docstring.

    Parameters
    ----------
    compiled : CompiledQP
        The (scaled) compiled QP: its variables' scaling is folded in.
    condensed : CondensedQP or None
        The schedule's condensation (None in the sparse form).
    block : Block
        The signal's block of the decision vector.
    index : numpy.ndarray of int, shape (n_w,), or None
        The backend's order: the QP's vector (condensed: ``w``) is
        ``native[index]``; None when the backend hands it in the QP's order.
    """

    def __init__(
        self,
        compiled: CompiledQP,
        condensed: CondensedQP | None,
        block: Block,
        index: IntArray | None,
    ) -> None:
        self.index = index
        self.shape = block.shape
        rows = block.indices
        scaling = compiled.scaling
        scale = None if scaling is None else scaling.variables[rows]
        self._matrix: FloatArray | None = None
        self._affine = False
        if condensed is None:
            self._gather = np.arange(compiled.n)[rows] if index is None else index[rows]
            self._scale = scale
            return
        T, t0, T_theta = condensed.expansion(rows)
        if index is not None:  # columns in the backend's order: T @ w[index] == T' @ w
            T = T[:, np.argsort(index)]
        if scale is not None:
            T = T * scale[:, None]
            t0 = None if t0 is None else t0 * scale
            T_theta = None if T_theta is None else T_theta * scale[:, None]
        if t0 is not None or T_theta is not None:
            self._affine = True  # one product with [w; theta; 1]
            count = T.shape[0]
            T = np.hstack(
                (
                    T,
                    np.zeros((count, compiled.n_theta)) if T_theta is None else T_theta,
                    np.zeros((count, 1)) if t0 is None else t0[:, None],
                )
            )
        self._matrix = np.ascontiguousarray(T)

    def values(self, native: FloatArray, theta: FloatArray) -> FloatArray:
        """The signal's values, shape ``(steps, dim)``, from the backend's ``native`` vector.

        ``theta`` is the parameter vector of the solve (condensed form).
        """
        if self._matrix is None:
            value = native.take(self._gather)
            if self._scale is not None:
                value *= self._scale
            return value.reshape(self.shape)
        if self._affine:
            return self._matrix.dot(np.concatenate((native, theta, _ONE))).reshape(self.shape)
        return self._matrix.dot(native).reshape(self.shape)
