"""The declarative layer: signals, parameters, affine expressions, constraints, costs."""

from hybrid_deepc.model.expressions import (
    Affine,
    Constraint,
    ModelError,
    Parameter,
    Signal,
    hstack,
)
from hybrid_deepc.model.problem import (
    ConstraintBlock,
    CostTerm,
    DataBlock,
    DeePCBlock,
    HybridMPC,
)

__all__ = [
    "Affine",
    "Constraint",
    "ConstraintBlock",
    "CostTerm",
    "DataBlock",
    "DeePCBlock",
    "HybridMPC",
    "ModelError",
    "Parameter",
    "Signal",
    "hstack",
]
