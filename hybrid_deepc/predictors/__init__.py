"""Data-driven predictors: transition matrix, least squares, memoryless laws, online refits.

The data transition matrix (slacked PEM-MPC), the least-squares (SPC)
predictor, a memoryless per-step law, and guarded online refits.
"""

from hybrid_deepc.predictors.affine import AffinePredictor
from hybrid_deepc.predictors.law import StaticLaw
from hybrid_deepc.predictors.layout import PredictorLayout
from hybrid_deepc.predictors.linear import (
    DataTransitionMatrix,
    LeastSquaresPredictor,
    LinearPredictor,
)

__all__ = [
    "AffinePredictor",
    "DataTransitionMatrix",
    "LeastSquaresPredictor",
    "LinearPredictor",
    "PredictorLayout",
    "StaticLaw",
]
