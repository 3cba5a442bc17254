"""The receive thread: sorts what arrives from the link and keeps the newest telemetry.

Every message is either

- *bad data*: bytes that are not MAVLink (``BAD_DATA``) or an id the common
  dialect does not know (``UNKNOWN_<id>``);
- *foreign*: a valid message from another system or component than the
  autopilot (a ground station, a spoofer, our own echo);
- *invalid*: telemetry from the autopilot with NaN/inf in a field we use;
- *unexpected*: a valid message from the autopilot we have no use for;
- used: the autopilot's HEARTBEAT, COMMAND_ACK and monitored telemetry.

Nothing that arrives can make the thread raise; all but the used messages are
only counted.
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
from hybrid_deepc.plants.px4.telemetry import USED_FIELDS, usable

logger = logging.getLogger(__name__)

#: How long one receive waits for data (s); bounds how fast the thread notices stop().
POLL_S = 0.02


@dataclass(frozen=True)
class ReceiveCounts:
    """What the receive thread has seen so far (see the module docstring for the classes)."""

    received: int
    bad_data: int
    foreign: int
    invalid: int
    unexpected: int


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
        The autopilot's system id; None takes the first PX4 HEARTBEAT's.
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
        self.other_autopilots: set[tuple[int, int]] = set()
        self._received = self._bad = self._foreign = self._invalid = self._unexpected = 0
        self._stopping = False
        self._changed = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="px4-receive", daemon=True)
        self.error: BaseException | None = None

    @property
    def counts(self) -> ReceiveCounts:
        """A snapshot of the counters."""
        return ReceiveCounts(
            self._received, self._bad, self._foreign, self._invalid, self._unexpected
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
        if self.target is None and kind == "HEARTBEAT":
            self._consider_heartbeat(message, source)
        if source != self.target or source == self._own_ids:
            self._foreign += 1
        elif kind == "HEARTBEAT":
            self._note_mode_change(message)
            self.latest[kind] = message
            self._monitor.mark(kind, now)
        elif kind == "COMMAND_ACK":
            if message.target_system in (0, self._own_ids[0]):
                self._commands.deliver(message)
            else:
                self._foreign += 1
        elif kind in USED_FIELDS:
            if usable(message):
                self.latest[kind] = message
                self._monitor.mark(kind, now)
            else:
                self._invalid += 1
        else:
            self._unexpected += 1

    def _consider_heartbeat(self, heartbeat: Any, source: tuple[int, int]) -> None:
        if heartbeat.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
            return  # ground stations, companions, our own echo
        wanted = self._wanted_system in (None, source[0]) and source[1] == self._target_component
        if wanted and heartbeat.autopilot == mavlink2.MAV_AUTOPILOT_PX4:
            self.target = source
            logger.info("PX4 autopilot found: system %d component %d", *source)
        else:
            self.other_autopilots.add(source)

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
