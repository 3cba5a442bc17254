"""Re-planning during a run: DAMP in a background process, its plan swapped in at an apex.

When an online-adapted ground model has moved far from the model the tracked
plan was made with (:func:`plan_force_change` above a threshold), the
:class:`BackgroundReplanner` runs DAMP's search
(:func:`~problems.pogox.planning.pipeline.search_plan`) on the new model in a
separate process, so that the control loop keeps its pace; the ``N2`` range is
capped at the support of the contacts the model was fitted on
(:func:`~problems.pogox.ground.support.samples_support`). The finished plan is
taken at an apex (:meth:`BackgroundReplanner.take`): at the first apex after it
is ready, or, with ``wait``, at the first apex after the request, waiting for it
there (a run that does not depend on how fast the planner's process is, as
simulation wants). The closed loop then tracks the new plan, its hop clock
restarted at the apex (:mod:`problems.pogox.control.loop`).
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from problems.pogox.control.reference import PlannedHop
from problems.pogox.ground.model import GroundModel
from problems.pogox.ground.support import samples_support
from problems.pogox.planning.hop_plan import HopPlan
from problems.pogox.planning.nlp import HopSettings
from problems.pogox.planning.pipeline import SearchOptions, capped_range, search_plan
from problems.pogox.types import PogoXError

#: The ``N2`` range a re-plan searches before the support cap (that of ``pogox plan``).
REPLAN_N2_RANGE = (10, 80)


def plan_force_change(
    old: tuple[np.ndarray, np.ndarray], new: tuple[np.ndarray, np.ndarray], plan: HopPlan
) -> float:
    """Relative RMS change of the ground force two models predict along the plan's ground phase.

    Parameters
    ----------
    old, new : tuple of (numpy.ndarray, numpy.ndarray)
        Each model's force matrix ``M_n``, shape ``(n, 2 n)`` (time-major
        ``vec([z - z_nominal, zdot])``, zero history), and offset, shape
        ``(n,)`` (N).
        ``n`` may be shorter than the plan's ground phase (its first ``n``
        samples are compared).
    plan : HopPlan

    Returns
    -------
    float
        ``||F_new - F_old|| / ||F_old||`` over those samples.
    """
    ground = plan.ground
    deformation = np.column_stack([plan.z[ground] - plan.z_nominal, plan.zdot[ground]])
    forces = []
    for matrix, offset in (old, new):
        n = min(matrix.shape[0], deformation.shape[0])
        forces.append(matrix[:n, : 2 * n] @ deformation[:n].ravel() + offset[:n])
    return float(
        np.linalg.norm(forces[1] - forces[0]) / max(float(np.linalg.norm(forces[0])), 1e-9)
    )


@dataclass(frozen=True)
class ReplanRequest:
    """What the planner's process needs: the ground model, the NLP settings, apex and range."""

    ground: GroundModel
    settings: HopSettings
    apex: float
    n2_range: tuple[int, int]


def replan(request: ReplanRequest) -> HopPlan:
    """DAMP's search on the request's ground model, and its best plan (run in the process)."""
    planner, search = search_plan(
        request.ground,
        request.settings,
        request.apex,
        request.n2_range,
        SearchOptions(progress=False),
    )
    return planner.plan(search.best.n2)


class BackgroundReplanner:
    """Re-plans in one background process, one request at a time.

    Parameters
    ----------
    settings : HopSettings
        The hop NLP's settings (the robot, gravity, sampling, period bounds).
    apex : float
        The apex of the plans (m).
    wait : bool
        Take the plan at the first apex after the request, waiting for it there.

    Attributes
    ----------
    requests, plans, failures : int
        Re-plans asked for, plans taken, re-plans that found no hop.
    """

    def __init__(self, settings: HopSettings, apex: float, wait: bool = False) -> None:
        self.settings, self.apex, self.wait = settings, float(apex), wait
        self._executor: ProcessPoolExecutor | None = None
        self._future: Future[HopPlan] | None = None
        self.requests = self.plans = self.failures = 0

    @property
    def busy(self) -> bool:
        """Whether a re-plan is under way (or finished and not yet taken)."""
        return self._future is not None

    def request(self, ground: GroundModel, contact: np.ndarray) -> bool:
        """Re-plan on ``ground``, fitted on samples with the contact flags ``contact`` (0/1).

        Returns
        -------
        bool
            False when a re-plan is already under way, or the samples hold too
            few contacts to support a ground phase (nothing is asked then).
        """
        if self.busy:
            return False
        try:
            support = samples_support(contact)
            n2_range = capped_range(REPLAN_N2_RANGE, support, extrapolate=False)
        except PogoXError:
            return False
        if self._executor is None:
            context = multiprocessing.get_context("spawn")
            self._executor = ProcessPoolExecutor(max_workers=1, mp_context=context)
        request = ReplanRequest(ground, self.settings, self.apex, n2_range)
        self._future = self._executor.submit(replan, request)
        self.requests += 1
        return True

    def take(self) -> PlannedHop | None:
        """The new plan, at an apex: when it is ready (or always, waiting, with ``wait``).

        A re-plan that found no hop is counted in :attr:`failures` and gives None.
        """
        if self._future is None or not (self.wait or self._future.done()):
            return None
        future, self._future = self._future, None
        try:
            plan = future.result()
        except PogoXError:
            self.failures += 1
            return None
        self.plans += 1
        return PlannedHop(plan, "DAMP re-plan during the run")

    def report(self) -> dict[str, int]:
        """``replan_requests``, ``replans`` (taken) and ``replan_failures``."""
        return {
            "replan_requests": self.requests,
            "replans": self.plans,
            "replan_failures": self.failures,
        }

    def close(self) -> None:
        """Stop the planner's process (a re-plan under way is abandoned)."""
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None
