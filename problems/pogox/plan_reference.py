"""Hop references for the closed loop: periodic ``z(t)``, ``zdot(t)`` with contact timing.

:class:`SampledHop` holds one hop cycle sampled in time (apex at ``t = 0``,
touchdown, liftoff, back to the apex at ``t = period``) and interpolates it
linearly by the time within the cycle, as the thesis's DAPC does with the
logged DAMP plan. Two sources:

* the DAMP plan (thesis 3.2), the reference of the issue;
* a *recorded* hop: one cycle of the PD-collected dataset whose target apex is
  closest to the requested one (physically consistent with the terrain by
  construction; useful to test controllers without running an optimisation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from problems.pogox.dataset import PogoXDataset
from problems.pogox.params import PogoXError


@dataclass(frozen=True)
class SampledHop:
    """One periodic hop cycle, sampled.

    Attributes
    ----------
    t : numpy.ndarray, shape (K,)
        Cycle times (s), increasing from 0 (the apex).
    z, zdot : numpy.ndarray, shape (K,)
        Height (m) and velocity (m/s).
    period : float
        Cycle period (s); the cycle repeats after it.
    touchdown_time, liftoff_time : float
        Cycle times of the contact events (s).
    source : str
        Where the hop came from.
    """

    t: np.ndarray
    z: np.ndarray
    zdot: np.ndarray
    period: float
    touchdown_time: float
    liftoff_time: float
    source: str

    def __post_init__(self) -> None:
        if not (self.t.ndim == 1 and self.t.shape == self.z.shape == self.zdot.shape):
            raise PogoXError("a sampled hop needs t, z, zdot of the same 1-D shape")
        if not np.all(np.diff(self.t) > 0) or self.t[0] != 0.0 or self.t[-1] > self.period:
            raise PogoXError("a sampled hop needs increasing times from 0 within the period")
        if not 0.0 < self.touchdown_time < self.liftoff_time < self.period:
            raise PogoXError(
                f"hop timing must satisfy 0 < touchdown < liftoff < period, got "
                f"{self.touchdown_time}, {self.liftoff_time}, {self.period}"
            )

    def state_at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Height (m) and velocity (m/s) at cycle times ``times`` (s), periodic interpolation."""
        wrapped = np.mod(times, self.period)
        t = np.append(self.t, self.period)
        return (
            np.interp(wrapped, t, np.append(self.z, self.z[0])),
            np.interp(wrapped, t, np.append(self.zdot, self.zdot[0])),
        )

    @property
    def apex(self) -> float:
        """Height at the start of the cycle (m)."""
        return float(self.z[0])


def recorded_hop(dataset: PogoXDataset, apex: float) -> SampledHop:
    """The dataset cycle whose target apex is closest to ``apex`` (m), apex to apex.

    A dataset cycle starts at an apex (or the initial drop) and ends at the
    next apex; its first touchdown and liftoff give the contact timing.
    """
    samples = dataset.samples
    apexes = {int(c["cycle"]): float(c["apex"]) for c in dataset.meta.get("cycles", [])}
    # cycle k runs from the apex ending cycle k-1 to its own apex; cycle 0 starts from rest
    candidates = [c for c in sorted(apexes) if c - 1 in apexes]
    if not candidates:
        raise PogoXError("the dataset has no complete apex-to-apex hop cycle")
    best = min(candidates, key=lambda c: abs(apexes[c - 1] - apex) + abs(apexes[c] - apex))
    mask = samples["cycle"].astype(int) == best
    t = samples["time"][mask] - samples["time"][mask][0]
    contact = samples["contact"][mask].astype(bool)
    if not contact.any() or contact[0] or contact[-1]:
        raise PogoXError(f"dataset cycle {best} is not an apex-to-apex hop")
    touchdown = int(np.argmax(contact))
    liftoff = touchdown + int(np.argmax(~contact[touchdown:]))
    return SampledHop(
        t=t,
        z=samples["z"][mask],
        zdot=samples["zdot"][mask],
        period=float(t[-1] + dataset.dt),
        touchdown_time=float(t[touchdown]),
        liftoff_time=float(t[liftoff]),
        source=f"recorded PD hop (dataset cycle {best})",
    )


def obtain_reference(terrain: object, dataset: PogoXDataset, progress: bool = True) -> SampledHop:
    """The reference hop for a closed loop (temporary: the recorded hop at 1.3 m)."""
    return recorded_hop(dataset, 1.3)
