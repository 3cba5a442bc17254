"""Types shared by the PogoX sub-packages: the error, the hop tracked, the estimated state, a step.

* :class:`PogoXError`: bad PogoX input (every PogoX error derives from it);
* :class:`TrackedHop`: a periodic hop the controllers track (a DAMP plan or
  a recorded hop, :mod:`problems.pogox.control.reference`);
* :class:`EstimatedState`: what an estimator gives a controller at one step;
* :class:`ControlStep`: what a controller returns at one step;
* :class:`StateEstimator`, :class:`Controller`, :class:`ControlledPlant` and
  :data:`TruthSource`, :class:`Adaptation` and :data:`ApexHook`: what the closed loop
  (:mod:`problems.pogox.control.loop`) drives.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from hybrid_deepc.errors import HybridDeepcError
from hybrid_deepc.plants.base import GroundTruth, Measurement

if TYPE_CHECKING:
    from problems.pogox.control.schedule import HopClock, SequenceType


class PogoXError(HybridDeepcError, ValueError):
    """Bad PogoX input: unknown terrain or parameter, malformed or incomplete dataset."""


class TrackedHop(Protocol):
    """A periodic hop plan, times in seconds from the apex."""

    @property
    def period(self) -> float: ...

    @property
    def touchdown_time(self) -> float: ...

    @property
    def liftoff_time(self) -> float: ...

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
    fallbacks: int

    def step(self, state: EstimatedState, clock: HopClock) -> ControlStep:
        """Thrust for the current state at the clock's plan time."""
        ...


class StateEstimator(Protocol):
    """Turns measurements (and the applied thrust) into the controller's state."""

    name: str

    def update(self, thrust: float | None, measurement: Measurement) -> EstimatedState:
        """Estimate after ``thrust`` (N) was applied and ``measurement`` arrived."""
        ...


class ControlledPlant(Protocol):
    """What the closed loop drives: the stepping half of the Plant protocol."""

    dt: float

    def reset(self, z0: float | None = None, seed: int | None = None) -> Measurement: ...

    def step(self, u: float) -> None: ...

    def observe(self) -> Measurement: ...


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
