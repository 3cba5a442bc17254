"""The one place PogoX loads matplotlib: a headless pyplot for the ``plots`` modules.

matplotlib is loaded on the first plot, not on import, so that planning,
control and estimation load without it.
"""

from __future__ import annotations

from types import ModuleType


def pyplot() -> ModuleType:
    """``matplotlib.pyplot`` on the non-interactive Agg backend (files only, no display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
