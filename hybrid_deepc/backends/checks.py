"""Validation of what a backend is given: matrices, vectors, warm starts, convexity.

Input that would make a solver misbehave (NaN, inf where it is not allowed,
wrong shapes, anything but real numbers, a ``P`` that is not positive
semi-definite) raises :class:`~hybrid_deepc.backends.solution.BackendError`
naming the matrix or vector and the row, column or index, before it reaches
a solver.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.csgraph

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.backends.solution import BackendError
from hybrid_deepc.validation import real_array

#: ``P`` passes the convexity test when ``P + CONVEXITY_RTOL * max|P_ij| * I`` has a
#: Cholesky factor: eigenvalues down to that (roundoff) below zero are accepted.
CONVEXITY_RTOL = 1e-9


def check_matrix(
    name: str,
    matrix: sp.spmatrix | sp.sparray | FloatArray,
    shape: tuple[int | None, int | None],
) -> sp.csc_matrix:
    """Validate a matrix (shape, finiteness) and return it as CSC with sorted indices.

    Parameters
    ----------
    name : str
        Name used in error messages (``"P"``, ``"A"``).
    matrix : scipy.sparse matrix or numpy.ndarray
        Dense or sparse input of any format, real entries.
    shape : tuple of int or None
        Required shape; ``None`` accepts any number of rows or columns.

    Raises
    ------
    BackendError
        On input that is not a real 2-D matrix, a wrong shape or a NaN/inf
        entry (the message names row and column).
    """
    if sp.issparse(matrix):
        if matrix.dtype.kind not in "fiub":
            raise BackendError(f"matrix '{name}' must be real, got {matrix.dtype} entries")
    else:
        matrix = real_array(matrix, f"matrix '{name}'", BackendError)
        if matrix.ndim != 2:
            raise BackendError(f"matrix '{name}' must be 2-D, got shape {matrix.shape}")
    csc = sp.csc_matrix(matrix, dtype=float)
    expected = tuple(
        got if size is None else size for size, got in zip(shape, csc.shape, strict=True)
    )
    if csc.shape != expected:
        raise BackendError(f"matrix '{name}' must be shaped {expected}, got {csc.shape}")
    bad = np.flatnonzero(~np.isfinite(csc.data))
    if bad.size:
        coo = csc.tocoo()
        index = int(np.flatnonzero(~np.isfinite(coo.data))[0])
        raise BackendError(
            f"matrix '{name}' has a non-finite entry {coo.data[index]} "
            f"at row {int(coo.row[index])}, column {int(coo.col[index])}"
        )
    csc.sort_indices()
    return csc


def check_vectors(
    q: FloatArray, l: FloatArray, u: FloatArray, n: int, m: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Validate ``q`` (finite, length n) and ``l, u`` (length m, no NaN, l <= u, no +inf lower).

    The common case costs two reductions (``q @ q`` is finite, ``min(u - l) >= 0``
    which is NaN or negative on any bad bound); the exact checks and the error
    message only run when one of them fails. (A row with ``l = u = +inf`` or
    ``-inf`` makes numpy warn about ``inf - inf`` before the error is raised.)

    Raises
    ------
    BackendError
        Naming the vector and the first offending index.
    """
    q = real_array(q, "vector 'q'", BackendError)
    l = real_array(l, "vector 'l'", BackendError)
    u = real_array(u, "vector 'u'", BackendError)
    if (
        q.shape != (n,)
        or l.shape != (m,)
        or u.shape != (m,)
        or not np.isfinite(q @ q)
        or (m and not (u - l).min() >= 0)
    ):
        _check_vectors_exactly(q, l, u, n, m)
    return q, l, u


def _check_vectors_exactly(q: FloatArray, l: FloatArray, u: FloatArray, n: int, m: int) -> None:
    """The checks of :func:`check_vectors` one by one; raise on the first that fails."""
    for name, vector, size in (("q", q, n), ("l", l, m), ("u", u, m)):
        if vector.shape != (size,):
            raise BackendError(f"vector '{name}' must be shaped ({size},), got {vector.shape}")
    if not np.isfinite(q).all():
        raise BackendError(
            f"vector 'q' has a non-finite entry at index {int(np.flatnonzero(~np.isfinite(q))[0])}"
        )
    for name, vector in (("l", l), ("u", u)):
        if np.isnan(vector).any():
            raise BackendError(
                f"vector '{name}' has NaN at index {int(np.flatnonzero(np.isnan(vector))[0])}"
            )
    for name, vector, value in (("l", l, np.inf), ("u", u, -np.inf)):
        if (vector == value).any():
            index = int(np.flatnonzero(vector == value)[0])
            raise BackendError(f"vector '{name}' is {value} at index {index}")
    bad = np.flatnonzero(l > u)
    if bad.size:
        row = int(bad[0])
        raise BackendError(f"lower bound above upper bound at row {row}: {l[row]} > {u[row]}")


def check_warm_start(
    x0: FloatArray | None, y0: FloatArray | None, n: int, m: int
) -> tuple[FloatArray | None, FloatArray | None]:
    """Validate optional warm-start vectors (finite, shapes (n,) and (m,)).

    Raises
    ------
    BackendError
        Naming ``x0`` or ``y0``.
    """
    checked = []
    for name, vector, size in (("x0", x0, n), ("y0", y0, m)):
        if vector is not None:
            vector = real_array(vector, f"warm start '{name}'", BackendError)
            if vector.shape != (size,) or not np.isfinite(vector).all():
                raise BackendError(f"warm start '{name}' must be finite and shaped ({size},)")
        checked.append(vector)
    return checked[0], checked[1]


def check_symmetric_convex(P: sp.csc_matrix) -> None:
    """Raise unless the square ``P`` is symmetric (both triangles given) and convex.

    Symmetric to 1e-10 relative to its largest entry (and 1), then
    :func:`check_convex`.

    Raises
    ------
    BackendError
        Naming what is wrong.
    """
    asymmetry = abs(P - P.T)
    if asymmetry.nnz and asymmetry.max() > 1e-10 * max(1.0, abs(P).max()):
        raise BackendError("matrix 'P' must be symmetric (give both triangles)")
    check_convex(P)


def dense_convex(P: FloatArray) -> bool:
    """Whether the dense finite square ``P`` passes :func:`check_symmetric_convex`'s tests.

    The same tolerances (symmetry to 1e-10 of the largest entry and 1;
    a Cholesky factor of ``P + CONVEXITY_RTOL * max|P_ij| * I``), on the
    matrix as one block: the check of a small dense matrix without the
    sparse conversions. False means "take :func:`check_symmetric_convex`",
    which says what is wrong.
    """
    largest = float(np.abs(P).max(initial=0.0))
    if largest == 0.0:
        return True
    if np.abs(P - P.T).max() > 1e-10 * max(1.0, largest):
        return False
    shifted = P + CONVEXITY_RTOL * largest * np.eye(P.shape[0])
    _, info = scipy.linalg.lapack.dpotrf(shifted, lower=False, clean=False, overwrite_a=True)
    return info == 0


def check_convex(P: sp.csc_matrix) -> None:
    """Raise unless the symmetric ``P`` is positive semi-definite (the QP is convex).

    One Cholesky factorisation of ``P + delta I`` (``delta`` =
    :data:`CONVEXITY_RTOL` times the largest entry) per connected block of
    ``P``'s sparsity pattern: MPC costs are block diagonal, so the blocks are
    small; a dense ``P`` is one block.

    Raises
    ------
    BackendError
        Naming the smallest eigenvalue and the variables of the block it is in.
    """
    if P.nnz == 0:
        return
    shift = CONVEXITY_RTOL * float(abs(P).max())
    count, labels = scipy.sparse.csgraph.connected_components(P, directed=False)
    sizes = np.bincount(labels, minlength=count)
    diagonal = P.diagonal()
    single = sizes[labels] == 1
    if (diagonal[single] < -shift).any():
        index = int(np.flatnonzero(single & (diagonal < -shift))[0])
        _raise_not_convex(float(diagonal[index]), [index])
    for label in np.flatnonzero(sizes > 1):
        indices = np.flatnonzero(labels == label)
        block = P[indices][:, indices].toarray()
        block[np.diag_indices_from(block)] += shift
        _, info = scipy.linalg.lapack.dpotrf(block, lower=False, clean=False, overwrite_a=True)
        if info != 0:
            exact = P[indices][:, indices].toarray()
            _raise_not_convex(float(scipy.linalg.eigvalsh(exact)[0]), indices.tolist())


def _raise_not_convex(eigenvalue: float, indices: list[int]) -> None:
    shown = ", ".join(str(index) for index in indices[:8]) + (", ..." if len(indices) > 8 else "")
    raise BackendError(
        f"matrix 'P' is not positive semi-definite (the QP is not convex): eigenvalue "
        f"{eigenvalue:.3g} in the block of variables [{shown}]"
    )
