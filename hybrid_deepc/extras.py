"""Guarded imports of the optional packages behind the extras of ``hybrid-deepc``.

The core (``pip install hybrid-deepc``) is numpy, scipy and the QP solvers
osqp, clarabel, piqp, daqp and qpsolvers. Everything else comes with an extra
(``pip install 'hybrid-deepc[mujoco]'``, listed in ``pyproject.toml``), and
every module that imports such a package does so inside
:func:`requires_extra`, so that a missing one raises
:class:`~hybrid_deepc.errors.MissingExtraError` naming the extra::

    with requires_extra("mujoco", "MujocoPlant"):
        import mujoco
"""

from __future__ import annotations

import importlib.util
from collections.abc import Iterator
from contextlib import contextmanager

from hybrid_deepc.errors import MissingExtraError

_POGOX = frozenset(
    {"mujoco", "casadi", "bayes_opt", "matplotlib", "tqdm", "pymavlink", "threadpoolctl"}
)

#: The top-level modules each extra installs (the extras of ``pyproject.toml``).
EXTRA_MODULES: dict[str, frozenset[str]] = {
    "cvxpy": frozenset({"cvxpy"}),
    "mujoco": frozenset({"mujoco"}),
    "px4": frozenset({"pymavlink"}),
    "px4-serial": frozenset({"pymavlink", "serial"}),
    "plot": frozenset({"matplotlib"}),
    "pogox": _POGOX,
    "bench": _POGOX | {"cvxpy"},
    "sweep": frozenset({"ray", "pyarrow", "tqdm", "threadpoolctl"}),
}


@contextmanager
def requires_extra(extra: str, feature: str | None = None) -> Iterator[None]:
    """Turn a failed import of one of ``extra``'s modules into :class:`MissingExtraError`.

    Parameters
    ----------
    extra : str
        A key of :data:`EXTRA_MODULES`: the extra that installs what the block
        imports.
    feature : str, optional
        What needs it, for the message (e.g. ``"the CVXPY backend"``).

    Raises
    ------
    MissingExtraError
        When a module of ``extra`` is missing, imported in the block directly
        or through the modules it imports (a :class:`MissingExtraError` of a
        narrower extra included: ``pogox`` installs what ``mujoco`` does).
    ModuleNotFoundError
        Unchanged when the missing module is not one ``extra`` installs (a
        :class:`MissingExtraError` for another extra keeps its advice).
    KeyError
        For an unknown ``extra``.
    """
    modules = EXTRA_MODULES[extra]
    try:
        yield
    except ModuleNotFoundError as error:
        module = (error.name or "").partition(".")[0]
        if module not in modules:
            raise
        raise MissingExtraError(extra, module, feature) from error


def missing_module(extra: str) -> str | None:
    """The first (alphabetically) of ``extra``'s modules that is not installed; None if none.

    Looked up with :func:`importlib.util.find_spec`, which imports nothing.

    Raises
    ------
    KeyError
        For an unknown ``extra``.
    """
    modules = sorted(EXTRA_MODULES[extra])
    return next((module for module in modules if importlib.util.find_spec(module) is None), None)
