"""Contact sequences for the hybrid MPC and the event-based hop clock (thesis 3.4.2, 3.5).

A periodic hop plan (apex -> descent -> touchdown -> ground -> liftoff ->
ascent -> apex) has period ``T`` with touchdown at ``t_td`` and liftoff at
``t_lo`` (cycle time measured from the apex). The :class:`HopClock` tracks the
time within the cycle and re-synchronises it at measured contact events
(touchdown sets it to ``t_td``, liftoff to ``t_lo``), as the thesis's
event-based contact detection does.

:func:`contact_schedule` builds the per-step mode schedule of a horizon from
the measured contact and the plan's next event. Because the horizon is
shorter than every phase, it is one of the four contact-sequence types:
ground, ground to flight, flight, flight to ground.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from problems.pogox.types import PogoXError

if TYPE_CHECKING:
    from problems.pogox.types import TrackedHop

FLIGHT, GROUND = 0, 1
MODES = ("flight", "ground")


class SequenceType(enum.Enum):
    """The four contact-sequence types of a DAPC horizon."""

    GROUND = "ground"
    GROUND_TO_FLIGHT = "ground-to-flight"
    FLIGHT = "flight"
    FLIGHT_TO_GROUND = "flight-to-ground"


def sequence_type(codes: np.ndarray) -> SequenceType:
    """Classify an encoded schedule (``0`` flight, ``1`` ground) into one of the four types."""
    first, last = codes[0], codes[-1]
    if first == GROUND:
        return SequenceType.GROUND if last == GROUND else SequenceType.GROUND_TO_FLIGHT
    return SequenceType.FLIGHT if last == FLIGHT else SequenceType.FLIGHT_TO_GROUND


def contact_schedule(in_contact: bool, steps_to_event: int, horizon: int) -> np.ndarray:
    """Encoded schedule (``0`` flight, ``1`` ground), shape ``(horizon,)``.

    Parameters
    ----------
    in_contact : bool
        Measured contact at the current step (the schedule's first mode).
    steps_to_event : int
        Steps until the plan's next contact event (liftoff when in contact,
        touchdown when in flight); the mode switches at that step. Values
        below 1 mean the event is overdue: the current mode is kept for one
        step, then the schedule switches (the measurement decides the rest).
    horizon : int
    """
    if horizon < 1:
        raise PogoXError(f"horizon must be positive, got {horizon}")
    first = GROUND if in_contact else FLIGHT
    switch = int(np.clip(steps_to_event, 1, horizon))
    codes = np.full(horizon, 1 - first, dtype=np.int64)
    codes[:switch] = first
    return codes


def check_hop_timing(touchdown_time: float, liftoff_time: float, period: float) -> None:
    """Raise :class:`PogoXError` unless ``0 < touchdown < liftoff < period`` (s)."""
    if not 0.0 < touchdown_time < liftoff_time < period:
        raise PogoXError(
            "hop plan timing must satisfy 0 < touchdown < liftoff < period, got "
            f"{touchdown_time}, {liftoff_time}, {period}"
        )


def plan_apex(reference: TrackedHop) -> float:
    """The plan's apex height (m): its height at cycle time 0."""
    z, _ = reference.state_at(np.array([0.0]))
    return float(z[0])


def event_lag(event_height: float, z: float, zdot: float, dt: float) -> float:
    """Time (s) since the body passed the plan's height at a contact event, in ``[0, dt]``.

    The contact switch is sampled every ``dt``, so an event is seen up to one
    period late; the body's height past the plan's touchdown (or liftoff)
    height, divided by its velocity, estimates by how much. The clock then
    resumes the plan from the plan time that matches where the body is.
    """
    if abs(zdot) < 1e-3:
        return 0.0
    return float(np.clip((z - event_height) / zdot, 0.0, dt))


@dataclass
class HopClock:
    """Time within the hop cycle, re-synchronised at contact events.

    Parameters
    ----------
    period : float
        Plan period ``T`` (s).
    touchdown_time, liftoff_time : float
        Cycle times of the plan's touchdown and liftoff (s),
        ``0 < touchdown_time < liftoff_time < period``.
    dt : float
        Control period (s).
    """

    period: float
    touchdown_time: float
    liftoff_time: float
    dt: float
    time: float = 0.0
    in_contact: bool = False
    touchdowns: int = 0
    liftoffs: int = 0

    def __post_init__(self) -> None:
        check_hop_timing(self.touchdown_time, self.liftoff_time, self.period)

    def reset(self, cycle_time: float, in_contact: bool) -> None:
        """Start at ``cycle_time`` (s) with the given contact state."""
        self.time = float(cycle_time) % self.period
        self.in_contact = bool(in_contact)

    def retime(self, reference: TrackedHop) -> None:
        """Follow the plan ``reference`` from its apex (cycle time 0) on; the counts go on.

        Called at an apex, in flight, when the plan tracked is swapped.
        """
        check_hop_timing(reference.touchdown_time, reference.liftoff_time, reference.period)
        self.period = reference.period
        self.touchdown_time = reference.touchdown_time
        self.liftoff_time = reference.liftoff_time
        self.time = 0.0

    def advance(self, in_contact: bool, lag: float = 0.0) -> str | None:
        """Move one control period on and process the measured contact.

        Parameters
        ----------
        in_contact : bool
            Measured contact at the new step.
        lag : float
            When this step detects an event, how long ago (s, in ``[0, dt]``)
            it happened: the contact switch is sampled, so an event is seen up
            to one period late (see :func:`event_lag`).

        Returns
        -------
        str or None
            ``"touchdown"`` or ``"liftoff"`` when an event was detected at this step.
        """
        event = None
        lag = float(np.clip(lag, 0.0, self.dt))
        if in_contact and not self.in_contact:
            self.time, event = self.touchdown_time + lag, "touchdown"
            self.touchdowns += 1
        elif not in_contact and self.in_contact:
            self.time, event = self.liftoff_time + lag, "liftoff"
            self.liftoffs += 1
        else:
            self.time = (self.time + self.dt) % self.period
        self.in_contact = bool(in_contact)
        return event

    def steps_to_event(self) -> int:
        """Steps until the plan's next contact event for the current contact state."""
        target = self.liftoff_time if self.in_contact else self.touchdown_time
        remaining = (target - self.time) % self.period
        if self.in_contact and self.time > self.liftoff_time:
            remaining = 0.0  # liftoff overdue: the plan says we should be flying
        if not self.in_contact and self.touchdown_time < self.time < self.liftoff_time:
            remaining = 0.0  # touchdown overdue
        return round(remaining / self.dt)

    def schedule(self, horizon: int) -> np.ndarray:
        """The encoded contact schedule of the next ``horizon`` steps."""
        return contact_schedule(self.in_contact, self.steps_to_event(), horizon)

    def horizon_times(self, horizon: int) -> np.ndarray:
        """Cycle times (s) of the steps ``0 .. horizon`` from now, shape ``(horizon + 1,)``."""
        return (self.time + self.dt * np.arange(horizon + 1)) % self.period
