"""Link health: how old is the newest HEARTBEAT and telemetry message from the autopilot."""

from __future__ import annotations

import threading
from collections.abc import Mapping


class LinkMonitor:
    """Arrival times of the messages the adapter depends on, against per-message timeouts.

    Once a message is older than its timeout the link is *lost* and stays lost
    (latched): a link that comes back does not resume the setpoint stream,
    since PX4 has left OFFBOARD by then anyway.

    Parameters
    ----------
    timeouts : mapping of str to float
        Allowed age (s) per MAVLink message name, e.g. ``{"HEARTBEAT": 1.5}``.
    """

    def __init__(self, timeouts: Mapping[str, float]) -> None:
        self.timeouts = dict(timeouts)
        self._last_seen: dict[str, float] = {}
        self._active = False
        self._lost: str | None = None
        self._lock = threading.Lock()

    def mark(self, message: str, now: float) -> None:
        """Record that ``message`` arrived at monotonic time ``now`` (s)."""
        self._last_seen[message] = now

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
        for name, timeout in self.timeouts.items():
            age = now - self._last_seen.get(name, -float("inf"))
            if age > timeout:
                with self._lock:
                    if self._lost is None:
                        self._lost = (
                            f"no {name} from the autopilot for {age:.3f} s "
                            f"(threshold {timeout:.3f} s)"
                        )
                return self._lost
        return None
