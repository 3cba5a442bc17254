"""Moving horizon estimation of the PogoX state and leg force (thesis section 3.3).

:class:`PogoXEstimator` runs the generic
:class:`~hybrid_deepc.estimation.MovingHorizonEstimator` on the model of
:mod:`problems.pogox.estimation.model` (state ``(z, p, b, F)``, the split
thrust input, the four measurement channels) and turns PogoX measurements
into its measurement vector.

Measurement times: the model steps one control period per measurement. A
measurement with the previous one's time (a link that delivered the same
sample twice) returns the previous estimate; a gap of ``k`` periods steps the
window through ``k - 1`` periods with every channel missing and the thrust
held (both counted). Over the PX4 loopback, where about one sample in a
hundred came twice or not at all, this took the height estimate's error from
5-6 mm RMS with spikes to 0.2 mm in flight (``pogox run --plant px4-loopback
--estimator mhe``: tracking 4.7 -> 3.3 mm).

Leg-stop impacts: just after liftoff the extending leg hits its stop and the
foot yanks the body down for a millisecond or two; the body loses 3-7 cm/s
between two samples. The motion-capture velocity sees that loss at once: with
the height alone the estimate kept about 7 cm/s too much velocity for the
first 10-15 samples of every flight, which left both MPCs 1-2 mm below the
plan for the rest of the flight (``pogox compare``: DAPC height RMSE 2.74 mm
without the velocity channel, 1.56 mm with it). When a 200 Hz sample falls
on that pulse the accelerometer reads up to 30 m/s^2 below the flight value,
a leg force of -30 N that neither ``F >= 0`` nor the open-switch measurement
can explain; taken at face value it would drag the bias estimate by 0.3 m/s^2.
So, in flight, an accelerometer reading whose implied interaction force
``m_b (accel_z - u / m_eff - b)`` (with the latest bias estimate) exceeds
``impact_gate`` (5 N, 25 times the accelerometer noise) is rejected like a
lost one and counted in :attr:`PogoXEstimator.rejected_readings`. At most
:data:`MAX_REJECTIONS_IN_ROW` readings in a row are rejected, so a badly
wrong bias estimate cannot lock the accelerometer out.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from hybrid_deepc.backends import SolveStatus
from hybrid_deepc.control import MPCSolver
from hybrid_deepc.estimation import MovingHorizonEstimator
from problems.pogox.estimation.model import (
    ACCEL,
    BIAS,
    FORCE,
    MHETuning,
    P,
    Z,
    pogox_model,
)
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.types import EstimatedState, PogoXError, VerticalMeasurement

#: The measurement vector of a period without a measurement: every channel missing.
_MISSING = np.full(4, np.nan)

#: Consecutive flight accelerometer readings the impact gate may reject (an
#: impact spans one sample; more in a row means the bias estimate is off).
MAX_REJECTIONS_IN_ROW = 3

#: Default backend settings for the window QP, overridden by the caller's. OSQP:
#: in the whitened window a smaller initial step ``rho = 0.01`` (default 0.1)
#: converges in fewer iterations, checking termination every 10 iterations
#: (not 25) stops soon after, and adapting rho at a fixed interval of 50 keeps
#: these short solves from refactorising. Accuracy: ``eps = 1e-7`` with
#: polishing and the residual check (``verify_residuals``): in the window's
#: deviation form (:mod:`hybrid_deepc.estimation.mhe`) all 556 window solves of a
#: PD run on the mattress and all 186 of noiseless hops pass the check (at the
#: backend's 1e-5, 20 of the 186 noiseless ones fail it: polishing fails there
#: and the dual residual is 3e-6 relative). (In scaled
#: absolute states, where the QP's value was -2.5e7 for a cost of 23, even
#: ``eps = 1e-10`` without polishing left 393 of 556 with an objective bound of
#: 2e-6 to 1e-5 of the cost.)
SOLVER_SETTINGS: dict[str, dict[str, Any]] = {
    "osqp": {
        "rho": 0.01,
        "check_termination": 10,
        "adaptive_rho_interval": 50,
        "eps_abs": 1e-7,
        "eps_rel": 1e-7,
        "verify_residuals": True,
    },
}


@dataclass(frozen=True)
class PogoXState(EstimatedState):
    """The estimate at one measurement: the controllers' state and the estimator's own.

    Attributes
    ----------
    time : float
        Time of the measurement (s).
    z, zdot : float
        Height (m) and vertical velocity (m/s) of the body.
    force : float
        Leg force on the body (N): ``interaction_force`` in stance, the foot's
        inertial load ``-(m_f / M) u`` in flight (the simulator's ``leg_force``).
    contact : bool
        Measured foot contact.
    bias : float
        Accelerometer bias (m/s^2).
    momentum : float
        Body momentum ``m_b zdot`` (kg m/s), the estimator's own state.
    interaction_force : float
        The estimated force state ``F >= 0`` (N): leg force in stance, 0 in flight.
    source : {"mhe", "kalman"}
        ``"kalman"`` during the window's warm-up and after a failed solve.
    """

    bias: float
    momentum: float
    interaction_force: float
    source: Literal["mhe", "kalman"]


@dataclass
class EstimateHistory:
    """Every estimate since the last reset, one row per update (arrays of shape (T,)).

    Attributes
    ----------
    time, z, zdot, force, bias, interaction_force : numpy.ndarray
        As in :class:`PogoXState` (s, m, m/s, N, m/s^2, N).
    contact : numpy.ndarray of bool
    source : numpy.ndarray of str
    solve_time : numpy.ndarray
        Wall time of the QP solve of each update (s; 0 for Kalman steps).
    """

    time: np.ndarray
    z: np.ndarray
    zdot: np.ndarray
    force: np.ndarray
    bias: np.ndarray
    interaction_force: np.ndarray
    contact: np.ndarray
    source: np.ndarray
    solve_time: np.ndarray


class PogoXEstimator:
    """MHE of PogoX's height, velocity, accelerometer bias and leg force.

    Implements the ``StateEstimator`` protocol of the PogoX closed loop:
    :meth:`update` takes the thrust applied since the last measurement and the
    new measurement and returns a :class:`PogoXState`.

    Parameters
    ----------
    robot, sim : RobotParams, SimulationParams, optional
        Model parameters (defaults if omitted); ``sim.dt`` is the window's step.
    tuning : MHETuning, optional
    solver : str
        Backend of the window QP (any of :func:`hybrid_deepc.backends.available_backends`).
    solver_wrapper : callable, optional
        Wraps the window QP's solver (see
        :class:`~hybrid_deepc.estimation.MovingHorizonEstimator`).
    keep_history : bool
        Keep every estimate for :meth:`history` (about 300 bytes an update);
        a closed loop passes False so its memory does not grow with the run.
    **settings
        Backend settings, on top of :data:`SOLVER_SETTINGS` for that backend.

    Attributes
    ----------
    name : str
        ``"mhe"``.
    window : MovingHorizonEstimator
        The generic estimator on the PogoX model (its window QP, bounds, ``P_inf``).
    failed_solves : int
        Updates whose QP failed (the Kalman fallback was reported instead).
    skipped_measurements : int
        Lost (NaN) height, velocity and accelerometer readings since the last reset,
        each skipped in the window and the arrival filter.
    rejected_readings : int
        Flight accelerometer readings rejected by the impact gate since the
        last reset (skipped the same way, not counted as lost).
    repeated_measurements : int
        Measurements whose time was that of the previous one (a link that
        delivered the same sample twice): the previous estimate is returned.
    missed_periods : int
        Control periods with no measurement (a gap of ``k`` periods between two
        measurement times counts ``k - 1``): the window steps through each with
        every channel missing and the thrust held.
    """

    name = "mhe"
    #: The last estimate (set by every :meth:`update` that estimates).
    _state: PogoXState

    def __init__(
        self,
        robot: RobotParams | None = None,
        sim: SimulationParams | None = None,
        tuning: MHETuning | None = None,
        solver: str = "osqp",
        solver_wrapper: Callable[[MPCSolver], MPCSolver] | None = None,
        keep_history: bool = True,
        **settings: Any,
    ) -> None:
        self.keep_history = keep_history
        self.robot = robot or RobotParams()
        self.sim = sim or SimulationParams()
        self.tuning = tuning or MHETuning()
        self.model = pogox_model(self.robot, self.sim, self.tuning)
        lower = np.full(4, -np.inf)
        lower[FORCE] = 0.0
        self.window = MovingHorizonEstimator(
            self.model.linear,
            self.tuning.window,
            self.model.Q,
            self.model.R,
            x0=np.zeros(4),
            lower=lower,
            solver=solver,
            solver_wrapper=solver_wrapper,
            **(SOLVER_SETTINGS.get(solver, {}) | settings),
        )
        self._y = np.empty(4)  # (z, zdot, accel_z - u / m_eff, 0 in flight / NaN in stance)
        self._rows: list[tuple[float, ...]] = []
        self._sources: list[str] = []
        self.reset()

    @property
    def solver(self) -> MPCSolver:
        """The window QP's solver (``solver_name``, ``form``, ``setup_calls``)."""
        return self.window.solver

    def reset(self) -> None:
        """Forget every measurement; the next :meth:`update` starts from its measurement."""
        self._started = False
        self.failed_solves = 0
        self.skipped_measurements = 0
        self.rejected_readings = 0
        self._in_row = 0
        self._bias = 0.0
        self.repeated_measurements = 0
        self.missed_periods = 0
        self._time = -np.inf
        self._stance = 0.0
        self._rows.clear()
        self._sources.clear()

    def _start(self, measurement: VerticalMeasurement) -> None:
        """Prior from the first measurement: its height and velocity, zero bias and force."""
        tuning, m_b = self.tuning, self.robot.body_mass
        z, zdot = measurement.z, measurement.zdot
        measured = (np.isfinite(z), np.isfinite(zdot))
        x0 = np.array([z if measured[0] else self.robot.z_nominal, 0.0, 0.0, 0.0])
        x0[P] = m_b * zdot if measured[1] else 0.0
        stds = np.array(
            [
                tuning.position_std if measured[0] else 1.0,
                m_b * (tuning.initial_velocity_std if measured[1] else 5.0),
                tuning.initial_bias_std,
                tuning.initial_force_std,
            ]
        )
        self.window.reset(x0, np.diag(stds**2))
        self._started = True

    def update(self, thrust: float | None, measurement: VerticalMeasurement) -> PogoXState:
        """Estimate at ``measurement`` after ``thrust`` was held since the previous one.

        Parameters
        ----------
        thrust : float or None
            Thrust applied over the last period (N), as applied (after any
            clipping). ``None`` for the first measurement after a reset: the
            estimator then starts from this measurement and takes the thrust
            held at it as 0 (the plant's state after ``reset``).
        measurement : VerticalMeasurement
            NaN in ``z``, ``zdot`` or ``accel_z`` is a lost reading: skipped and counted.

        Returns
        -------
        PogoXState

        Raises
        ------
        PogoXError
            If ``thrust`` is None after the first measurement, or not finite.
        """
        if thrust is None:
            if self._started:
                raise PogoXError("the thrust applied is required after the first measurement")
            self._start(measurement)
            applied = 0.0
        else:
            applied = float(thrust)
            if not np.isfinite(applied):
                raise PogoXError(f"thrust must be finite, got {thrust}")
            if not self._started:
                raise PogoXError("the first measurement after a reset takes thrust=None")
            periods = round((measurement.time - self._time) / self.sim.dt)
            if periods < 1:
                self.repeated_measurements += 1
                if self.keep_history:
                    self._rows.append(self._rows[-1])
                    self._sources.append(self._sources[-1])
                return self._state
            self._step_missed_periods(applied, periods - 1)
        self._time = measurement.time
        stance = 1.0 if measurement.contact else 0.0
        self._stance = stance
        y = self._measurement_vector(applied, measurement)
        split = None if thrust is None else (applied * (1.0 - stance), applied * stance)
        result = self.window.update(split, y)
        self.failed_solves += int(result.source == "kalman" and result.status != SolveStatus.SOLVED)
        self._bias = float(result.x[BIAS])
        state = self._state_of(result.x, applied, measurement, result.source)
        if self.keep_history:
            self._rows.append(
                (
                    state.time,
                    state.z,
                    state.zdot,
                    state.force,
                    state.bias,
                    state.interaction_force,
                    stance,
                    result.solve_time,
                )
            )
            self._sources.append(result.source)
        self._state = state
        return state

    def _step_missed_periods(self, applied: float, missed: int) -> None:
        """Step the window through ``missed`` periods without a measurement, thrust held."""
        for _ in range(missed):
            self.window.update((applied * (1.0 - self._stance), applied * self._stance), _MISSING)
            self.missed_periods += 1

    def _measurement_vector(self, applied: float, measurement: VerticalMeasurement) -> np.ndarray:
        """``(z, zdot, accel_z - u / m_eff, 0 in flight)``, lost and impact readings NaN."""
        robot = self.robot
        stance = self._stance
        m_eff = robot.body_mass if measurement.contact else robot.mass
        y = self._y
        y[:] = (
            measurement.z,
            measurement.zdot,
            measurement.accel_z - applied / m_eff,
            np.nan if stance else 0.0,
        )
        self.skipped_measurements += int(np.isnan(y[:3]).sum())
        if (
            not stance
            and abs(robot.body_mass * (y[ACCEL] - self._bias)) > self.tuning.impact_gate
            and self._in_row < MAX_REJECTIONS_IN_ROW
        ):
            y[ACCEL] = np.nan
            self.rejected_readings += 1
            self._in_row += 1
        else:
            self._in_row = 0
        return y

    def _state_of(
        self,
        x: np.ndarray,
        applied: float,
        measurement: VerticalMeasurement,
        source: Literal["mhe", "kalman"],
    ) -> PogoXState:
        """The reported state of the estimate ``x`` (leg force with the foot's load in flight)."""
        robot = self.robot
        force = x[FORCE] - (1.0 - self._stance) * robot.foot_mass / robot.mass * applied
        return PogoXState(
            time=measurement.time,
            z=float(x[Z]),
            zdot=float(x[P] / robot.body_mass),
            force=float(force),
            contact=bool(measurement.contact),
            bias=float(x[BIAS]),
            momentum=float(x[P]),
            interaction_force=float(x[FORCE]),
            source=source,
        )

    def history(self) -> EstimateHistory:
        """Every estimate since the last reset, as arrays (one row per update).

        Raises
        ------
        PogoXError
            If the estimator was made with ``keep_history=False``.
        """
        if not self.keep_history:
            raise PogoXError("this PogoXEstimator keeps no history (keep_history=False)")
        table = np.array(self._rows, dtype=float).reshape(-1, 8).T
        return EstimateHistory(
            time=table[0],
            z=table[1],
            zdot=table[2],
            force=table[3],
            bias=table[4],
            interaction_force=table[5],
            contact=table[6].astype(bool),
            source=np.array(self._sources, dtype=str),
            solve_time=table[7],
        )
