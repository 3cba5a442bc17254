"""Affine expressions over a horizon: the building blocks of the declarative layer.

An :class:`Affine` expression has a shape ``(steps, dim)``: one row per time step
of the horizon, one column per channel. Its values are affine in the decision
vector ``x`` and the parameter vector ``theta`` of the problem that owns it:

    vec(expr) = X @ x + Theta @ theta + c        (vec is time-major: step by step)

with sparse ``X`` and ``Theta``. Expressions support ``+``, ``-``, scaling by
scalars or arrays, ``M @ expr`` (a matrix applied to the channels of every
step), time slicing ``expr[1:]`` and channel selection ``expr[:, 0]``, and
comparisons ``==``, ``<=``, ``>=`` that build :class:`Constraint` objects.
A product of two expressions that both depend on ``x`` or ``theta`` is not
affine and raises :class:`ModelError`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.errors import HybridDeepcError
from hybrid_deepc.validation import real_array

if TYPE_CHECKING:
    from hybrid_deepc.model.problem import HybridMPC


class ModelError(HybridDeepcError, ValueError):
    """A problem definition is invalid (unknown name, shape mismatch, non-convexity...)."""


def pad_columns(matrix: sp.csr_matrix, columns: int) -> sp.csr_matrix:
    """The same matrix with zero columns appended up to ``columns``."""
    if matrix.shape[1] == columns:
        return matrix
    return sp.csr_matrix((matrix.data, matrix.indices, matrix.indptr), (matrix.shape[0], columns))


class Affine:
    """Affine expression ``vec(expr) = X x + Theta theta + c`` shaped ``(steps, dim)``.

    Users obtain expressions from a problem's signals and parameters
    (:class:`Signal`, :class:`Parameter`) and combine them with operators.
    """

    __array_ufunc__ = None  # numpy defers to our reflected operators (M @ expr, 2.0 * expr)
    __hash__ = None  # type: ignore[assignment]  # == builds a constraint

    def __init__(
        self,
        owner: HybridMPC,
        steps: int,
        dim: int,
        X: sp.csr_matrix,
        Theta: sp.csr_matrix,
        c: FloatArray,
        label: str,
    ) -> None:
        self.owner = owner
        self.steps = steps
        self.dim = dim
        self.X = X
        self.Theta = Theta
        self.c = c
        self.label = label

    # -- shape -------------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int]:
        """``(steps, dim)``."""
        return (self.steps, self.dim)

    @property
    def size(self) -> int:
        """``steps * dim``."""
        return self.steps * self.dim

    @property
    def is_constant(self) -> bool:
        """True when the expression depends on neither ``x`` nor ``theta``."""
        return self.X.nnz == 0 and self.Theta.nnz == 0

    def __repr__(self) -> str:
        return f"Affine({self.label}, shape={self.shape})"

    # -- construction helpers ----------------------------------------------------------

    def _like(
        self, steps: int, dim: int, X: sp.spmatrix, Theta: sp.spmatrix, c: FloatArray, label: str
    ) -> Affine:
        return Affine(self.owner, steps, dim, sp.csr_matrix(X), sp.csr_matrix(Theta), c, label)

    def _constant(self, value: ArrayLike) -> Affine:
        """Broadcast a constant to this expression's shape."""
        array = real_array(value, f"constant combined with '{self.label}'", ModelError)
        try:
            full = np.broadcast_to(array, self.shape)
        except ValueError:
            raise ModelError(
                f"constant of shape {array.shape} does not broadcast to the shape "
                f"{self.shape} of '{self.label}'"
            ) from None
        if not np.isfinite(full).all():
            raise ModelError(f"constant combined with '{self.label}' has NaN/inf entries")
        n_x, n_theta = self.owner.n_variables, self.owner.n_parameters
        return self._like(
            self.steps,
            self.dim,
            sp.csr_matrix((self.size, n_x)),
            sp.csr_matrix((self.size, n_theta)),
            full.ravel().copy(),
            "const",
        )

    def _coerce(self, other: object) -> Affine:
        if isinstance(other, Affine):
            if other.owner is not self.owner:
                raise ModelError(f"'{self.label}' and '{other.label}' belong to different problems")
            return other
        if isinstance(other, int | float | np.ndarray | np.number | list | tuple):
            return self._constant(other)
        raise ModelError(f"cannot combine '{self.label}' with a {type(other).__name__}")

    def _repeat_steps(self, steps: int) -> Affine:
        """Broadcast a one-step expression to ``steps`` steps."""
        if self.steps == steps:
            return self
        if self.steps != 1:
            raise ModelError(
                f"'{self.label}' has {self.steps} steps and cannot broadcast to {steps}"
            )
        select = sp.csr_matrix(np.tile(np.eye(self.dim), (steps, 1)))
        return self._like(
            steps,
            self.dim,
            select @ self.X,
            select @ self.Theta,
            np.tile(self.c, steps),
            self.label,
        )

    def _aligned(self, other: object) -> tuple[Affine, Affine]:
        right = self._coerce(other)
        if right.dim != self.dim or (
            right.steps != self.steps and 1 not in (right.steps, self.steps)
        ):
            raise ModelError(
                f"shape mismatch: '{self.label}' has shape {self.shape}, "
                f"'{right.label}' has shape {right.shape}"
            )
        steps = max(self.steps, right.steps)
        return self._repeat_steps(steps), right._repeat_steps(steps)

    # -- arithmetic --------------------------------------------------------------------

    def _combine(self, other: object, sign: float, label: str) -> Affine:
        left, right = self._aligned(other)
        n_x, n_theta = self.owner.n_variables, self.owner.n_parameters
        return left._like(
            left.steps,
            left.dim,
            pad_columns(left.X, n_x) + sign * pad_columns(right.X, n_x),
            pad_columns(left.Theta, n_theta) + sign * pad_columns(right.Theta, n_theta),
            left.c + sign * right.c,
            label,
        )

    def __add__(self, other: object) -> Affine:
        return self._combine(other, 1.0, f"{self.label} + {_label(other)}")

    __radd__ = __add__

    def __neg__(self) -> Affine:
        return self._like(self.steps, self.dim, -self.X, -self.Theta, -self.c, f"-{self.label}")

    def __sub__(self, other: object) -> Affine:
        return self._combine(other, -1.0, f"{self.label} - {_label(other)}")

    def __rsub__(self, other: object) -> Affine:
        result = -self._combine(other, -1.0, "")
        result.label = f"{_label(other)} - {self.label}"
        return result

    def __mul__(self, other: object) -> Affine:
        if isinstance(other, Affine):
            if other.is_constant:
                other = other.c.reshape(other.shape)
            elif self.is_constant:
                return other * self.c.reshape(self.shape)
            else:
                raise ModelError(
                    f"product of '{self.label}' and '{other.label}' is not affine "
                    "(both depend on decision variables or parameters)"
                )
        scale = real_array(other, f"factor of '{self.label}'", ModelError)
        if not np.isfinite(scale).all():
            raise ModelError(f"scaling '{self.label}' by NaN/inf")
        try:
            factors = np.broadcast_to(scale, self.shape).ravel()
        except ValueError:
            raise ModelError(
                f"factor of shape {scale.shape} does not broadcast to the shape "
                f"{self.shape} of '{self.label}'"
            ) from None
        diagonal = sp.diags(factors)
        return self._like(
            self.steps,
            self.dim,
            diagonal @ self.X,
            diagonal @ self.Theta,
            factors * self.c,
            f"{scale if scale.ndim == 0 else 'w'}*{self.label}",
        )

    __rmul__ = __mul__

    def __truediv__(self, other: object) -> Affine:
        return self * (1.0 / real_array(other, f"divisor of '{self.label}'", ModelError))

    def __rmatmul__(self, matrix: ArrayLike) -> Affine:
        """``M @ expr``: apply ``M`` (shape ``(k, dim)``) to the channels of every step."""
        array = np.atleast_2d(real_array(matrix, f"matrix applied to '{self.label}'", ModelError))
        if array.shape[1] != self.dim:
            raise ModelError(
                f"matrix of shape {array.shape} cannot multiply '{self.label}' with {self.dim} "
                "channel(s)"
            )
        if not np.isfinite(array).all():
            raise ModelError(f"matrix applied to '{self.label}' has NaN/inf entries")
        block = sp.kron(sp.identity(self.steps), sp.csr_matrix(array), format="csr")
        return self._like(
            self.steps,
            array.shape[0],
            block @ self.X,
            block @ self.Theta,
            block @ self.c,
            f"M@{self.label}",
        )

    def __matmul__(self, other: object) -> Affine:
        raise ModelError(
            f"'{self.label} @ ...' is not supported: write 'M @ {self.label}' to apply a "
            "matrix to the channels"
        )

    def map_stacked(self, matrix: ArrayLike, steps: int, dim: int, label: str) -> Affine:
        """Apply a matrix to the whole stacked vector ``vec(expr)``.

        Parameters
        ----------
        matrix : array_like, shape (steps * dim, self.size)
        steps, dim : int
            Shape of the result.
        label : str
        """
        array = real_array(matrix, f"matrix mapping '{self.label}'", ModelError)
        if array.shape != (steps * dim, self.size):
            raise ModelError(
                f"matrix of shape {array.shape} cannot map '{self.label}' (size {self.size}) "
                f"to shape ({steps}, {dim})"
            )
        block = sp.csr_matrix(array)
        return self._like(steps, dim, block @ self.X, block @ self.Theta, array @ self.c, label)

    # -- indexing ----------------------------------------------------------------------

    def __getitem__(self, key: int | slice | tuple[int | slice, int | slice]) -> Affine:
        time_key, channel_key = key if isinstance(key, tuple) else (key, slice(None))
        steps = np.arange(self.steps)[time_key]
        channels = np.arange(self.dim)[channel_key]
        steps, channels = np.atleast_1d(steps), np.atleast_1d(channels)
        if steps.size == 0 or channels.size == 0:
            raise ModelError(f"index {key!r} selects nothing from '{self.label}' {self.shape}")
        rows = (steps[:, None] * self.dim + channels[None, :]).ravel()
        return self._like(
            steps.size,
            channels.size,
            self.X[rows],
            self.Theta[rows],
            self.c[rows],
            f"{self.label}[{_describe(time_key)}]",
        )

    # -- constraints -------------------------------------------------------------------

    def __eq__(self, other: object) -> Constraint:  # type: ignore[override]
        return Constraint(self - other, "==")

    def __le__(self, other: object) -> Constraint:
        return Constraint(self - other, "<=")

    def __ge__(self, other: object) -> Constraint:
        return Constraint(self._coerce(other) - self, "<=")


def _label(value: object) -> str:
    return value.label if isinstance(value, Affine) else "const"


def _describe(key: object) -> str:
    if isinstance(key, slice):
        start = "" if key.start is None else key.start
        stop = "" if key.stop is None else key.stop
        return f"{start}:{stop}" + ("" if key.step is None else f":{key.step}")
    return str(key)


@dataclass
class Constraint:
    """``expr == 0`` or ``expr <= 0`` elementwise, built by comparing expressions."""

    expr: Affine
    sense: Literal["==", "<="]

    def __bool__(self) -> bool:
        raise ModelError(
            "a constraint has no truth value: pass it to HybridMPC.constrain(...) "
            "(chained comparisons like 'a <= x <= b' are not supported; write two constraints)"
        )


class Signal(Affine):
    """A decision variable over the horizon, shaped ``(steps, dim)``.

    Attributes
    ----------
    name : str
    kind : {"state", "input", "auxiliary", "variable"}
    offset : int
        Index of its first entry in the decision vector ``x``.
    scale : numpy.ndarray or None, shape (steps * dim,)
        Its ``scale=`` hint (time-major), if given.
    bounds : tuple of numpy.ndarray or None
        Its constant bounds ``(lower, upper)``, each ``(steps * dim,)``, if declared.
    """

    def __init__(self, owner: HybridMPC, name: str, kind: str, steps: int, dim: int, offset: int):
        size = steps * dim
        X = sp.csr_matrix(
            (np.ones(size), (np.arange(size), offset + np.arange(size))),
            shape=(size, owner.n_variables),
        )
        super().__init__(
            owner, steps, dim, X, sp.csr_matrix((size, owner.n_parameters)), np.zeros(size), name
        )
        self.name = name
        self.kind = kind
        self.offset = offset
        self.scale: FloatArray | None = None
        self.bounds: tuple[FloatArray, FloatArray] | None = None

    @property
    def indices(self) -> slice:
        """Range of this signal inside the decision vector ``x``."""
        return slice(self.offset, self.offset + self.size)


class Parameter(Affine):
    """A value set at solve time, shaped ``(steps, dim)`` (``steps == 1`` broadcasts)."""

    def __init__(self, owner: HybridMPC, name: str, steps: int, dim: int, offset: int):
        size = steps * dim
        Theta = sp.csr_matrix(
            (np.ones(size), (np.arange(size), offset + np.arange(size))),
            shape=(size, owner.n_parameters),
        )
        super().__init__(
            owner, steps, dim, sp.csr_matrix((size, owner.n_variables)), Theta, np.zeros(size), name
        )
        self.name = name
        self.offset = offset

    @property
    def indices(self) -> slice:
        """Range of this parameter inside the parameter vector ``theta``."""
        return slice(self.offset, self.offset + self.size)


def hstack(expressions: Sequence[Affine]) -> Affine:
    """Concatenate expressions with the same number of steps along the channels.

    Parameters
    ----------
    expressions : sequence of Affine, shapes (steps, dim_i)

    Returns
    -------
    Affine, shape (steps, sum_i dim_i)
    """
    if not expressions:
        raise ModelError("hstack needs at least one expression")
    first = expressions[0]
    steps = first.steps
    for expr in expressions:
        if not isinstance(expr, Affine) or expr.owner is not first.owner:
            raise ModelError("hstack takes expressions of one problem")
        if expr.steps != steps:
            raise ModelError(
                f"hstack: '{expr.label}' has {expr.steps} steps, '{first.label}' has {steps}"
            )
    n_x, n_theta = first.owner.n_variables, first.owner.n_parameters
    dim = sum(expr.dim for expr in expressions)
    order = np.concatenate(
        [
            (np.arange(steps)[:, None] * dim + start + np.arange(expr.dim)[None, :]).ravel()
            for expr, start in zip(
                expressions, np.cumsum([0] + [e.dim for e in expressions[:-1]]), strict=True
            )
        ]
    )
    inverse = np.argsort(order)
    X = sp.vstack([pad_columns(expr.X, n_x) for expr in expressions], format="csr")[inverse]
    Theta = sp.vstack([pad_columns(expr.Theta, n_theta) for expr in expressions], format="csr")[
        inverse
    ]
    c = np.concatenate([expr.c for expr in expressions])[inverse]
    label = "[" + ", ".join(expr.label for expr in expressions) + "]"
    return Affine(first.owner, steps, dim, X, Theta, c, label)
