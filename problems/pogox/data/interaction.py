"""Signals of the data-augmented interaction dynamics (thesis section 3.1, Figure 3.2).

The predictor's inputs are the body height relative to touchdown and its
velocity, ``u = (z - z_nominal, zdot)``, and its output is the vertical
force the leg exerts on the body, ``y = F``. The flight phase enters the data
as zeros (DESIGN.md, "mode-conditional constraints"): whenever the foot
contact switch is open, ``u = (0, 0)`` and ``y = 0``. A history window that
ends at touchdown is therefore all zeros, the "zero history" the thesis uses
for flight-start windows, and the flight samples carry ``F = 0`` exactly
(the small inertial load of the foot in flight is not an interaction force).
"""

from __future__ import annotations

import numpy as np

from hybrid_deepc.data import Trajectory
from problems.pogox.data.dataset import PogoXDataset


def interaction_signals(
    samples: dict[str, np.ndarray], z_nominal: float
) -> tuple[np.ndarray, np.ndarray]:
    """Contact-gated inputs and output of the data-augmented dynamics.

    Parameters
    ----------
    samples : dict of str to numpy.ndarray
        A table with fields ``z`` (m), ``zdot`` (m/s), ``force`` (N) and
        ``contact`` (0/1), each shaped (T,).
    z_nominal : float
        Body height at touchdown on the undeformed terrain (m).

    Returns
    -------
    u : numpy.ndarray, shape (T, 2)
        ``(z - z_nominal, zdot)`` in contact, zeros in flight (m, m/s).
    y : numpy.ndarray, shape (T, 1)
        ``F`` in contact, zero in flight (N).
    """
    gate = samples["contact"].astype(float)[:, None]
    u = gate * np.column_stack([samples["z"] - z_nominal, samples["zdot"]])
    y = gate * samples["force"][:, None]
    return u, y


def interaction_trajectories(
    dataset: PogoXDataset, cycles: set[int] | None = None
) -> list[Trajectory]:
    """One :class:`~hybrid_deepc.data.Trajectory` per contiguous stretch of the selected cycles.

    Parameters
    ----------
    dataset : PogoXDataset
    cycles : set of int, optional
        Cycle indices (default: all).

    Returns
    -------
    list of Trajectory
        ``u`` shaped (T, 2), ``y`` shaped (T, 1), ``dt`` the dataset's period.
    """
    trajectories = []
    for segment in dataset.segments(cycles):
        u, y = interaction_signals(segment, dataset.z_nominal)
        trajectories.append(Trajectory(u, y, dataset.dt))
    return trajectories


def cycles_at_levels(dataset: PogoXDataset, low: float, high: float) -> set[int]:
    """Indices of the cycles whose desired-height level lies in ``[low, high]`` (m, 1 mm slack)."""
    return {
        cycle for cycle, level in dataset.cycle_levels.items() if low - 1e-3 <= level <= high + 1e-3
    }
