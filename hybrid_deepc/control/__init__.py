"""Receding-horizon helpers: solving compiled problems with a backend."""

from hybrid_deepc.control.solver import MPCSolution, MPCSolver

__all__ = ["MPCSolution", "MPCSolver"]
