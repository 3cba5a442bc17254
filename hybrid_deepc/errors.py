"""Typed errors of hybrid_deepc.

Every layer raises its own subclass of :class:`HybridDeepcError`, with a message
that names the offending signal, shape, index or rank.
"""

from __future__ import annotations


class HybridDeepcError(Exception):
    """Base class of every error raised by hybrid_deepc."""


class DataError(HybridDeepcError, ValueError):
    """Input/output data is malformed: wrong shape, non-finite values, too short."""


class NotPersistentlyExcitingError(DataError):
    """The input data is not persistently exciting of the order a predictor needs.

    Attributes
    ----------
    rank : int
        Numerical rank of the input Hankel matrix that was found.
    required : int
        Rank needed (``m * order``).
    additional_samples : int
        Lower bound on how many more samples are needed (0 when the data is
        long enough but not exciting, e.g. a constant input).
    """

    def __init__(self, message: str, rank: int, required: int, additional_samples: int) -> None:
        super().__init__(message)
        self.rank = rank
        self.required = required
        self.additional_samples = additional_samples


class PredictorError(HybridDeepcError, ValueError):
    """A predictor was used with arguments that do not match its fit."""


class CacheError(HybridDeepcError, OSError):
    """A cached or stored file is missing, unreadable, of another schema or fails its checksum.

    Attributes
    ----------
    path : pathlib.Path
        The file at fault.
    """

    def __init__(self, message: str, path: object) -> None:
        super().__init__(message)
        self.path = path


class MissingExtraError(HybridDeepcError, ModuleNotFoundError):
    """An optional package is not installed; the message names the extra that installs it.

    Raised by :func:`hybrid_deepc.extras.requires_extra`. Being a
    :class:`ModuleNotFoundError`, it is caught where a missing module is.

    Attributes
    ----------
    extra : str
        The extra to install, as in ``pip install 'hybrid-deepc[extra]'``.
    name : str
        The top-level module that could not be imported.
    """

    def __init__(self, extra: str, module: str, feature: str | None = None) -> None:
        what = (
            f"{feature} needs the optional package '{module}'"
            if feature
            else f"the optional package '{module}' is not installed"
        )
        super().__init__(f"{what}: pip install 'hybrid-deepc[{extra}]'", name=module)
        self.extra = extra


class SweepError(HybridDeepcError, ValueError):
    """A sweep is ill-defined: an unknown command, a malformed axis, spec file or results folder."""
