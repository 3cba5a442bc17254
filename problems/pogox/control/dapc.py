"""DAPC: the data-augmented hybrid MPC of PogoX (thesis 3.4), and its spring-damper twin.

The problem, over a horizon of ``N`` steps of the control period ``dt``::

    min  sum_k ||(z_k, zdot_k) - x_ref_k||^2_Q + sum_k ||u_k - u_plan_k||^2_R
    s.t. z_{k+1} = z_k + dt zdot_k + dt^2/2 a_k,  zdot_{k+1} = zdot_k + dt a_k,
         a_k = (u_k + F_k) / m - g
         (z_0, zdot_0) = measured state,  u_min <= u_k <= u_max
         flight:  F_k = -(m_foot / m_total) u_k,   zg_k = 0,   zdotg_k = 0
         ground:  F_k = Fg_k, zg_k = z_k - z_nom,   zdotg_k = zdot_k
         Fg = ground model (zg, zdotg)

with ``m`` the body mass and ``F`` the vertical force of the leg on the body.
The effort term (:data:`EFFORTS`) penalises by default the deviation from the
plan's thrust ``u_plan`` at the horizon's times (``plan-deviation``): the plan
already pays for the thrust the hop needs, and ``||u||_R`` (``thrust``, the
thesis's term) pulls the thrust towards zero, away from the plan, whenever the
plan's thrust is not zero.
The discretisation is exact for an acceleration held over each step (the
thesis uses forward Euler, whose O(dt) position error biases the tracking of a
fast hop by millimetres at 200 Hz).
In flight the leg carries the foot, so ``F`` is the foot's inertial load: the
flight dynamics are the thesis's ``m_total z'' = u - m_total g`` written on the
body (the predictor's flight output stays zero, as in the data).
The ground model (:mod:`problems.pogox.ground`) is either the data transition
matrix (``Fg = G_future [zg; zdotg] + G_ini history``, the data-augmented
dynamics of thesis 3.1; DAPC) or the static spring-damper ``Fg = -k zg - c zdotg``
fitted on the same data (``sd-mpc``, the conventional baseline). Everything else is
identical. The four contact-sequence types are mode schedules of one compiled
QP (:mod:`problems.pogox.control.schedule`).

History windows: a ground-start schedule uses the last ``t_ini`` samples of the
estimated ``(z - z_nom, zdot, F)``, gated to zero where the robot was in flight
(as in the training data); a flight-start schedule uses zero history.

Fallback (:class:`~hybrid_deepc.control.ShiftedPlanFallback`): when a solve
fails, the controller applies the previous successful plan shifted by the
steps since it was computed; when that plan is used up (more than ``N - 1``
consecutive failures), the hover thrust ``m g`` clipped to the bounds. Every
fallback step is counted.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from hybrid_deepc.compile import compile_problem
from hybrid_deepc.control import MPCSolver, ShiftedPlanFallback
from hybrid_deepc.model import HybridMPC, hstack
from problems.pogox.control.schedule import (
    GROUND,
    MODES,
    HopClock,
    contact_schedule,
    sequence_type,
)
from problems.pogox.ground.model import GroundModel
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.types import ControlStep, EstimatedState, PogoXError, TrackedHop

#: Default backend settings of the hybrid MPC, under the caller's. OSQP: its
#: default tolerances (1e-3) plan thrusts noticeably off on this problem
#: (``pogox run --solver osqp``, 10 cycles: height RMSE 1.72 mm against 1.56 mm
#: with DAQP or with these, at a p50 step of 0.39 against 0.62 ms).
SOLVER_SETTINGS: dict[str, dict[str, Any]] = {"osqp": {"eps_abs": 1e-6, "eps_rel": 1e-6}}


#: Effort terms of the MPC: ``||u - u_plan||_R`` (default) or the thesis's ``||u||_R``.
EFFORTS = ("plan-deviation", "thrust")


#: The controller's name by its ground model's name.
CONTROLLER_NAMES = {"data-augmented": "dapc", "spring-damper": "sd-mpc"}


@dataclass(frozen=True)
class DapcConfig:
    """Weights, horizon and solver of the hybrid MPC (thesis defaults).

    Attributes
    ----------
    horizon : int
        Prediction horizon ``N`` (steps).
    t_ini : int
        History length of the data transition matrix (steps).
    Q : tuple of float
        Weights of the height (1/m^2) and velocity (s^2/m^2) errors.
    R : float
        Weight of the effort term (1/N^2).
    effort : str
        One of :data:`EFFORTS`: ``"plan-deviation"`` weighs ``u - u_plan``,
        ``"thrust"`` weighs ``u``.
    solver : str
        Backend name (``hybrid_deepc.backends.available_backends()``). The
        default, DAQP on the condensed QP, is exact (active set) and the
        fastest here.
    solver_settings : dict
        Passed to the backend, on top of :data:`SOLVER_SETTINGS` for it.
    """

    horizon: int = 20
    t_ini: int = 30
    Q: tuple[float, float] = (5e6, 5e5)
    R: float = 5e1
    effort: str = EFFORTS[0]
    solver: str = "daqp"
    solver_settings: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.effort not in EFFORTS:
            raise PogoXError(f"unknown effort term '{self.effort}'; choose one of {EFFORTS}")


def build_hybrid_mpc(
    robot: RobotParams, sim: SimulationParams, ground: GroundModel, config: DapcConfig
) -> HybridMPC:
    """Declare the hybrid MPC of the module docstring."""
    N, dt, g = config.horizon, sim.dt, sim.gravity
    mpc = HybridMPC(horizon=N, modes=MODES, dt=dt)
    z, zdot = mpc.state("z"), mpc.state("zdot")
    u = mpc.input("u", lb=robot.thrust_min, ub=robot.thrust_max(g))
    F, zg, zdotg, Fg = (mpc.auxiliary(name) for name in ("F", "zg", "zdotg", "Fg"))
    x0 = mpc.parameter("x0", dim=2)
    x_ref = mpc.parameter("x_ref", dim=2, steps=N + 1)
    acceleration = (u + F) / robot.body_mass - g
    mpc.constrain(z[1:] == z[:-1] + dt * zdot[:-1] + 0.5 * dt**2 * acceleration, name="kinematics")
    mpc.constrain(zdot[1:] == zdot[:-1] + dt * acceleration, name="dynamics")
    mpc.constrain(hstack([z[:1], zdot[:1]]) == x0, name="initial_state")
    foot_load = robot.foot_mass / robot.mass
    mpc.constrain(F == -foot_load * u, when="flight", name="flight_F")
    mpc.constrain(zg == 0, when="flight", name="flight_zg")
    mpc.constrain(zdotg == 0, when="flight", name="flight_zdotg")
    mpc.constrain(F == Fg, when="ground", name="ground_F")
    mpc.constrain(zg == z[:-1] - robot.z_nominal, when="ground", name="ground_zg")
    mpc.constrain(zdotg == zdot[:-1], when="ground", name="ground_zdotg")
    ground.declare(mpc, zg, zdotg, Fg)
    mpc.minimize(hstack([z, zdot]) - x_ref, np.diag(config.Q), name="tracking")
    if config.effort == "plan-deviation":
        u_plan = mpc.parameter("u_plan", dim=1, steps=N)
        mpc.minimize(u - u_plan, config.R, name="effort")
    else:
        mpc.minimize(u, config.R, name="effort")
    return mpc


class HybridMPCController:
    """Receding-horizon hybrid MPC (DAPC or sd-mpc, by the ground model).

    Parameters
    ----------
    robot, sim : RobotParams, SimulationParams
    reference : TrackedHop
        The plan to track.
    ground : GroundModel
    config : DapcConfig
    """

    def __init__(
        self,
        robot: RobotParams,
        sim: SimulationParams,
        reference: TrackedHop,
        ground: GroundModel,
        config: DapcConfig,
    ) -> None:
        self.robot, self.sim, self.reference, self.ground, self.config = (
            robot,
            sim,
            reference,
            ground,
            config,
        )
        self.name = CONTROLLER_NAMES[ground.name]
        if ground.history_length not in (0, config.t_ini):
            raise PogoXError(
                f"the {ground.name} ground model reads {ground.history_length} history samples; "
                f"the MPC has t_ini={config.t_ini}"
            )
        self.compiled = compile_problem(build_hybrid_mpc(robot, sim, ground, config))
        settings = SOLVER_SETTINGS.get(config.solver, {}) | config.solver_settings
        self.solver = MPCSolver(self.compiled, config.solver, **settings)
        self.solver.prepare(
            [
                contact_schedule(contact, switch, config.horizon)
                for contact in (False, True)
                for switch in range(1, config.horizon + 1)
            ]
        )
        hover = robot.body_mass * sim.gravity
        self.fallback = ShiftedPlanFallback(
            config.horizon, [np.clip(hover, robot.thrust_min, robot.thrust_max(sim.gravity))]
        )
        t_ini = config.t_ini
        self._zero_u_ini = np.zeros((t_ini, 2))
        self._zero_y_ini = np.zeros((t_ini, 1))
        self._history: deque[tuple[float, float, float]] = deque(
            [(0.0, 0.0, 0.0)] * t_ini, maxlen=t_ini
        )

    @property
    def fallbacks(self) -> int:
        """Steps that applied the fallback."""
        return self.fallback.fallbacks

    @property
    def failures(self) -> dict[str, int]:
        """Fallback steps per solver status."""
        return self.fallback.failures

    def _history_windows(self) -> tuple[np.ndarray, np.ndarray]:
        window = np.array(self._history)
        return window[:, :2], window[:, 2:]

    def step(self, state: EstimatedState, clock: HopClock) -> ControlStep:
        """Compute the thrust for the current state; ``clock`` gives the plan time and schedule."""
        N = self.config.horizon
        codes = clock.schedule(N)
        times = clock.horizon_times(N)
        z_ref, zdot_ref = self.reference.state_at(times)
        values: dict[str, ArrayLike] = {
            "x0": [state.z, state.zdot],
            "x_ref": np.column_stack([z_ref, zdot_ref]),
        }
        if self.config.effort == "plan-deviation":
            values["u_plan"] = self.reference.thrust_at(times[:-1])[:, None]
        if self.ground.history_length:
            if codes[0] == 1:
                values["ground.u_ini"], values["ground.y_ini"] = self._history_windows()
            else:
                values["ground.u_ini"], values["ground.y_ini"] = (
                    self._zero_u_ini,
                    self._zero_y_ini,
                )
        self.solver.set(values)
        solution = self.solver.solve(schedule=codes)
        fallback = not solution.found
        force_plan = None
        if fallback:
            thrust = float(self.fallback.fail(solution.status)[0])
        else:
            self.fallback.accept(solution["u"])
            thrust = float(solution["u"][0, 0])
            force_plan = np.where(codes == GROUND, solution["F"][:, 0], np.nan)
        gate = 1.0 if state.contact else 0.0
        self._history.append(
            (gate * (state.z - self.robot.z_nominal), gate * state.zdot, gate * state.force)
        )
        return ControlStep(
            thrust=float(thrust),
            z_ref=float(z_ref[0]),
            zdot_ref=float(zdot_ref[0]),
            sequence=sequence_type(codes),
            status=str(solution.status),
            fallback=fallback,
            solve_time=solution.total_time,
            force_plan=force_plan,
        )
