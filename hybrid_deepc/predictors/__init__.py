"""Data-driven predictors: data transition matrix (slacked PEM-MPC) and least squares (SPC)."""

from hybrid_deepc.predictors.layout import PredictorLayout
from hybrid_deepc.predictors.linear import (
    DataTransitionMatrix,
    LeastSquaresPredictor,
    LinearPredictor,
)

__all__ = ["DataTransitionMatrix", "LeastSquaresPredictor", "LinearPredictor", "PredictorLayout"]
