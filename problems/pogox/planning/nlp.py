"""DAMP: data-augmented hybrid trajectory optimisation of one periodic hop (thesis 3.2).

For a fixed ground-phase length ``N2`` the hop is one NLP, solved with
CasADi ``Opti`` and IPOPT. The mode sequence is fixed, descent -> ground
-> ascent, on the knots of :mod:`problems.pogox.planning.hop_plan`:

* **descent**, knots ``0..N1``, step ``dt1`` (free in ``step_bounds``):
  thrust-only rigid-body flight ``M z'' = u - M g``. It starts at the apex
  at rest (``z_0 = apex``, ``zdot_0 = 0``) and ends on the touchdown guard
  ``z_N1 = L_max``; before it, the body stays above ``L_max``;
* **ground**, knots ``N1+1..N1+N2``, step ``dt2`` (fixed to the data
  sampling period): ``m_b z'' = F + u - m_b g`` with the leg force on the
  body ``F = M_N2 vec([z_k - L_max, zdot_k], k = N1+1..N1+N2)`` from the
  ground model (:mod:`problems.pogox.ground.data_augmented`). The touchdown knot
  is the last flight sample: the force there is zero, and for the data
  transition matrix it closes the all-zero history (flight before
  contact). The ground samples satisfy ``z <= L_max`` (the leg or the
  terrain is compressed) and ``F >= 0`` (the leg only pushes). Liftoff is
  the last ground sample, with the guard ``F = 0``: the force returns to
  zero, so it is continuous across both mode switches;
* **ascent**, knots ``N1+N2..K``, step ``dt3`` (free): flight again, ending
  at the apex at rest (``z_K = apex``, ``zdot_K = 0``), so the hop repeats.

Masses: in flight the foot hangs from the body on the leg stop and moves
with it, so the flight mass ``M`` is body plus foot; in the ground phase
``F`` is the leg force on the body, so the ground mass ``m_b`` is the body
mass. Each interval integrates with its own phase's accelerations at both
ends (trapezoidal collocation, thesis eq. 3.9), so the acceleration may
jump at touchdown and liftoff while ``z`` and ``zdot`` are continuous.
The foot's small impact at liftoff (the leg stop yanks the resting foot up
to the body's speed) is not modelled.

Bounds: ``thrust_min <= u <= thrust_max``, ``T_min <= N1 dt1 + N2 dt2 +
N3 dt3 <= T_max``. Cost (thesis eq. 3.10): ``J = sum_k u_k^2`` over all
knots. Internally ``u`` and ``F`` are scaled by the flight weight ``M g``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi
import numpy as np

from problems.pogox.ground.model import GroundModel
from problems.pogox.planning.hop_plan import HopPlan, knot_phases
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.types import PogoXError

#: IPOPT options: quiet, tight tolerances (residuals well below 1e-6).
IPOPT_OPTIONS: dict[str, bool | int | float | str] = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-10,
    "ipopt.constr_viol_tol": 1e-10,
    "ipopt.max_iter": 500,
    "print_time": False,
}


class PlanError(PogoXError):
    """A hop-plan request is invalid or has no solution; the message names the cause."""


class PlanInfeasible(PlanError):
    """IPOPT found no plan for one ``N2``.

    Attributes
    ----------
    n2 : int
        The ground-phase length tried.
    status : str
        IPOPT's return status.
    """

    def __init__(self, message: str, n2: int, status: str) -> None:
        super().__init__(message)
        self.n2 = n2
        self.status = status


@dataclass(frozen=True)
class HopSettings:
    """Settings of the hop NLP other than ``N2`` and the apex.

    Attributes
    ----------
    n_descent, n_ascent : int
        ``N1`` and ``N3``, collocation intervals of the flight phases.
    step_bounds : tuple of float
        Bounds on ``dt1`` and ``dt3`` (s).
    period_bounds : tuple of float
        ``(T_min, T_max)`` (s).
    dt_ground : float
        ``dt2``, the sampling period of the ground model's data (s).
    robot : RobotParams
    gravity : float
        Gravitational acceleration (m/s^2).
    """

    n_descent: int = 20
    n_ascent: int = 20
    step_bounds: tuple[float, float] = (0.002, 0.05)
    period_bounds: tuple[float, float] = (0.3, 2.0)
    dt_ground: float = SimulationParams().dt
    robot: RobotParams = field(default_factory=RobotParams)
    gravity: float = SimulationParams().gravity

    def __post_init__(self) -> None:
        for name in ("n_descent", "n_ascent"):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or value < 1:
                raise PlanError(f"{name} must be a positive integer, got {value!r}")
        for name in ("step_bounds", "period_bounds"):
            low, high = getattr(self, name)
            if not (np.isfinite(low) and np.isfinite(high) and 0 < low <= high):
                raise PlanError(f"{name} must satisfy 0 < low <= high, got {low}:{high}")
        if not (np.isfinite(self.dt_ground) and self.dt_ground > 0):
            raise PlanError(f"dt_ground must be positive, got {self.dt_ground}")

    @property
    def flight_mass(self) -> float:
        """Body and foot (kg)."""
        return self.robot.mass

    @property
    def ground_mass(self) -> float:
        """Body (kg)."""
        return self.robot.body_mass

    @property
    def thrust_bounds(self) -> tuple[float, float]:
        """``(thrust_min, thrust_max)`` (N)."""
        return self.robot.thrust_min, self.robot.thrust_max(self.gravity)


def check_apex(apex: float, settings: HopSettings) -> None:
    """Reject apex heights that no hop can have, before building an NLP.

    Raises
    ------
    PlanError
        If the apex is not finite or not above the touchdown height
        ``L_max``, or ``thrust_min`` carries the weight (no descent).
    """
    if not np.isfinite(apex):
        raise PlanError(f"apex must be a finite height in metres, got {apex}")
    touchdown = settings.robot.z_nominal
    if apex <= touchdown:
        raise PlanError(
            f"apex {apex} m is not above the touchdown height L_max = {touchdown} m: "
            "there is no descent to plan"
        )
    weight = settings.flight_mass * settings.gravity
    if settings.thrust_bounds[0] >= weight:
        raise PlanError(
            f"thrust_min = {settings.thrust_bounds[0]:.3g} N carries the weight {weight:.3g} N: "
            "the robot cannot fall to the ground"
        )


def period_floor(apex: float, settings: HopSettings, n2: int) -> tuple[float, float]:
    """A lower bound on the period of any hop, and on each of its flight phases (s).

    With the thrust at least ``thrust_min`` the body accelerates downwards
    at most at ``a = g - thrust_min / M``, so the fall from the apex to
    touchdown and the rise back (which must end at rest) take at least
    ``t_f = sqrt(2 (apex - L_max) / a)`` each; the ground phase takes
    ``N2 dt2``.

    Returns
    -------
    period, flight : float
        ``2 t_f + N2 dt2`` and ``t_f`` (s).
    """
    acceleration = settings.gravity - settings.thrust_bounds[0] / settings.flight_mass
    flight = float(np.sqrt(2 * (apex - settings.robot.z_nominal) / acceleration))
    return 2 * flight + n2 * settings.dt_ground, flight


def period_floor_message(apex: float, settings: HopSettings, n2: int, t_max: float) -> str | None:
    """Why no hop with ``N2 >= n2`` fits in ``t_max`` (s), or None if the floor is below it."""
    floor, flight = period_floor(apex, settings, n2)
    if floor <= t_max:
        return None
    return (
        f"apex {apex} m needs a period of at least {floor:.3f} s, more than T_max = {t_max} s: "
        f"with thrust at least thrust_min = {settings.thrust_bounds[0]:.3g} N the fall from the "
        f"apex to touchdown and the rise back take at least {flight:.3f} s each, and {n2} ground "
        f"samples {n2 * settings.dt_ground:.3f} s; lower the apex or raise T_max"
    )


class HopNLP:
    """The hop NLP for one ground-phase length ``N2``, built once, solved for any apex.

    The apex, the upper thrust bound and the upper period bound are
    ``Opti`` parameters, so re-solving for another apex (or with a bound
    relaxed, to diagnose an infeasible request) does not rebuild.

    Parameters
    ----------
    n2 : int
        Ground samples (>= 2).
    ground : GroundModel
        Source of the force matrix ``M_N2``.
    settings : HopSettings
    """

    def __init__(self, n2: int, ground: GroundModel, settings: HopSettings) -> None:
        if not isinstance(n2, int | np.integer) or n2 < 2:
            raise PlanError(f"N2 must be an integer >= 2 ground samples, got {n2!r}")
        self.n2 = int(n2)
        self.ground = ground
        self.settings = settings
        self.force_matrix = np.asarray(ground.force_matrix(self.n2), dtype=float)
        self.force_offset = float(ground.force_offset)
        if self.force_matrix.shape != (self.n2, 2 * self.n2):
            raise PlanError(
                f"ground model '{ground.name}' gave a force matrix of shape "
                f"{self.force_matrix.shape}, expected ({self.n2}, {2 * self.n2})"
            )
        self._build()

    def _build(self) -> None:
        s, n1, n2, n3 = self.settings, self.settings.n_descent, self.n2, self.settings.n_ascent
        knots = n1 + n2 + n3 + 1
        weight = s.flight_mass * s.gravity
        length = s.robot.z_nominal
        opti = casadi.Opti()
        z, zdot = opti.variable(knots), opti.variable(knots)
        u, force = opti.variable(knots), opti.variable(n2)  # scaled by the flight weight
        dt1, dt3 = opti.variable(), opti.variable()
        apex, u_max, t_max = opti.parameter(), opti.parameter(), opti.parameter()

        td, lo = n1, n1 + n2
        ground = slice(td + 1, lo + 1)
        flight_acc = weight * u / s.flight_mass - s.gravity
        f_knot = casadi.vertcat(casadi.MX.zeros(td + 1), force, casadi.MX.zeros(n3))
        ground_acc = weight * (u + f_knot) / s.ground_mass - s.gravity
        steps = casadi.vertcat(
            casadi.repmat(dt1, n1), casadi.MX.ones(n2) * s.dt_ground, casadi.repmat(dt3, n3)
        )
        # acceleration at the start and end knot of every interval, in the interval's phase
        is_ground = np.r_[np.zeros(n1), np.ones(n2), np.zeros(n3)]
        acc_start = is_ground * ground_acc[:-1] + (1 - is_ground) * flight_acc[:-1]
        acc_end = is_ground * ground_acc[1:] + (1 - is_ground) * flight_acc[1:]
        opti.subject_to(z[1:] - z[:-1] == steps / 2 * (zdot[1:] + zdot[:-1]))
        opti.subject_to(zdot[1:] - zdot[:-1] == steps / 2 * (acc_start + acc_end))

        inputs = casadi.reshape(
            casadi.horzcat(z[ground] - length, zdot[ground]).T, 2 * n2, 1
        )  # time-major vec
        opti.subject_to(force * weight == casadi.DM(self.force_matrix) @ inputs + self.force_offset)
        opti.subject_to(force[n2 - 1] == 0)  # liftoff guard
        opti.subject_to(force >= 0)
        opti.subject_to(z[ground] <= length)
        opti.subject_to(z[: td + 1] >= length)
        opti.subject_to(z[td] == length)  # touchdown guard
        opti.subject_to(casadi.vertcat(z[0], z[-1]) == apex)
        opti.subject_to(casadi.vertcat(zdot[0], zdot[-1]) == 0)
        u_low = s.thrust_bounds[0] / weight
        opti.subject_to(opti.bounded(u_low, u, u_max / weight))
        period = n1 * dt1 + n2 * s.dt_ground + n3 * dt3
        opti.subject_to(opti.bounded(s.period_bounds[0], period, t_max))
        opti.subject_to(opti.bounded(s.step_bounds[0], casadi.vertcat(dt1, dt3), s.step_bounds[1]))
        opti.minimize(casadi.sumsqr(u))
        opti.solver("ipopt", IPOPT_OPTIONS)
        self._opti = opti
        self._vars = (z, zdot, u, force, dt1, dt3)
        self._params = (apex, u_max, t_max)
        self._weight = weight

    def _initial_guess(self, apex: float) -> None:
        """Ballistic descent, a half-sine dip over the ground phase, ballistic ascent."""
        s, n1, n2, n3 = self.settings, self.settings.n_descent, self.n2, self.settings.n_ascent
        g, length = s.gravity, s.robot.z_nominal
        fall = np.sqrt(2 * (apex - length) / g)  # free-fall time from the apex to touchdown
        speed = g * fall
        t1 = np.linspace(0.0, fall, n1 + 1)
        t3 = np.linspace(fall, 0.0, n3 + 1)[1:]
        tau = s.dt_ground * n2
        t2 = s.dt_ground * np.arange(1, n2 + 1)
        z = np.r_[
            apex - g * t1**2 / 2,
            length - speed * tau / np.pi * np.sin(np.pi * t2 / tau),
            apex - g * t3**2 / 2,
        ]
        zdot = np.r_[-g * t1, -speed * np.cos(np.pi * t2 / tau), g * t3]
        dt1, dt3 = (float(np.clip(fall / n, *s.step_bounds)) for n in (n1, n3))
        inputs = np.column_stack([z[n1 + 1 : n1 + n2 + 1] - length, zdot[n1 + 1 : n1 + n2 + 1]])
        force = (
            np.maximum(self.force_matrix @ inputs.ravel() + self.force_offset, 0.0) / self._weight
        )
        variables = self._vars
        guesses = (z, zdot, np.full(z.size, 0.2), force, dt1, dt3)
        for variable, guess in zip(variables, guesses, strict=True):
            self._opti.set_initial(variable, guess)

    def solve(
        self,
        apex: float,
        thrust_max: float | None = None,
        period_max: float | None = None,
    ) -> HopPlan:
        """Plan the hop with apex ``apex`` (m).

        Parameters
        ----------
        apex : float
            Apex height (m), above ``L_max``.
        thrust_max, period_max : float, optional
            Override the upper thrust bound (N) and the upper period bound
            (s) of the settings (used to diagnose infeasible requests).

        Returns
        -------
        HopPlan

        Raises
        ------
        PlanError
            If the apex is not above ``L_max`` (:func:`check_apex`).
        PlanInfeasible
            If the period floor (:func:`period_floor`) exceeds ``T_max`` or
            IPOPT does not converge to a solution (status in the message).
        """
        s = self.settings
        check_apex(apex, s)
        t_max = s.period_bounds[1] if period_max is None else period_max
        too_long = period_floor_message(apex, s, self.n2, t_max)
        if too_long is not None:
            raise PlanInfeasible(too_long, self.n2, "period_floor_above_T_max")
        apex_p, u_max_p, t_max_p = self._params
        self._opti.set_value(apex_p, apex)
        self._opti.set_value(u_max_p, s.thrust_bounds[1] if thrust_max is None else thrust_max)
        self._opti.set_value(t_max_p, t_max)
        self._initial_guess(apex)
        start = time.perf_counter()
        try:
            solution = self._opti.solve()
        except RuntimeError:  # Opti raises on any unsuccessful return status
            solution = None
        seconds = time.perf_counter() - start
        stats = self._opti.stats()
        status = str(stats.get("return_status", "no status"))
        if solution is None or not stats["success"]:
            raise PlanInfeasible(
                f"IPOPT found no hop with apex {apex} m and N2 = {self.n2} "
                f"({self.ground.name} ground): {status}",
                self.n2,
                status,
            )
        values = [np.asarray(solution.value(v)).ravel() for v in self._vars]
        info = {"status": status, "iterations": int(stats["iter_count"]), "seconds": seconds}
        return self._hop_plan(apex, values, info)

    def _hop_plan(self, apex: float, values: list[np.ndarray], solver: dict) -> HopPlan:
        """The :class:`HopPlan` of the NLP's solution ``values`` (its variables, in order)."""
        s = self.settings
        z, zdot, u, force, dt1, dt3 = values
        n1, n2, n3 = s.n_descent, self.n2, s.n_ascent
        dt1_, dt3_ = float(dt1[0]), float(dt3[0])
        steps = np.r_[np.full(n1, dt1_), np.full(n2, s.dt_ground), np.full(n3, dt3_)]
        thrust = u * self._weight
        leg_force = np.r_[np.zeros(n1 + 1), force * self._weight, np.zeros(n3)]
        return HopPlan(
            t=np.r_[0.0, np.cumsum(steps)],
            phase=knot_phases(n1, n2, n3),
            z=z,
            zdot=zdot,
            u=thrust,
            F=leg_force,
            apex=float(apex),
            z_nominal=s.robot.z_nominal,
            n_descent=n1,
            n_ground=n2,
            n_ascent=n3,
            dt_descent=dt1_,
            dt_ground=s.dt_ground,
            dt_ascent=dt3_,
            flight_mass=s.flight_mass,
            ground_mass=s.ground_mass,
            gravity=s.gravity,
            cost=float(np.sum(thrust**2)),
            info={
                "ground_model": self.ground.describe(),
                "solver": solver,
                "thrust_bounds": [s.thrust_bounds[0], s.thrust_bounds[1]],
                "period_bounds": list(s.period_bounds),
                "step_bounds": list(s.step_bounds),
            },
        )
