"""hybrid-deepc: hybrid data-driven predictive control.

Layers (data flows down): ``data`` -> ``predictors`` -> ``model`` -> ``compile``
-> ``backends`` -> ``control``; ``plants`` adapt simulators and hardware.
"""

from hybrid_deepc.compile import CompiledQP, compile_problem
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

__version__ = "0.1.0"  # the package version (pyproject.toml reads it from here)

__all__ = [
    "CompiledQP",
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
    "compile_problem",
    "hankel",
    "hankel_mosaic",
    "hstack",
    "persistency_of_excitation",
]
