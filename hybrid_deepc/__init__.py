"""hybrid-deepc: hybrid data-driven predictive control.

Layers (data flows down): ``data`` -> ``predictors`` -> ``model`` -> ``compile``
-> ``backends`` -> ``control``; ``plants`` adapt simulators and hardware.
"""

from hybrid_deepc.control import MPCSolution, MPCSolver
from hybrid_deepc.data import (
    ExcitationReport,
    Trajectory,
    hankel,
    hankel_mosaic,
    persistency_of_excitation,
)
from hybrid_deepc.errors import (
    DataError,
    HybridDeepcError,
    NotPersistentlyExcitingError,
    PredictorError,
)
from hybrid_deepc.model import HybridMPC, ModelError, hstack
from hybrid_deepc.predictors import DataTransitionMatrix, LeastSquaresPredictor

__version__ = "0.1.0"

__all__ = [
    "DataError",
    "DataTransitionMatrix",
    "ExcitationReport",
    "HybridDeepcError",
    "HybridMPC",
    "LeastSquaresPredictor",
    "MPCSolution",
    "MPCSolver",
    "ModelError",
    "NotPersistentlyExcitingError",
    "PredictorError",
    "Trajectory",
    "__version__",
    "hankel",
    "hankel_mosaic",
    "hstack",
    "persistency_of_excitation",
]
