"""Link health: how long since anything valid, the HEARTBEAT and each telemetry message arrived.

Two kinds of silence end a flight:

- the *link* is lost when nothing valid from the autopilot (any well-formed
  message from its system and component: telemetry, HEARTBEAT, COMMAND_ACK,
  a stale sample) has arrived for ``link_timeout``;
- a *message* is lost when it is older than its own timeout: a monitored
  telemetry message (its data would be stale) or the HEARTBEAT. A missing
  heartbeat alone, with telemetry still arriving, ends the flight only after
  its own, longer timeout (several missed beats, as ground stations judge it).
"""

from __future__ import annotations

import threading
from collections.abc import Mapping

#: The name under which any valid message from the autopilot is marked.
ANY_MESSAGE = "any message"


class LinkMonitor:
    """Arrival times of the messages the adapter depends on, against their timeouts.

    Once something is older than its timeout the link is *lost* and stays lost
    (latched): a link that comes back does not resume the setpoint stream,
    since PX4 has left OFFBOARD by then anyway.

    Parameters
    ----------
    timeouts : mapping of str to float
        Allowed age (s) per MAVLink message name, e.g. ``{"HEARTBEAT": 3.5}``.
    link_timeout : float or None
        Allowed time (s) without any valid message (:meth:`mark_alive`); None
        judges the messages only.
    """

    def __init__(self, timeouts: Mapping[str, float], link_timeout: float | None = None) -> None:
        self.timeouts = dict(timeouts)
        self.link_timeout = link_timeout
        self._last_seen: dict[str, float] = {}
        self._active = False
        self._lost: str | None = None
        self._lock = threading.Lock()

    def mark(self, message: str, now: float) -> None:
        """Record that ``message`` arrived at monotonic time ``now`` (s); it is a sign of life."""
        self._last_seen[message] = now
        self._last_seen[ANY_MESSAGE] = now

    def mark_alive(self, now: float) -> None:
        """Record that a valid message (of no monitored kind) arrived at ``now`` (s)."""
        self._last_seen[ANY_MESSAGE] = now

    def missing(self) -> list[str]:
        """Monitored messages that never arrived."""
        return [name for name in self.timeouts if name not in self._last_seen]

    def activate(self) -> None:
        """Start judging the link (call once every monitored message has arrived)."""
        self._active = True

    @property
    def lost(self) -> str | None:
        """Why the link was declared lost, or None while it is healthy."""
        return self._lost

    def check(self, now: float) -> str | None:
        """Judge the link at monotonic time ``now`` (s); returns the reason once it is lost."""
        if self._lost is not None or not self._active:
            return self._lost
        limits = dict(self.timeouts)
        if self.link_timeout is not None:
            limits = {ANY_MESSAGE: self.link_timeout, **limits}
        for name, timeout in limits.items():
            age = now - self._last_seen.get(name, -float("inf"))
            if age > timeout:
                what = "valid message" if name == ANY_MESSAGE else name
                with self._lock:
                    if self._lost is None:
                        self._lost = (
                            f"no {what} from the autopilot for {age:.3f} s "
                            f"(threshold {timeout:.3f} s)"
                        )
                return self._lost
        return None
