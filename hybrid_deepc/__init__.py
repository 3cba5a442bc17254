"""hybrid-deepc: hybrid data-driven predictive control.

Layers (data flows down): ``data`` -> ``predictors`` -> ``model`` -> ``compile``
-> ``backends`` -> ``control``; ``plants`` adapt simulators and hardware.

Every error the library raises is a :class:`HybridDeepcError`; each type is
importable from here (the PX4 adapter's own errors, in
:mod:`hybrid_deepc.plants.px4`, are :class:`PlantError` subclasses).
"""

from hybrid_deepc.backends import BackendError
from hybrid_deepc.compile import CompiledQP, ParameterError, compile_problem
from hybrid_deepc.control import MPCSolution, MPCSolver
from hybrid_deepc.data import (
    ExcitationReport,
    Trajectory,
    hankel,
    hankel_mosaic,
    persistency_of_excitation,
)
from hybrid_deepc.errors import (
    CacheError,
    DataError,
    HybridDeepcError,
    MissingExtraError,
    NotPersistentlyExcitingError,
    PredictorError,
    SweepError,
)
from hybrid_deepc.model import HybridMPC, ModelError, hstack
from hybrid_deepc.plants import LinkLost, PlantError, SimulationDiverged
from hybrid_deepc.predictors import DataTransitionMatrix, LeastSquaresPredictor

__version__ = "0.1.0"  # the package version (pyproject.toml reads it from here)

__all__ = [
    "BackendError",
    "CacheError",
    "CompiledQP",
    "DataError",
    "DataTransitionMatrix",
    "ExcitationReport",
    "HybridDeepcError",
    "HybridMPC",
    "LeastSquaresPredictor",
    "LinkLost",
    "MPCSolution",
    "MPCSolver",
    "MissingExtraError",
    "ModelError",
    "NotPersistentlyExcitingError",
    "ParameterError",
    "PlantError",
    "PredictorError",
    "SimulationDiverged",
    "SweepError",
    "Trajectory",
    "__version__",
    "compile_problem",
    "hankel",
    "hankel_mosaic",
    "hstack",
    "persistency_of_excitation",
]
