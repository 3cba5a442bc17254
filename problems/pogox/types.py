"""Types shared by the PogoX sub-packages: the error, the hop tracked, the estimated state, a step.

* :class:`PogoXError`: bad PogoX input (every PogoX error derives from it);
* :class:`TrackedHop`: a periodic hop the controllers track (a DAMP plan or
  a recorded hop, :mod:`problems.pogox.control.reference`);
* :class:`EstimatedState`: what an estimator gives a controller at one step;
* :class:`ControlStep`: what a controller returns at one step;
* :class:`VerticalMeasurement`: the robot's sensors at one step, read from a
  plant's :class:`~hybrid_deepc.plants.base.Measurement` by :meth:`VerticalMeasurement.of`;
* :class:`StateEstimator`, :class:`Controller`, :data:`TruthSource`,
  :class:`Adaptation` and :data:`ApexHook`: what the closed loop
  (:mod:`problems.pogox.control.loop`) drives, with a
  :class:`~hybrid_deepc.plants.base.SteppedPlant`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from hybrid_deepc.errors import HybridDeepcError
from hybrid_deepc.plants.base import GroundTruth, Measurement

if TYPE_CHECKING:
    from problems.pogox.control.schedule import HopClock, SequenceType

#: A JSON-ready record of mixed values by name (a run's metrics, a row of a
#: study's table): each key has its own type, as the record's docstring says.
Record = dict[str, Any]


class PogoXError(HybridDeepcError, ValueError):
    """Bad PogoX input: unknown terrain or parameter, malformed or incomplete dataset."""


@dataclass(frozen=True)
class VerticalMeasurement:
    """What PogoX's sensors report at one control step.

    Attributes
    ----------
    time : float
        Time of the measurement (s).
    z : float
        Height of the body's centre of mass above the nominal ground (m, world z-up).
    zdot : float
        Vertical velocity of the body (m/s).
    contact : bool
        Foot contact switch.
    leg_compression : float
        Compression of the leg spring, ``L_max - leg length`` (m, >= 0 when compressed).
    accel_z : float
        IMU-like specific force along the world z axis (m/s^2): ``zddot + g``,
        so it reads about +9.81 at rest (plus the sensor's bias and noise).
    attitude : tuple of float
        Body attitude quaternion ``(w, x, y, z)``; identity for the 1-D robot.
    range_m : float or None
        Downward range sensor reading (m); None without one or out of its range.

    A reading a sensor lost (a dropout) is NaN in ``z``, ``zdot`` or ``accel_z``.
    """

    time: float
    z: float
    zdot: float
    contact: bool
    leg_compression: float
    accel_z: float
    attitude: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    range_m: float | None = None

    @classmethod
    def of(cls, measurement: Measurement) -> VerticalMeasurement:
        """The vertical channels of a plant's measurement (``VERTICAL_CHANNELS``).

        See :data:`hybrid_deepc.plants.base.VERTICAL_CHANNELS`; ``contact``
        becomes a bool, a NaN ``range_m`` (or none) None.

        Raises
        ------
        PlantError
            If the measurement lacks one of the channels (``range_m`` may be absent).
        """
        w, x, y, z = (float(value) for value in measurement.vector("attitude"))
        range_m = measurement.channels.get("range_m", np.nan)
        return cls(
            time=measurement.time,
            z=measurement.scalar("z"),
            zdot=measurement.scalar("zdot"),
            contact=bool(measurement.scalar("contact")),
            leg_compression=measurement.scalar("leg_compression"),
            accel_z=measurement.scalar("accel_z"),
            attitude=(w, x, y, z),
            range_m=None if np.isnan(range_m) else float(range_m),
        )


class TrackedHop(Protocol):
    """A periodic hop plan, times in seconds from the apex."""

    @property
    def period(self) -> float:
        """Duration of one hop, apex to apex (s)."""
        ...

    @property
    def touchdown_time(self) -> float:
        """Time of the touchdown after the apex (s)."""
        ...

    @property
    def liftoff_time(self) -> float:
        """Time of the liftoff after the apex (s)."""
        ...

    def state_at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Height (m) and velocity (m/s) at cycle times ``times`` (s), linearly interpolated."""
        ...

    def thrust_at(self, times: np.ndarray) -> np.ndarray:
        """The hop's thrust (N) at cycle times ``times`` (s), linearly interpolated."""
        ...


@dataclass(frozen=True)
class EstimatedState:
    """The controller's view of the robot at one step.

    Attributes
    ----------
    time : float
        Time of the underlying measurement (s).
    z, zdot : float
        Height (m) and vertical velocity (m/s).
    force : float
        Leg force on the body (N), for the history window.
    contact : bool
        Measured foot contact.
    """

    time: float
    z: float
    zdot: float
    force: float
    contact: bool


@dataclass(frozen=True)
class ControlStep:
    """One controller step.

    Attributes
    ----------
    thrust : float
        Applied thrust (N).
    z_ref, zdot_ref : float
        Reference at the current step (m, m/s).
    sequence : SequenceType or None
        Contact-sequence type of the horizon (None for controllers without one).
    status : str
        Solver status (``"solved"``, a failure status, or ``"n/a"``).
    fallback : bool
        True when the thrust came from the documented fallback.
    solve_time : float
        Wall time of the QP step (s): parameter update, solve, unpacking.
    force_plan : numpy.ndarray or None
        The leg force (N) the controller's ground model predicts for the steps
        ``0 .. N-1`` of its horizon, shape ``(N,)``, NaN where its schedule is
        in flight; None for controllers without a model and on fallback steps.
    """

    thrust: float
    z_ref: float
    zdot_ref: float
    sequence: SequenceType | None
    status: str
    fallback: bool
    solve_time: float
    force_plan: np.ndarray | None = None


class Controller(Protocol):
    """What the closed loop needs from a controller."""

    name: str

    @property
    def fallbacks(self) -> int:
        """Steps so far whose solve failed and fell back (0 for a controller that cannot)."""
        ...

    def step(self, state: EstimatedState, clock: HopClock) -> ControlStep:
        """Thrust for the current state at the clock's plan time."""
        ...


class StateEstimator(Protocol):
    """Turns measurements (and the applied thrust) into the controller's state."""

    @property
    def name(self) -> str:
        """Name of the estimator (in logs and metrics)."""
        ...

    def update(self, thrust: float | None, measurement: VerticalMeasurement) -> EstimatedState:
        """Estimate after ``thrust`` (N) was applied and ``measurement`` arrived."""
        ...


class Adaptation(Protocol):
    """A controller's online model adaptation, driven by the closed loop.

    The loop feeds it every step's estimate (after the controller's step) and
    lets it refresh the controller's model at each apex, off the real-time step.
    """

    def add_sample(self, state: EstimatedState) -> None:
        """Take the newest estimate (a sample of the contact's deformation, rate and force)."""
        ...

    def refresh(self) -> None:
        """Refresh the controller's model from the samples taken, if the guards allow."""
        ...

    def new_reference(self) -> TrackedHop | None:
        """A new plan to track from this apex on (a re-plan), or None; asked after :meth:`refresh`.

        The adaptation has given it to its controller already; the loop
        restarts its hop clock on it.
        """
        ...

    def report(self) -> dict[str, object]:
        """JSON-ready counts of the adaptation (samples taken and rejected, refreshes made)."""
        ...


#: Called by the closed loop at each apex with the cycle it starts (1, 2, ...).
ApexHook = Callable[[int], None]


#: Where the run's ground truth comes from: called once per step, before the command.
TruthSource = Callable[[], GroundTruth]
