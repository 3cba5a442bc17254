"""Infeasibility certificates of ``min 1/2 x'Px + q'x  s.t.  l <= Ax <= u``, checked on its data.

A backend says ``primal_infeasible`` or ``dual_infeasible`` only with a
certificate that passes these checks, evaluated on the data the backend was
given (not on the solver's internally scaled copy, where its own tests ran):
:meth:`QPBackend._result <hybrid_deepc.backends.QPBackend>` reports
``numerical_error`` (``info["reported"]`` the solver's verdict,
``info["certificate"]`` the measures below) when the solver gives no
certificate or one that fails. Solvers' own tests accept certificates to a
tolerance on their scaled data that feasible problems with large solutions
pass (seen: OSQP and PIQP ``primal_infeasible`` on feasible DeePC problems
whose optimum is 1.8e7, PIQP ``dual_infeasible`` on a bounded one).

Primal infeasibility (Farkas): ``y`` in OSQP's sign convention (positive
entries price upper bounds, negative ones lower bounds) with ``A'y = 0`` and
support ``s(y) = u'y+ - l'y- < 0``. Entries that price a bound the row does
not have (which would make ``s`` infinite) are set to zero first; ``A'y`` is
evaluated after that. For every ``x`` with ``l <= Ax <= u``,
``s(y) >= y'Ax = (A'y)'x >= -||A'y||_1 ||x||_inf``, so an inexact ``y``
still proves that no feasible point has ``||x||_inf`` below the *radius*
``-s(y) / ||A'y||_1``: the certificate is accepted when that radius is at
least :data:`INFEASIBILITY_RADIUS` times ``max(1, largest finite |l_i|,
|u_i|)`` (no problem of this library has solutions that large; a feasible
problem passes only if all its feasible points lie beyond it).

Dual infeasibility (unboundedness): a direction ``d`` with ``Pd = 0``,
``Ad`` in the recession cone of the bounds and ``q'd < 0``, each to
:data:`UNBOUNDEDNESS_RTOL` (:func:`certifies_unboundedness`), and whose
inexact ``Pd`` still lets the objective fall far: along ``x + t d`` it falls
at least until ``t = -q'd / d'Pd``, its *reach*, which must be at least
:data:`INFEASIBILITY_RADIUS` times ``max(1, largest finite |l_i|, |u_i|)``
(an optimum, if any, lies beyond that). Without the reach a direction along
an eigenvalue of ``P`` of 2.4e-15 (its largest 14) with ``q'd`` of -1e-7
passed for a problem whose optimum is 42.14 (OSQP's verdict on a
condensed DeePC draw); its reach is 4e7.

Interior-point certificates are only as exact as the solver's tolerances
(PIQP's ``A'y`` of 5e-7 on a two-variable example), so a certificate that
fails as given is *refined* once and checked again: projected (least
squares) onto the null space of the rows it must annihilate, ``A_S'`` for
the rows ``S`` it prices, ``[P; A_T]`` for ``d`` with ``T`` the rows whose
``a_i d`` must vanish (two-sided rows, and one-sided ones that ``d``
violates or leaves within rounding of zero). The check after refinement is
the same, so a refined certificate proves what it says; a feasible problem
has no direction to refine towards.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from hybrid_deepc.arrays import FloatArray

#: A Farkas certificate is accepted when it proves that every feasible point
#: has ``||x||_inf`` at least this times ``max(1, largest finite |bound|)``.
INFEASIBILITY_RADIUS = 1e9

#: A dual infeasibility certificate ``d`` (``||d||_inf = 1``) is accepted when
#: ``||Pd||_inf`` and the recession-cone violation of ``Ad`` are at most this
#: times the largest entry of ``P``, resp. of the row of ``A`` (and at least 1),
#: and ``q'd`` is negative by more than that times ``max(1, ||q||_inf)``.
UNBOUNDEDNESS_RTOL = 1e-9

#: Refinement drops the entries of a normalised certificate below each of these
#: in turn (solvers leave entries at their tolerance on rows it does not need).
REFINEMENT_CUTOFFS = (1e-9, 1e-6, 1e-3)
#: A refined certificate whose largest entry is below this (the given one's is 1)
#: was annihilated by the projection: there was no certificate near the given one.
VANISHED = 1e-6


def _radius(l: FloatArray, u: FloatArray) -> float:
    """:data:`INFEASIBILITY_RADIUS` times ``max(1, largest finite |l_i|, |u_i|)``."""
    bounds = np.concatenate((l[np.isfinite(l)], u[np.isfinite(u)]))
    return INFEASIBILITY_RADIUS * max(1.0, float(np.abs(bounds).max(initial=1.0)))


def _null_projection(matrix: sp.csc_matrix, vector: FloatArray) -> FloatArray:
    """``vector`` minus its least-squares component in the row space of ``matrix``."""
    if matrix.shape[0] == 0:
        return vector
    dense = matrix.toarray()
    coefficients = scipy.linalg.lstsq(dense.T, vector, lapack_driver="gelsd")[0]
    return vector - dense.T @ coefficients


def certifies_infeasibility(
    y: FloatArray | None, A: sp.csc_matrix, l: FloatArray, u: FloatArray
) -> tuple[bool, dict[str, float]]:
    """Whether ``y`` proves ``l <= Ax <= u`` infeasible (see the module docstring).

    Parameters
    ----------
    y : numpy.ndarray, shape (m,), or None
        The solver's certificate in OSQP's sign convention; ``None`` (none
        given) is no proof.
    A : scipy.sparse.csc_matrix, shape (m, n)
    l, u : numpy.ndarray, shape (m,)
        ``-inf``/``+inf`` where absent.

    Returns
    -------
    proved : bool
    measures : dict
        Of the best certificate checked (``||y||_inf = 1``): ``support``
        (``s(y)``), ``residual`` (``||A'y||_1``), ``radius`` (``-s /
        residual``, 0 when ``s >= 0``), ``required`` (the radius accepted) and
        ``refined`` (the cutoff of the refinement, 0 for ``y`` as given).
    """
    required = _radius(l, u)
    found = {"support": np.nan, "residual": np.nan, "radius": np.nan, "required": required}
    if y is None or y.shape != l.shape or not np.isfinite(y).all():
        return False, found
    given = y
    for cutoff in (0.0, *REFINEMENT_CUTOFFS):
        y = given
        if cutoff:
            rows = np.flatnonzero(np.abs(given) > cutoff * np.abs(given).max())
            y = np.zeros_like(given)
            y[rows] = _null_projection(A[rows].T, given[rows])
        # entries pricing a bound the row does not have would make s infinite
        y = np.where(((y > 0) & (u < np.inf)) | ((y < 0) & (l > -np.inf)), y, 0.0)
        size = float(np.abs(y).max(initial=0.0))
        if size <= (VANISHED if cutoff else 0.0):  # nothing left of the given certificate
            continue
        y = y / size
        upper, lower = np.maximum(y, 0.0), np.maximum(-y, 0.0)
        support = float(u[upper > 0] @ upper[upper > 0] - l[lower > 0] @ lower[lower > 0])
        residual = float(np.abs(A.T @ y).sum())
        radius = 0.0 if support >= 0.0 else -support / residual if residual > 0.0 else np.inf
        if not radius <= found["radius"]:  # the best attempt is reported (NaN: none yet)
            found.update(support=support, residual=residual, radius=float(radius), refined=cutoff)
        if radius >= required:
            return True, found
        if cutoff == 0.0:
            given = y
    return False, found


def certifies_unboundedness(
    d: FloatArray | None,
    P: sp.csc_matrix,
    q: FloatArray,
    A: sp.csc_matrix,
    l: FloatArray,
    u: FloatArray,
) -> tuple[bool, dict[str, float]]:
    """Whether ``d`` proves ``min 1/2 x'Px + q'x, l <= Ax <= u`` unbounded.

    See :data:`UNBOUNDEDNESS_RTOL`; ``l``, ``u`` are ``-inf``/``+inf`` where
    absent; ``d`` ``None`` (none given) is no proof. Returns the verdict and
    the measures of the passing direction, else of the given one (normalised to
    ``||d||_inf = 1``): ``curvature`` (``||Pd||_inf``), ``recession`` (largest
    ``(Ad)_i`` past a finite bound, relative to the row's largest entry),
    ``descent`` (``q'd``), ``reach`` (``-q'd / d'Pd``, infinite where
    ``d'Pd <= 0``) and ``refined`` (the cutoff of the refinement, 0 for ``d``
    as given).
    """
    found = {"curvature": np.nan, "recession": np.nan, "descent": 0.0, "reach": np.nan}
    if d is None or d.shape != q.shape or not np.isfinite(d).all():
        return False, found
    row_size = np.maximum(1.0, abs(A).max(axis=1).toarray().ravel()) if A.shape[0] else l
    P_size = max(1.0, float(abs(P).max()))
    descent_needed = -UNBOUNDEDNESS_RTOL * max(1.0, float(np.abs(q).max(initial=0.0)))
    reach_needed = _radius(l, u)
    two_sided = np.isfinite(l) & np.isfinite(u)
    given, outward = d, np.zeros(l.shape)
    for cutoff in (0.0, *REFINEMENT_CUTOFFS):
        d = given
        if cutoff:
            # rows whose a_i d must vanish: two-sided ones, and one-sided ones that
            # the given d leaves within cutoff of their recession cone's boundary
            pinned = two_sided | (outward > -cutoff * row_size)
            d = _null_projection(sp.vstack([P, A[np.flatnonzero(pinned)]]), given)
        size = float(np.abs(d).max(initial=0.0))
        if size <= (VANISHED if cutoff else 0.0):  # nothing left of the given direction
            continue
        d = d / size
        Ad = A @ d
        # how far a_i d points out of row i's recession cone (negative: inside, -inf: no bound)
        out = np.maximum(np.where(u < np.inf, Ad, -np.inf), np.where(l > -np.inf, -Ad, -np.inf))
        if cutoff == 0.0:
            given, outward = d, out
        Pd = P @ d
        descent, along = float(q @ d), float(d @ Pd)
        measures = {
            "curvature": float(np.abs(Pd).max(initial=0.0)) / P_size,
            "recession": float((np.maximum(out, 0.0) / row_size).max(initial=0.0)),
            "descent": descent,
            "reach": -descent / along if along > 0.0 else np.inf,
            "refined": cutoff,
        }
        if cutoff == 0.0:  # the given direction's measures are reported unless one passes
            found = measures
        if (
            measures["curvature"] <= UNBOUNDEDNESS_RTOL
            and measures["recession"] <= UNBOUNDEDNESS_RTOL
            and measures["descent"] < descent_needed
            and measures["reach"] >= reach_needed
        ):
            return True, measures
    return False, found
