"""QP solver backends: one module per solver, one interface (:class:`QPBackend`)."""

from hybrid_deepc.backends.base import BackendError, QPBackend, QPSolution, SolveStatus

__all__ = ["BackendError", "QPBackend", "QPSolution", "SolveStatus"]
