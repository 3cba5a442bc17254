"""DAMP's search objective and checks: ``J(N2)`` of one ground model, and plan residuals.

:class:`HopPlanner` builds and solves the hop NLP (:mod:`problems.pogox.planning.nlp`)
for each ground-phase length ``N2`` on demand and caches the outcome; the
search (:mod:`problems.pogox.planning.search`) asks it for ``J(N2)``. When no
``N2`` gives a hop, :meth:`HopPlanner.diagnose` says which bound is in the
way. :func:`plan_residuals` checks a plan against the collocation and
predictor equations in numpy, independently of CasADi.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from problems.pogox.ground.model import GroundModel
from problems.pogox.planning.hop_plan import HopPlan
from problems.pogox.planning.nlp import (
    HopNLP,
    HopSettings,
    PlanInfeasible,
    check_apex,
    period_floor_message,
)


class HopPlanner:
    """``J(N2)`` of one ground model at one apex: NLPs built and solved on demand, cached.

    Parameters
    ----------
    ground : GroundModel
    settings : HopSettings
    apex : float
        Apex height (m).

    Raises
    ------
    PlanError
        If the apex is invalid (:func:`check_apex`).
    """

    #: Factor on the weight standing in for "no upper thrust bound" when diagnosing.
    UNBOUNDED_THRUST = 1e3
    #: Stand-in for "no upper period bound" when diagnosing (s).
    UNBOUNDED_PERIOD = 1e3

    def __init__(self, ground: GroundModel, settings: HopSettings, apex: float) -> None:
        check_apex(apex, settings)
        self.ground = ground
        self.settings = settings
        self.apex = float(apex)
        self._results: dict[int, HopPlan | PlanInfeasible] = {}

    def plan(self, n2: int) -> HopPlan:
        """The optimal hop for ``n2`` ground samples (solved once).

        Raises
        ------
        PlanInfeasible
            If there is none.
        """
        if n2 not in self._results:
            try:
                self._results[n2] = HopNLP(n2, self.ground, self.settings).solve(self.apex)
            except PlanInfeasible as error:
                self._results[n2] = error
        result = self._results[n2]
        if isinstance(result, PlanInfeasible):
            raise result
        return result

    def cost(self, n2: int) -> float:
        """``J(N2)`` (N^2), ``inf`` when infeasible."""
        try:
            return self.plan(n2).cost
        except PlanInfeasible:
            return float("inf")

    def cost_bound(self, n2: int) -> float:
        """``(N1 + N2 + N3 + 1) thrust_max^2``, a cost no plan exceeds (N^2)."""
        s = self.settings
        return (s.n_descent + n2 + s.n_ascent + 1) * s.thrust_bounds[1] ** 2

    def diagnose(self, n2: int) -> str:
        """Why there is no hop at ``n2``: the bound in the way and how far it would have to move.

        With the upper thrust bound lifted (then with the period bound
        lifted), a bisection on that bound finds the least value for which
        IPOPT finds a hop, to 1 %.

        Returns
        -------
        str
            A sentence naming the cause (or saying that a hop exists).
        """
        s = self.settings
        t_max, thrust_max = s.period_bounds[1], s.thrust_bounds[1]
        floor = period_floor_message(self.apex, s, n2, t_max)
        if floor is not None:
            return floor
        where = f"(N2 = {n2}, {self.ground.name} ground)"
        try:
            self.plan(n2)
        except PlanInfeasible as error:
            status = error.status
        else:
            return f"a hop with apex {self.apex} m exists {where}"
        nlp = HopNLP(n2, self.ground, s)
        weight = s.flight_mass * s.gravity
        thrust = _least_feasible(
            lambda value: nlp.solve(self.apex, thrust_max=value),
            thrust_max,
            self.UNBOUNDED_THRUST * weight,
            lambda plan: float(plan.u.max()),
        )
        if thrust is not None:
            return (
                f"apex {self.apex} m needs a peak thrust of about {thrust:.3g} N, more than "
                f"thrust_max = {thrust_max:.3g} N, to hop within T_max = {t_max} s {where}; "
                "lower the apex or raise the thrust bound"
            )
        period = _least_feasible(
            lambda value: nlp.solve(self.apex, period_max=value),
            t_max,
            self.UNBOUNDED_PERIOD,
            lambda plan: plan.period,
        )
        if period is not None:
            return (
                f"apex {self.apex} m needs a period of about {period:.3g} s, more than T_max = "
                f"{t_max} s, with thrust at most thrust_max = {thrust_max:.3g} N {where}; "
                "lower the apex or raise T_max"
            )
        return (
            f"no hop with apex {self.apex} m {where}, not even with the thrust or the period "
            f"bound lifted: IPOPT status {status}"
        )


def _least_feasible(
    solve: Callable[[float], HopPlan],
    low: float,
    high: float,
    used: Callable[[HopPlan], float],
) -> float | None:
    """Least bound in ``(low, high]`` for which ``solve`` succeeds, to 1 %.

    ``high`` is first tightened to what the relaxed solution uses of the
    bound (``used``: its peak thrust or its period), then bisected.

    Returns
    -------
    float or None
        None if ``solve(high)`` fails too.
    """
    try:
        relaxed = solve(high)
    except PlanInfeasible:
        return None
    high = max(min(high, used(relaxed)), low)
    while high - low > 0.01 * high:
        middle = (low + high) / 2
        try:
            solve(middle)
        except PlanInfeasible:
            low = middle
        else:
            high = middle
    return high


@dataclass(frozen=True)
class PlanResiduals:
    """Residuals of a plan, recomputed in numpy from its arrays.

    Attributes
    ----------
    dynamics : float
        Largest trapezoidal-collocation defect, position (m) or velocity (m/s).
    predictor : float
        Largest ``|F_k - (M_N2 vec(...))_k|`` over the ground samples (N).
    periodicity : float
        Largest ``|z - apex|`` at the two ends (m).
    apex_velocity : float
        Largest ``|zdot|`` at the two ends (m/s).
    """

    dynamics: float
    predictor: float
    periodicity: float
    apex_velocity: float


def plan_residuals(
    plan: HopPlan, force_matrix: np.ndarray, force_offset: float = 0.0
) -> PlanResiduals:
    """Check a plan against the collocation and predictor equations, independently of CasADi.

    Parameters
    ----------
    plan : HopPlan
    force_matrix : numpy.ndarray, shape (N2, 2 N2)
        The ground model's ``M_N2``.
    force_offset : float
        The ground model's ``F0`` (N).

    Returns
    -------
    PlanResiduals
    """
    h = np.diff(plan.t)
    ground_knot = np.zeros(plan.t.size, bool)
    ground_knot[plan.ground] = True
    flight_acc = plan.u / plan.flight_mass - plan.gravity
    ground_acc = (plan.u + plan.F) / plan.ground_mass - plan.gravity
    ground_interval = ground_knot[1:]  # interval (t_i, t_i+1] has the phase of knot i + 1
    acc_start = np.where(ground_interval, ground_acc[:-1], flight_acc[:-1])
    acc_end = np.where(ground_interval, ground_acc[1:], flight_acc[1:])
    position = np.diff(plan.z) - h / 2 * (plan.zdot[1:] + plan.zdot[:-1])
    velocity = np.diff(plan.zdot) - h / 2 * (acc_start + acc_end)
    inputs = np.column_stack([plan.z[plan.ground] - plan.z_nominal, plan.zdot[plan.ground]])
    predictor = plan.F[plan.ground] - force_matrix @ inputs.ravel() - force_offset
    return PlanResiduals(
        dynamics=float(max(np.abs(position).max(), np.abs(velocity).max())),
        predictor=float(np.abs(predictor).max()),
        periodicity=float(max(abs(plan.z[0] - plan.apex), abs(plan.z[-1] - plan.apex))),
        apex_velocity=float(max(abs(plan.zdot[0]), abs(plan.zdot[-1]))),
    )
