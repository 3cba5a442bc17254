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
"""

from __future__ import annotations

import importlib
from typing import Any

from hybrid_deepc.backends.base import BackendError, QPBackend, QPSolution, SolveStatus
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
