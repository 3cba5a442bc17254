"""Receding-horizon helpers: solving compiled problems with a backend, the fallback on failure."""

from hybrid_deepc.control.fallback import ShiftedPlanFallback
from hybrid_deepc.control.solver import CacheThrashWarning, MPCSolution, MPCSolver

__all__ = ["CacheThrashWarning", "MPCSolution", "MPCSolver", "ShiftedPlanFallback"]
