"""The receive thread: sorts what arrives from the link and keeps the newest telemetry.

Every message is either

- *bad data*: bytes that are not MAVLink (``BAD_DATA``) or an id the common
  dialect does not know (``UNKNOWN_<id>``);
- *foreign*: a valid message from another system or component than the
  autopilot (a ground station, a second vehicle, a spoofer, our own echo);
- *invalid*: telemetry from the autopilot with NaN/inf in a field we use,
  or stamped implausibly far ahead: its timestamp ran ahead of the time since
  the newest kept sample of its type arrived by more than
  :data:`MAX_CLOCK_LEAD_S` (a corrupted packet that passed the checksum would
  otherwise make every later sample look stale);
- *stale*: telemetry from the autopilot whose own timestamp (``time_boot_ms``
  or ``time_usec``) is not newer than the newest sample of its type already
  kept: a duplicate or a sample that arrived out of order;
- *unexpected*: a valid message from the autopilot we have no use for, or
  one from a possible autopilot before an autopilot was chosen;
- used: the autopilot's HEARTBEAT, COMMAND_ACK and monitored telemetry.

Every valid message from the autopilot (stale and unexpected ones included)
tells the link monitor that the link is alive; only used ones refresh their
message's age. Nothing that arrives can make the thread raise; all but the
used messages are only counted.

Choosing the autopilot: a *candidate* is a HEARTBEAT from component
``target_component`` with ``autopilot`` MAV_AUTOPILOT_PX4 and a vehicle
``type`` (not a ground station, companion, gimbal, camera, ...), from system
``target_system`` when one is named. The first candidate becomes the target at
once (so that commands can go out); every candidate and every other autopilot
seen is remembered, so that the adapter can refuse a link with several
(:attr:`TelemetryReceiver.candidates`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hybrid_deepc.plants.px4.commands import CommandClient
from hybrid_deepc.plants.px4.link import MavlinkLink, mavlink2
from hybrid_deepc.plants.px4.modes import Px4Mode
from hybrid_deepc.plants.px4.monitor import LinkMonitor
from hybrid_deepc.plants.px4.telemetry import USED_FIELDS, sample_stamp, usable

logger = logging.getLogger(__name__)

#: How long one receive waits for data (s); bounds how fast the thread notices stop().
POLL_S = 0.02

#: How far a sample's timestamp may run ahead of the local clock since the previous one (s).
MAX_CLOCK_LEAD_S = 1.0

#: MAV_TYPEs that are not vehicles: their HEARTBEAT never makes a candidate autopilot.
NOT_VEHICLES = frozenset(
    getattr(mavlink2, name)
    for name in (
        "MAV_TYPE_GCS",
        "MAV_TYPE_ONBOARD_CONTROLLER",
        "MAV_TYPE_GIMBAL",
        "MAV_TYPE_CAMERA",
        "MAV_TYPE_ADSB",
        "MAV_TYPE_ANTENNA_TRACKER",
        "MAV_TYPE_CHARGING_STATION",
        "MAV_TYPE_FLARM",
        "MAV_TYPE_SERVO",
        "MAV_TYPE_ODID",
        "MAV_TYPE_BATTERY",
        "MAV_TYPE_PARACHUTE",
        "MAV_TYPE_LOG",
        "MAV_TYPE_OSD",
        "MAV_TYPE_IMU",
        "MAV_TYPE_GPS",
        "MAV_TYPE_WINCH",
        "MAV_TYPE_GENERIC",
    )
    if hasattr(mavlink2, name)
)


def describe_heartbeat(source: tuple[int, int], heartbeat: Any) -> str:
    """``system S component C (MAV_TYPE_..., MAV_AUTOPILOT_...)`` for error messages."""

    def name(enum: str, value: int) -> str:
        entry = mavlink2.enums[enum].get(value)
        return entry.name if entry is not None else f"{enum}({value})"

    return (
        f"system {source[0]} component {source[1]} "
        f"({name('MAV_TYPE', heartbeat.type)}, {name('MAV_AUTOPILOT', heartbeat.autopilot)})"
    )


@dataclass(frozen=True)
class ReceiveCounts:
    """What the receive thread has seen so far (see the module docstring for the classes)."""

    received: int
    bad_data: int
    foreign: int
    invalid: int
    unexpected: int
    stale: int = 0


class TelemetryReceiver:
    """Background thread reading the link.

    Parameters
    ----------
    link : MavlinkLink
        Where to read.
    monitor : LinkMonitor
        Told the arrival time of every used message.
    commands : CommandClient
        Gets the autopilot's COMMAND_ACKs.
    own_ids : tuple of int
        ``(system, component)`` this end sends with (its echo counts as foreign).
    target_system : int or None
        The autopilot's system id; None: any system (see the module docstring).
    target_component : int
        The autopilot's component id.
    """

    def __init__(
        self,
        link: MavlinkLink,
        monitor: LinkMonitor,
        commands: CommandClient,
        own_ids: tuple[int, int],
        target_system: int | None,
        target_component: int,
    ) -> None:
        self._link = link
        self._monitor = monitor
        self._commands = commands
        self._own_ids = own_ids
        self._wanted_system = target_system
        self._target_component = target_component
        self.target: tuple[int, int] | None = None
        self.latest: dict[str, Any] = {}
        #: Candidate autopilots (see the module docstring) by (system, component): description.
        self.candidates: dict[tuple[int, int], str] = {}
        #: Every other autopilot heard, by (system, component): description.
        self.other_autopilots: dict[tuple[int, int], str] = {}
        #: Monotonic time (s) the first candidate was heard, None before.
        self.first_candidate_at: float | None = None
        self._newest: dict[str, tuple[float, float]] = {}  # kind: (stamp, arrival) (s)
        self._received = self._bad = self._foreign = self._invalid = self._unexpected = 0
        self._stale = 0
        self._stopping = False
        self._changed = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="px4-receive", daemon=True)
        self.error: BaseException | None = None

    @property
    def counts(self) -> ReceiveCounts:
        """A snapshot of the counters."""
        return ReceiveCounts(
            self._received, self._bad, self._foreign, self._invalid, self._unexpected, self._stale
        )

    @property
    def mode(self) -> Px4Mode | None:
        """PX4's mode from its newest HEARTBEAT, None before the first one."""
        heartbeat = self.latest.get("HEARTBEAT")
        return None if heartbeat is None else Px4Mode.from_custom_mode(heartbeat.custom_mode)

    @property
    def armed(self) -> bool:
        """Whether the newest autopilot HEARTBEAT says armed."""
        heartbeat = self.latest.get("HEARTBEAT")
        return heartbeat is not None and bool(
            heartbeat.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        )

    def start(self) -> None:
        """Start the thread."""
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the thread and join it."""
        self._stopping = True
        if self._thread.is_alive():
            self._thread.join(timeout)

    def wait_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Block until ``predicate()`` holds (checked after every batch of messages) or timeout."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while not predicate():
                remaining = deadline - time.monotonic()
                if remaining <= 0.0 or self.error is not None:
                    return predicate()
                self._changed.wait(min(remaining, POLL_S))
        return True

    def _run(self) -> None:
        try:
            while not self._stopping:
                messages = self._link.receive(POLL_S)
                if messages:
                    now = time.monotonic()
                    for message in messages:
                        self._sort(message, now)
                    with self._changed:
                        self._changed.notify_all()
        except Exception as error:  # reported through step(); the thread must not die silently
            logger.exception("receive thread failed")
            self.error = error

    def _sort(self, message: Any, now: float) -> None:
        self._received += 1
        kind = message.get_type()
        if kind == "BAD_DATA" or kind.startswith("UNKNOWN_"):
            self._bad += 1
            return
        source = (message.get_srcSystem(), message.get_srcComponent())
        if kind == "HEARTBEAT" and source != self._own_ids:
            self._consider_heartbeat(message, source, now)
        if self.target is None:
            if self._wanted_system not in (None, source[0]):
                self._foreign += 1
            else:  # nobody chosen yet: PX4 streams before its first HEARTBEAT arrives
                self._unexpected += 1
            return
        if source != self.target or source == self._own_ids:
            self._foreign += 1
            return
        if kind == "HEARTBEAT":
            self._note_mode_change(message)
            self.latest[kind] = message
            self._monitor.mark(kind, now)
            return
        self._monitor.mark_alive(now)
        if kind == "COMMAND_ACK":
            if message.target_system in (0, self._own_ids[0]):
                self._commands.deliver(message)
            else:
                self._foreign += 1
        elif kind in USED_FIELDS:
            self._keep_sample(kind, message, now)
        else:
            self._unexpected += 1

    def _keep_sample(self, kind: str, message: Any, now: float) -> None:
        if not usable(message):
            self._invalid += 1
            return
        stamp = sample_stamp(message)
        newest = self._newest.get(kind)
        if newest is not None:
            if stamp <= newest[0]:
                self._stale += 1
                return
            if stamp - newest[0] > now - newest[1] + MAX_CLOCK_LEAD_S:
                self._invalid += 1
                return
        self._newest[kind] = (stamp, now)
        self.latest[kind] = message
        self._monitor.mark(kind, now)

    def _consider_heartbeat(self, heartbeat: Any, source: tuple[int, int], now: float) -> None:
        if heartbeat.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
            return  # ground stations, companions
        if source in self.candidates or source in self.other_autopilots:
            return
        description = describe_heartbeat(source, heartbeat)
        wanted = (
            self._wanted_system in (None, source[0])
            and source[1] == self._target_component
            and heartbeat.autopilot == mavlink2.MAV_AUTOPILOT_PX4
            and heartbeat.type not in NOT_VEHICLES
        )
        if not wanted:
            self.other_autopilots[source] = description
            return
        self.candidates[source] = description
        if self.target is None:
            self.target = source
            self.first_candidate_at = now
            logger.info("PX4 autopilot found: %s", description)
        else:
            logger.warning("another PX4 autopilot on the link: %s", description)

    def _note_mode_change(self, heartbeat: Any) -> None:
        previous = self.latest.get("HEARTBEAT")
        if previous is None or (previous.custom_mode, previous.base_mode) != (
            heartbeat.custom_mode,
            heartbeat.base_mode,
        ):
            armed = bool(heartbeat.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
            logger.info(
                "PX4 mode %s, %s",
                Px4Mode.from_custom_mode(heartbeat.custom_mode).name,
                "armed" if armed else "disarmed",
            )
