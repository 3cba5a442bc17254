"""The estimation model of PogoX: state, dynamics, measurements and tuning (thesis 3.3).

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
:attr:`~problems.pogox.estimation.mhe.PogoXState.force`.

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
and counted in
:attr:`~problems.pogox.estimation.mhe.PogoXEstimator.skipped_measurements`; the estimate
coasts on the model and the other channels.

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

import numpy as np
import scipy.linalg

from hybrid_deepc.estimation import LinearModel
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
