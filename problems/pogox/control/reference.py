"""Hop references for the closed loop: periodic ``z(t)``, ``zdot(t)`` with contact timing.

:class:`SampledHop` holds one hop cycle sampled in time (apex at ``t = 0``,
touchdown, liftoff, back to the apex at ``t = period``) and interpolates it
linearly by the time within the cycle, as the thesis's DAPC does with the
logged DAMP plan. Two sources:

* the DAMP plan (thesis 3.2), the default (:class:`PlannedHop`, interpolated
  by the plan's own rule: linear velocity, its integral for the height);
* a *recorded* hop: one cycle of the PD-collected dataset whose target apex is
  closest to the requested one (physically consistent with the terrain by
  construction; useful to test controllers without running an optimisation).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_deepc.errors import CacheError
from hybrid_deepc.io import warn_recompute
from problems.pogox.control.schedule import check_hop_timing
from problems.pogox.data.dataset import PogoXDataset, dataset_fingerprint
from problems.pogox.ground.data_augmented import DataAugmentedGround
from problems.pogox.ground.spring_damper import SpringDamperGround
from problems.pogox.planning.hop_plan import HopPlan, load_plan
from problems.pogox.planning.pipeline import SearchOptions, plan_hops, write_outputs
from problems.pogox.types import PogoXError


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
    thrust : numpy.ndarray, shape (K,)
        Thrust (N) at the sample times.
    """

    t: np.ndarray
    z: np.ndarray
    zdot: np.ndarray
    period: float
    touchdown_time: float
    liftoff_time: float
    source: str
    thrust: np.ndarray

    def __post_init__(self) -> None:
        shapes = {self.t.shape, self.z.shape, self.zdot.shape, self.thrust.shape}
        if not (self.t.ndim == 1 and len(shapes) == 1):
            raise PogoXError("a sampled hop needs t, z, zdot, thrust of the same 1-D shape")
        if not np.all(np.diff(self.t) > 0) or self.t[0] != 0.0 or self.t[-1] > self.period:
            raise PogoXError("a sampled hop needs increasing times from 0 within the period")
        check_hop_timing(self.touchdown_time, self.liftoff_time, self.period)

    def state_at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Height (m) and velocity (m/s) at cycle times ``times`` (s), periodic interpolation."""
        wrapped = np.mod(times, self.period)
        t = np.append(self.t, self.period)
        return (
            np.interp(wrapped, t, np.append(self.z, self.z[0])),
            np.interp(wrapped, t, np.append(self.zdot, self.zdot[0])),
        )

    def thrust_at(self, times: np.ndarray) -> np.ndarray:
        """Thrust (N) at cycle times ``times`` (s), periodic interpolation."""
        wrapped = np.mod(times, self.period)
        t = np.append(self.t, self.period)
        return np.interp(wrapped, t, np.append(self.thrust, self.thrust[0]))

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
        thrust=samples["thrust"][mask],
    )


@dataclass(frozen=True)
class PlannedHop:
    """A DAMP :class:`~problems.pogox.planning.hop_plan.HopPlan` as a reference to track."""

    plan: HopPlan
    source: str = "DAMP plan"

    @property
    def period(self) -> float:
        """Plan period (s)."""
        return self.plan.period

    @property
    def touchdown_time(self) -> float:
        """Cycle time of touchdown (s)."""
        return self.plan.touchdown_time

    @property
    def liftoff_time(self) -> float:
        """Cycle time of liftoff (s)."""
        return self.plan.liftoff_time

    def state_at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Height (m) and velocity (m/s) at cycle times ``times`` (s)."""
        reference = self.plan.reference_at(times)
        return np.asarray(reference.z, dtype=float), np.asarray(reference.zdot, dtype=float)

    def thrust_at(self, times: np.ndarray) -> np.ndarray:
        """The plan's thrust (N) at cycle times ``times`` (s)."""
        return np.asarray(self.plan.reference_at(times).u, dtype=float)


#: The plans of :func:`planned_hops` by name: DAMP and its spring-damper twin (``pogox plan``).
PLANS = ("damp", "spring-damper")
#: What a plan is called in plots and sources, by plan name (``"recorded"``: :func:`recorded_hop`).
PLAN_LABELS = {"damp": "DAMP", "spring-damper": "spring-damper", "recorded": "recorded"}


def default_plan_folder(terrain: str, data_key: str, apex: float) -> Path:
    """Where ``pogox plan`` writes by default: ``runs/pogox-plan/<terrain>/<key>/apex-<apex>``.

    ``data_key`` is the settings key of the dataset planned from
    (:attr:`~problems.pogox.data.dataset.PogoXDataset.settings_key`, the name of
    its cache folder), so plans from data of other settings never share a folder.
    """
    return Path("runs") / "pogox-plan" / terrain / data_key / f"apex-{apex:.2f}"


def _cached(folder: Path, dataset_folder: Path, apex: float, model: dict[str, Any]) -> bool:
    """Whether ``folder`` holds a plan for ``apex`` made from these data with this model."""
    try:
        plan = load_plan(folder)
    except CacheError as error:  # damaged: one warning naming the file, then a new plan
        warn_recompute(error, "planning anew")
        return False
    except PogoXError:  # no plan there yet
        return False
    return (
        abs(plan.apex - apex) < 1e-9
        and plan.info.get("dataset") == str(dataset_folder)
        and plan.info.get("dataset_sha256") == dataset_fingerprint(dataset_folder)
        and plan.info.get("ground_model") == model
    )


def planned_hops(
    dataset: PogoXDataset,
    dataset_folder: Path,
    apex: float,
    plan_folder: Path | None = None,
    progress: bool = True,
) -> dict[str, PlannedHop]:
    """The DAMP and the spring-damper plans for ``apex`` (m) from this dataset, by :data:`PLANS`.

    The plans in ``plan_folder`` (default :func:`default_plan_folder`: one
    folder per terrain, data settings and apex; the spring-damper plan in its
    ``spring_damper/``) are reused when they were made for the same apex from
    the same data (the dataset folder and the fingerprint of its samples,
    :func:`dataset_fingerprint`) with the ground models that would be fitted
    now; otherwise ``pogox plan``'s search runs (with its defaults) and
    writes its outputs there. A damaged plan
    (:class:`~hybrid_deepc.errors.CacheError`: a file cut, emptied or
    altered, a manifest missing or of another schema) gives one warning
    naming the file and is planned anew.
    """
    if plan_folder is None:
        folder = default_plan_folder(dataset.terrain, dataset.settings_key, apex)
    else:
        folder = plan_folder
    folders = {"damp": folder, "spring-damper": folder / "spring_damper"}
    models = {
        "damp": DataAugmentedGround.from_dataset(dataset).describe(),
        "spring-damper": SpringDamperGround.from_dataset(dataset).describe(),
    }
    fresh = ""
    if not all(_cached(folders[n], dataset_folder, apex, models[n]) for n in PLANS):
        result = plan_hops(dataset, apex=apex, options=SearchOptions(progress=progress))
        write_outputs(result, folder, dataset_folder)
        fresh = ", planned now"
    return {
        name: PlannedHop(
            load_plan(folders[name]), f"{PLAN_LABELS[name]} plan ({folders[name]}{fresh})"
        )
        for name in PLANS
    }


def damp_reference(
    dataset: PogoXDataset,
    dataset_folder: Path,
    apex: float,
    plan_folder: Path | None = None,
    progress: bool = True,
) -> PlannedHop:
    """The DAMP plan of :func:`planned_hops`."""
    return planned_hops(dataset, dataset_folder, apex, plan_folder, progress)["damp"]
