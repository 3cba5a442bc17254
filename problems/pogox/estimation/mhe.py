"""Moving horizon estimation of the PogoX state and leg force (thesis section 3.3).

The robot is upright and moves vertically only, so the thesis's time-varying
momentum and IMU dynamics are linear with a known orientation. State, per
control period ``dt`` (200 Hz)::

    x = (z, p, b, F)     height (m), body momentum p = m_b zdot (kg m/s),
                         accelerometer bias (m/s^2), interaction force (N)

(In 1-D with a known mass the thesis's separate velocity and momentum are one
state: ``zdot = p / m_b``.) Dynamics, thrust ``u`` (N) held over each period::

    zdot = p / m_b
    pdot = (m_b / m_eff) u + F - m_b g + w_p      momentum dynamics
    b_{k+1} = b_k + w_b                            IMU bias: slow random walk
    F_{k+1} = F_k + w_F                            force: fast random walk

with ``m_eff = m_b`` (body mass) in stance and ``m_eff = M`` (body + foot) in
flight: in flight the leg carries the foot, so the body feels only
``(m_b / M) u``. The contact switch of the measurement selects ``m_eff``;
this is the time-varying part of ``B_k``, written for the generic
(time-invariant) estimator as a split input ``(u (1 - c), u c)`` with the
contact flag ``c`` of the newest measurement. ``F`` is then the leg force on
the body in stance and 0 in flight, the force of the data-augmented
dynamics, and ``F >= 0`` is a state bound. The leg force itself, which also
carries the foot's inertial load ``-(m_f / M) u`` in flight, is reported as
:attr:`PogoXState.force`.

Discretisation, exact for a thrust held over the period (zero-order hold)
and a force that is linear between samples (first-order hold: the leg force
is continuous): ``A``, ``B`` and the gravity offset from ``expm``; the force
increment ``w_F`` also moves the momentum by ``dt w_F / 2`` and the height by
``dt^2 w_F / (6 m_b)`` within the period, so ``Q = q_F dt g g'`` with
``g = (dt^2 / (6 m_b), dt / 2, 0, 1)``, plus the white momentum noise
``q_p`` integrated exactly (Van Loan) and ``q_b dt`` on the bias.

Measurements, with the newest measurement's contact ``c`` and the thrust
``u`` held since the previous one (it is still applied when the sensors are
read)::

    z_meas                  = z + v_z                    (motion capture)
    zdot_meas               = p / m_b + v_v              (motion capture)
    accel_z - u / m_eff     = F / m_b + b + v_a          (accelerometer)
    0                       = F + v_c     in flight only (contact switch open)

The accelerometer reads ``zddot + g`` (``Measurement.accel_z``); its known
thrust part is moved to the left-hand side. The open contact switch is a
measurement too: no interaction force in flight (up to the foot's ring-down
after liftoff, hence soft, ``v_c`` of 0.5 N); it separates the force from the
bias, so the bias converges within the first flight. In stance that channel
is absent. A NaN sensor channel is skipped by the generic estimator (its
residual is switched off in the window, the Kalman arrival filter ignores it)
and counted in :attr:`PogoXEstimator.skipped_measurements`; the estimate
coasts on the model and the other channels.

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

Tuning (:class:`MHETuning`): the measurement standard deviations are the
sensors' (1 mm, 1 cm/s, 0.2 m/s^2 for :data:`SENSOR_NOISE`). The force random walk,
28 N per period, lets the estimate follow a stance that rises to 60 N within
about 10 periods; larger values only add noise because the accelerometer
measures ``F`` directly. The bias walk ``0.01 m/s^2/sqrt(s)`` is about three
times the sensor's. The momentum noise ``sqrt(q_p) = 0.1 N/sqrt(s)`` absorbs
what the model leaves out: the foot hitting the leg stop just after liftoff
(a momentum change of a few cm/s within milliseconds, between accelerometer
samples) and the contact flag's timing (``m_eff`` switches at the sample where
the switch changes). Smaller values let those events bias the estimates
(``0.03`` on noiseless sensors: bias error up to 0.043 instead of 0.015 m/s^2),
larger ones follow the height noise (``0.3`` with :data:`SENSOR_NOISE`:
velocity RMSE 2.5 instead of 1.5 cm/s). The window length matters little
(10, 15 and 20 give the same errors within 0.001 N, 0.001 mm and 0.001 m/s^2
on the ``pogox estimate`` run): the arrival cost carries the older data, so
the default is the shortest, fastest of these.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import scipy.linalg

from hybrid_deepc.backends import SolveStatus
from hybrid_deepc.control import MPCSolver
from hybrid_deepc.estimation import LinearModel, MovingHorizonEstimator
from hybrid_deepc.plants.base import Measurement
from hybrid_deepc.plants.mujoco import MeasurementNoise
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.types import PogoXError

#: Realistic sensors of a small flying-hopping robot: motion capture with 1 mm
#: and 1 cm/s white noise, a MEMS accelerometer with 0.2 m/s^2 white noise
#: (vibration included), an uncalibrated bias of 0.3 m/s^2 walking at
#: 3e-3 m/s^2/sqrt(s), and 1 % of the readings of each channel lost (NaN).
SENSOR_NOISE = MeasurementNoise(
    position=1e-3,
    velocity=1e-2,
    acceleration=0.2,
    accel_bias=0.3,
    accel_bias_walk=3e-3,
    dropout=0.01,
)

#: The measurement vector of a period without a measurement: every channel missing.
_MISSING = np.full(4, np.nan)

#: Consecutive flight accelerometer readings the impact gate may reject (an
#: impact spans one sample; more in a row means the bias estimate is off).
MAX_REJECTIONS_IN_ROW = 3

#: Default backend settings for the window QP, overridden by the caller's. OSQP:
#: in the whitened window a smaller initial step ``rho = 0.01`` (default 0.1)
#: converges in 25-30 iterations instead of 35-40, checking termination every
#: 10 iterations (not 25) stops soon after, and adapting rho at a fixed
#: interval of 50 keeps these short solves from refactorising. The estimates
#: agree with DAQP's (an exact active-set solver) within 0.003 N and 0.001 mm.
SOLVER_SETTINGS: dict[str, dict[str, Any]] = {
    "osqp": {"rho": 0.01, "check_termination": 10, "adaptive_rho_interval": 50},
}

#: Index of each state in the estimator's state vector.
Z, P, BIAS, FORCE = range(4)
#: Index of the accelerometer channel in the measurement vector.
ACCEL = 2


@dataclass(frozen=True)
class MHETuning:
    """Window, noise model and prior of the PogoX estimator (see the module docstring).

    Attributes
    ----------
    window : int
        Measurements in the sliding window (200 Hz samples).
    position_std : float
        Motion-capture height noise (m).
    velocity_std : float
        Motion-capture velocity noise (m/s).
    accel_std : float
        Accelerometer noise (m/s^2).
    flight_force_std : float
        Standard deviation of the interaction force when the contact switch is open (N).
    momentum_rate : float
        ``sqrt(q_p)``: unmodelled momentum change, white force noise (N / sqrt(s)).
    bias_rate : float
        ``sqrt(q_b)``: bias random walk (m/s^2 / sqrt(s)).
    force_step : float
        Standard deviation of the force random walk per period (N).
    impact_gate : float
        Implied interaction force (N) above which a flight accelerometer
        reading is rejected as a leg-stop impact (see the module docstring).
    initial_bias_std : float
        Prior standard deviation of the bias (m/s^2).
    initial_velocity_std : float
        Prior standard deviation of the velocity (m/s) around the measured one.
    initial_force_std : float
        Prior standard deviation of the force (N) around 0.
    """

    window: int = 10
    position_std: float = 1e-3
    velocity_std: float = 1e-2
    accel_std: float = 0.2
    flight_force_std: float = 0.5
    momentum_rate: float = 0.1
    bias_rate: float = 0.01
    force_step: float = 28.0
    impact_gate: float = 5.0
    initial_bias_std: float = 0.5
    initial_velocity_std: float = 0.1
    initial_force_std: float = 5.0

    def __post_init__(self) -> None:
        if not isinstance(self.window, int) or self.window < 2:
            raise PogoXError(f"MHE window must be an integer >= 2, got {self.window!r}")
        for name in (
            "position_std",
            "velocity_std",
            "accel_std",
            "flight_force_std",
            "momentum_rate",
            "bias_rate",
            "force_step",
            "impact_gate",
            "initial_bias_std",
            "initial_velocity_std",
            "initial_force_std",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise PogoXError(f"MHE tuning {name} must be a positive number, got {value}")


@dataclass(frozen=True)
class PogoXModel:
    """The discretised estimation model and its covariances.

    Attributes
    ----------
    linear : LinearModel
        ``A`` (4, 4), ``B`` (4, 2) for the inputs ``(u (1 - c), u c)``, ``H`` (4, 4)
        for the measurements ``(z, zdot, accel_z - u / m_eff, 0 in flight)``, ``d`` (4,)
        gravity.
    Q : numpy.ndarray, shape (4, 4)
        Process noise covariance per period.
    R : numpy.ndarray, shape (4, 4)
        Measurement noise covariance (diagonal).
    """

    linear: LinearModel
    Q: np.ndarray
    R: np.ndarray


def pogox_model(robot: RobotParams, sim: SimulationParams, tuning: MHETuning) -> PogoXModel:
    """The discretised model at ``sim.dt``; see the module docstring."""
    m_b, M, dt = robot.body_mass, robot.mass, sim.dt
    A_c = np.zeros((4, 4))
    A_c[Z, P] = 1.0 / m_b
    A_c[P, FORCE] = 1.0
    B_c = np.zeros((4, 3))  # inputs u (1 - c), u c and the constant 1 (gravity)
    B_c[P] = (m_b / M, 1.0, -m_b * sim.gravity)
    augmented = np.zeros((7, 7))
    augmented[:4, :4], augmented[:4, 4:] = A_c, B_c
    discrete = scipy.linalg.expm(augmented * dt)
    A, B, d = discrete[:4, :4], discrete[:4, 4:6], discrete[:4, 6]
    # white momentum noise integrated over the period (Van Loan, on the (z, p) block)
    kinematics = A_c[:2, :2]
    van_loan = np.zeros((4, 4))
    van_loan[:2, :2], van_loan[2:, 2:] = -kinematics, kinematics.T
    van_loan[1, 3] = tuning.momentum_rate**2
    blocks = scipy.linalg.expm(van_loan * dt)
    Q = np.zeros((4, 4))
    Q[:2, :2] = blocks[2:, 2:].T @ blocks[:2, 2:]
    Q[BIAS, BIAS] = tuning.bias_rate**2 * dt
    ramp = np.array([dt**2 / (6.0 * m_b), dt / 2.0, 0.0, 1.0])  # first-order-hold force step
    Q += tuning.force_step**2 * np.outer(ramp, ramp)
    H = np.zeros((4, 4))
    H[0, Z] = 1.0
    H[1, P] = 1.0 / m_b
    H[2, BIAS], H[2, FORCE] = 1.0, 1.0 / m_b
    H[3, FORCE] = 1.0
    stds = (tuning.position_std, tuning.velocity_std, tuning.accel_std, tuning.flight_force_std)
    R = np.diag(stds) ** 2
    return PogoXModel(LinearModel(A, B, H, d), 0.5 * (Q + Q.T), R)


@dataclass(frozen=True)
class PogoXState:
    """The estimate at one measurement (the state the PogoX controllers read).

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

    time: float
    z: float
    zdot: float
    force: float
    contact: bool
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
    **settings
        Backend settings, on top of :data:`SOLVER_SETTINGS` for that backend.

    Attributes
    ----------
    name : str
        ``"mhe"``.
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

    def __init__(
        self,
        robot: RobotParams | None = None,
        sim: SimulationParams | None = None,
        tuning: MHETuning | None = None,
        solver: str = "osqp",
        **settings: Any,
    ) -> None:
        self.robot = robot or RobotParams()
        self.sim = sim or SimulationParams()
        self.tuning = tuning or MHETuning()
        self.model = pogox_model(self.robot, self.sim, self.tuning)
        lower = np.full(4, -np.inf)
        lower[FORCE] = 0.0
        self._mhe = MovingHorizonEstimator(
            self.model.linear,
            self.tuning.window,
            self.model.Q,
            self.model.R,
            x0=np.zeros(4),
            lower=lower,
            solver=solver,
            **(SOLVER_SETTINGS.get(solver, {}) | settings),
        )
        self._y = np.empty(4)  # (z, zdot, accel_z - u / m_eff, 0 in flight / NaN in stance)
        self._rows: list[tuple[float, ...]] = []
        self._sources: list[str] = []
        self.reset()

    @property
    def solver(self) -> MPCSolver:
        """The window QP's solver (``solver_name``, ``form``, ``setup_calls``)."""
        return self._mhe.solver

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

    def _start(self, measurement: Measurement) -> None:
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
        self._mhe.reset(x0, np.diag(stds**2))
        self._started = True

    def update(self, thrust: float | None, measurement: Measurement) -> PogoXState:
        """Estimate at ``measurement`` after ``thrust`` was held since the previous one.

        Parameters
        ----------
        thrust : float or None
            Thrust applied over the last period (N), as applied (after any
            clipping). ``None`` for the first measurement after a reset: the
            estimator then starts from this measurement and takes the thrust
            held at it as 0 (the plant's state after ``reset``).
        measurement : Measurement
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
                self._rows.append(self._rows[-1])
                self._sources.append(self._sources[-1])
                return self._state
            for _ in range(periods - 1):
                self._mhe.update((applied * (1.0 - self._stance), applied * self._stance), _MISSING)
                self.missed_periods += 1
        self._time = measurement.time
        robot = self.robot
        stance = 1.0 if measurement.contact else 0.0
        self._stance = stance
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
        split = None if thrust is None else (applied * (1.0 - stance), applied * stance)
        result = self._mhe.update(split, y)
        self.failed_solves += int(result.source == "kalman" and result.status != SolveStatus.SOLVED)
        x = result.x
        self._bias = float(x[BIAS])
        force = x[FORCE] - (1.0 - stance) * robot.foot_mass / robot.mass * applied
        state = PogoXState(
            time=measurement.time,
            z=float(x[Z]),
            zdot=float(x[P] / robot.body_mass),
            force=float(force),
            contact=bool(measurement.contact),
            bias=float(x[BIAS]),
            momentum=float(x[P]),
            interaction_force=float(x[FORCE]),
            source=result.source,
        )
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

    def history(self) -> EstimateHistory:
        """Every estimate since the last reset, as arrays (one row per update)."""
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
