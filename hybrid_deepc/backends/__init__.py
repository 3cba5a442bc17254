"""QP solver backends: one module per solver, one interface (:class:`QPBackend`).

:func:`make_backend` builds a backend by name; :func:`available_backends` lists
the names. Solver modules are imported on first use (CVXPY alone takes about a
second to import).

Names
-----
``"osqp"``, ``"clarabel"``, ``"piqp"``, ``"daqp"``
    Native interfaces (:mod:`.osqp_`, :mod:`.clarabel_`, :mod:`.piqp_`, :mod:`.daqp_`).
``"cvxpy"``, ``"cvxpy:<SOLVER>"``
    The CVXPY reference (:mod:`.cvxpy_`), Clarabel by default.
``"qpsolvers:<solver>"``, or a plain qpsolvers solver name not taken above
    Any solver installed for qpsolvers (:mod:`.qpsolvers_`), e.g. ``"highs"``.

What a status certifies
-----------------------
Every backend checks its input (:mod:`.base`: real, finite, shaped, ``l <= u``,
``P`` symmetric positive semi-definite, tested once at setup) and never raises
on a failed solve. What ``solved`` and the failure statuses mean differs:

``osqp``
    ``solved``: OSQP's residual test at ``eps_abs``/``eps_rel`` (default here
    1e-5 with polishing, CVXPY's; OSQP's own 1e-3 is loose: objective errors
    of several per cent on PogoX-sized problems); at the defaults every point
    it calls solved is residual-checked as for the generic wrappers below,
    with OSQP's own multipliers (:mod:`.osqp_`). ``primal_infeasible``:
    OSQP's certificate. ADMM converges slowly on badly scaled problems: an
    infeasible problem may end at ``max_iterations`` (default 4000) before a
    certificate, and at tight ``eps`` a feasible one may end at
    ``max_iterations`` or ``solved_inaccurate``. ``dual_infeasible`` only when
    OSQP's certificate passes the backend's own test at 1e-9 (its own test
    fires on bounded problems with a singular cost); otherwise
    ``numerical_error``.
``clarabel``
    ``solved``: interior point at ``tol_gap_abs``/``tol_gap_rel`` 1e-10 (set
    here; Clarabel's own 1e-8) and ``tol_feas`` 1e-8; infeasibility certified
    (its "almost" verdicts reported as the plain ones); ``solved_inaccurate``
    when it stops at its reduced tolerances.
    With a singular ``P`` every solved point is residual-checked (as below).
``piqp``
    ``solved``: ``eps_abs`` / ``eps_rel`` and the duality gap at 1e-10 (set
    here; PIQP's own 1e-8 / 1e-9); infeasibility certified.
``daqp``
    ``solved``: the exact optimum of the final working set, feasible to
    ``primal_tol`` (1e-6 absolute); with a singular ``H`` residual-checked
    (as below); infeasibility certified (also when an update's vectors
    already are, then without a solve); unboundedness reported.
``cvxpy``, ``cvxpy:<SOLVER>``, ``qpsolvers:<solver>``
    Not certifying (``QPBackend.certifies`` is False): their solvers stop at
    their own, differently scaled tolerances (SCS at eps 1e-4). Every point
    a solver calls optimal is residual-checked on the QP the backend was given
    (:mod:`.residuals`: per-row primal, stationarity, a distance-free bound on
    the objective error at 1e-6, the null-space residual of ``P`` at 1e-9;
    ``residual_tier``); outside the tier the status is ``solved_inaccurate``
    without values. CVXPY's infeasibility verdicts are the solver's, except
    ``unbounded`` from OSQP or SCS (``numerical_error``); qpsolvers reports
    none (``solver_error`` for anything not found).

Settings a caller gives replace these defaults one by one. The tolerances
and the residual checks apply to the QP the backend is given: from
:class:`~hybrid_deepc.control.MPCSolver`, the compiled QP in its scaled
variables and rows (:mod:`hybrid_deepc.compile.scaling`), where every row
and variable is of order one; relative to the largest bound of an unscaled
QP in mixed units (kN next to mm) the residuals would not see the small rows.

In :class:`~hybrid_deepc.control.MPCSolver`'s condensed form the statuses are
the backend's on the condensed QP, whose elimination is kept well conditioned
(:mod:`hybrid_deepc.compile.condensed`), and the rows it cannot enforce are
checked after every solve (``primal_infeasible`` when violated).
"""

from __future__ import annotations

import importlib
from typing import Any

from hybrid_deepc.backends.base import QPBackend
from hybrid_deepc.backends.solution import BackendError, QPSolution, SolveStatus
from hybrid_deepc.errors import MissingExtraError

__all__ = [
    "BackendError",
    "QPBackend",
    "QPSolution",
    "SolveStatus",
    "available_backends",
    "make_backend",
]

_NATIVE = {
    "osqp": ("osqp_", "OsqpBackend"),
    "clarabel": ("clarabel_", "ClarabelBackend"),
    "piqp": ("piqp_", "PiqpBackend"),
    "daqp": ("daqp_", "DaqpBackend"),
}


def _load(module: str, name: str) -> type[QPBackend]:
    return getattr(importlib.import_module(f"hybrid_deepc.backends.{module}"), name)


def available_backends() -> list[str]:
    """Every name :func:`make_backend` accepts with the solvers installed here.

    The CVXPY names only with the ``cvxpy`` extra installed.
    """
    import qpsolvers

    try:
        from hybrid_deepc.backends.cvxpy_ import qp_solvers
    except MissingExtraError:
        cvxpy_names = []
    else:
        cvxpy_names = ["cvxpy", *(f"cvxpy:{solver}" for solver in qp_solvers())]
    qpsolvers_names = sorted(qpsolvers.available_solvers)
    return [
        *_NATIVE,
        *cvxpy_names,
        *(f"qpsolvers:{solver}" for solver in qpsolvers_names),
        *(solver for solver in qpsolvers_names if solver not in _NATIVE),
    ]


def make_backend(name: str, **settings: Any) -> QPBackend:
    """A backend by name, with solver settings passed through.

    Parameters
    ----------
    name : str
        See the module docstring; :func:`available_backends` lists them.
    **settings
        Solver settings as the solver spells them (``eps_abs=1e-6`` for OSQP,
        ``tol_gap_rel=1e-8`` for Clarabel, ...), plus ``max_patterns`` for the
        pattern-cached backends (Clarabel, PIQP, CVXPY, qpsolvers).

    Raises
    ------
    BackendError
        For an unknown name (the message lists the available ones).
    MissingExtraError
        For ``"cvxpy"`` names without the ``cvxpy`` extra.
    """
    if name in _NATIVE:
        return _load(*_NATIVE[name])(**settings)
    family, _, solver = name.partition(":")
    if family == "cvxpy":
        from hybrid_deepc.backends.cvxpy_ import CvxpyBackend

        return CvxpyBackend(solver or "CLARABEL", **settings)
    import qpsolvers

    from hybrid_deepc.backends.qpsolvers_ import QpsolversBackend

    if family == "qpsolvers" and solver:
        return QpsolversBackend(solver, **settings)
    if name in qpsolvers.available_solvers:
        return QpsolversBackend(name, **settings)
    raise BackendError(f"unknown backend '{name}'; available: {', '.join(available_backends())}")
