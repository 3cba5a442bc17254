"""State estimation: moving horizon estimation with the declarative layer."""

from hybrid_deepc.estimation.mhe import EstimateResult, LinearModel, MovingHorizonEstimator

__all__ = ["EstimateResult", "LinearModel", "MovingHorizonEstimator"]
