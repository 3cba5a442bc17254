"""The one place sweeps load matplotlib: the report's box plots and heatmaps (PNG files).

matplotlib comes with the ``plot`` extra and is loaded on the first plot, on
the non-interactive Agg backend.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

import numpy as np

from hybrid_deepc.extras import requires_extra
from hybrid_deepc.sweep.report import groups
from hybrid_deepc.sweep.store import Row


def pyplot() -> ModuleType:
    """``matplotlib.pyplot`` on the Agg backend (files only, no display)."""
    with requires_extra("plot", "hybrid-deepc sweep report's plots"):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    return plt


def box_plot(rows: Sequence[Row], by: str, metric: str, path: Path) -> Path:
    """One box of ``metric`` per value of axis ``by``, with every value drawn over it."""
    plt = pyplot()
    found = groups(rows, by, metric)
    figure, axis = plt.subplots(figsize=(1.2 * len(found) + 2.5, 3.5))
    axis.boxplot([list(group.values) for group in found])
    for index, group in enumerate(found, start=1):
        axis.plot(np.full(len(group.values), index), group.values, ".", color="k", alpha=0.5)
    axis.set_xticks(range(1, len(found) + 1), [str(group.value) for group in found])
    axis.set_xlabel(by)
    axis.set_ylabel(metric)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def heatmap(rows: Sequence[Row], by: str, against: str, metric: str, path: Path) -> Path:
    """The median of ``metric`` for every (``by``, ``against``) pair, annotated."""
    plt = pyplot()
    by_values = [group.value for group in groups(rows, by, metric)]
    against_values = [group.value for group in groups(rows, against, metric)]
    grid = np.full((len(by_values), len(against_values)), np.nan)
    for i, value in enumerate(by_values):
        for group in groups([row for row in rows if row.get(by) == value], against, metric):
            grid[i, against_values.index(group.value)] = group.median
    figure, axis = plt.subplots(
        figsize=(1.1 * len(against_values) + 2.5, 0.6 * len(by_values) + 1.8)
    )
    image = axis.imshow(grid, cmap="viridis", aspect="auto")
    for (i, j), value in np.ndenumerate(grid):
        axis.text(j, i, f"{value:.3g}", ha="center", va="center", fontsize=8, color="w")
    axis.set_xticks(range(len(against_values)), [str(v) for v in against_values])
    axis.set_yticks(range(len(by_values)), [str(v) for v in by_values])
    axis.set_xlabel(against)
    axis.set_ylabel(by)
    axis.set_title(f"median {metric}", fontsize=9)
    figure.colorbar(image, ax=axis)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
