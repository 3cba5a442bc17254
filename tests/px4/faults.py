"""A fault-injecting UDP proxy for MAVLink between an adapter and an autopilot, loopback only.

::

    adapter --udpout--> [adapter side  FaultProxy  vehicle side] --> autopilot (udpin)

Every datagram from the adapter goes to the autopilot through the *uplink*
faults, every datagram from the autopilot back to the adapter through the
*downlink* faults (:class:`Faults`: drop, corrupt, duplicate, delay, jitter,
reorder). On top: :meth:`FaultProxy.cut` silences both directions for a while,
:meth:`FaultProxy.drop_next` drops the next packets of one message id from the
autopilot (e.g. heartbeats), :meth:`FaultProxy.inject` sends extra datagrams to
the adapter at a fixed rate (foreign systems, garbage).

Random decisions are drawn from one seeded generator per direction and MAVLink
message id, in the order that message's packets pass: the k-th HEARTBEAT of a
run is dropped or not whatever the timing of the other messages, so a case's
faults do not change from run to run with the machine's load.

Bounded: it binds 127.0.0.1 only, sends only to 127.0.0.1, and its thread ends
by itself after ``max_seconds`` or ``max_packets`` datagrams handled.
"""

from __future__ import annotations

import heapq
import itertools
import random
import select
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

LOOPBACK = "127.0.0.1"

#: Message id of MAVLink's HEARTBEAT.
HEARTBEAT_ID = 0

#: ``LinkLost`` of a silent link, as a regex: no message at all, or a telemetry stream gone
#: stale first (the newest message before the silence may be of another type).
SILENCE = r"no (valid message|LOCAL_POSITION_NED|ATTITUDE|HIGHRES_IMU) from the autopilot"


@dataclass(frozen=True)
class Faults:
    """What happens to the datagrams of one direction (probabilities per datagram).

    Attributes
    ----------
    drop : float
        Lost.
    corrupt : float
        One byte at a random position flipped (the MAVLink checksum then fails).
    duplicate : float
        Sent twice.
    delay_s : float
        Every datagram delayed by this (s).
    jitter_s : float
        Plus a uniform random delay in ``[0, jitter_s]`` (s): datagrams overtake each other.
    reorder : float
        Held back and sent right after the next datagram of its direction.
    """

    drop: float = 0.0
    corrupt: float = 0.0
    duplicate: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    reorder: float = 0.0


NO_FAULTS = Faults()


def message_id(datagram: bytes) -> int:
    """The MAVLink message id of a datagram's first frame; -1 when it is not MAVLink."""
    if len(datagram) >= 10 and datagram[0] == 0xFD:
        return datagram[7] | datagram[8] << 8 | datagram[9] << 16
    if len(datagram) >= 6 and datagram[0] == 0xFE:
        return datagram[5]
    return -1


class FaultProxy:
    """The proxy (see the module docstring); a context manager that starts and stops it.

    Parameters
    ----------
    autopilot_port : int
        The autopilot's UDP port on 127.0.0.1 (it listens there).
    seed : int
        Seed of the fault decisions.
    uplink, downlink : Faults
        Initial faults of each direction (:meth:`set_faults` changes them).
    max_seconds : float
        The thread stops after this long (s).
    max_packets : int
        ... or after this many datagrams received or injected.
    """

    def __init__(
        self,
        autopilot_port: int,
        seed: int = 0,
        uplink: Faults = NO_FAULTS,
        downlink: Faults = NO_FAULTS,
        max_seconds: float = 60.0,
        max_packets: int = 500_000,
    ) -> None:
        self._autopilot = (LOOPBACK, autopilot_port)
        self._seed = seed
        self._faults = {"up": uplink, "down": downlink}
        self._max_seconds = max_seconds
        self._max_packets = max_packets
        self._adapter_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._adapter_side.bind((LOOPBACK, 0))
        self._vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._vehicle_side.bind((LOOPBACK, 0))
        self._adapter: tuple[str, int] | None = None
        self._rngs: dict[tuple[str, int], random.Random] = {}
        self._queue: list[tuple[float, int, str, bytes]] = []
        self._order = itertools.count()
        self._held: dict[str, bytes | None] = {"up": None, "down": None}
        self._cut_until = 0.0
        self._drop_next: dict[int, int] = {}
        self._injector: tuple[float, Callable[[], list[bytes]]] | None = None
        self._lock = threading.Lock()
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name="fault-proxy", daemon=True)
        #: What happened, e.g. ``counts["down dropped"]``, ``counts["down forwarded"]``.
        self.counts: Counter[str] = Counter()
        #: Monotonic times (s) at which a packet chosen by :meth:`drop_next` was dropped.
        self.forced_drops: list[float] = []
        #: Monotonic times (s) of the HEARTBEATs forwarded to the adapter.
        self.heartbeats_forwarded: list[float] = []

    @property
    def port(self) -> int:
        """The port the adapter sends to (``udpout:127.0.0.1:PORT``)."""
        return int(self._adapter_side.getsockname()[1])

    def set_faults(self, uplink: Faults = NO_FAULTS, downlink: Faults = NO_FAULTS) -> None:
        """Replace the faults of both directions."""
        with self._lock:
            self._faults = {"up": uplink, "down": downlink}

    def cut(self, seconds: float) -> float:
        """Drop everything, both ways, for ``seconds`` from now; returns the start (monotonic s)."""
        now = time.monotonic()
        with self._lock:
            self._cut_until = now + seconds
        return now

    def drop_next(self, message: int, count: int) -> None:
        """Drop the next ``count`` packets of message id ``message`` from the autopilot."""
        with self._lock:
            self._drop_next[message] = count

    def inject(self, rate_hz: float, make: Callable[[], list[bytes]] | None) -> None:
        """Send ``make()``'s datagrams to the adapter ``rate_hz`` times a second (None: stop)."""
        with self._lock:
            self._injector = None if make is None else (1.0 / rate_hz, make)

    def start(self) -> FaultProxy:
        """Start the thread."""
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread, join it and close both sockets."""
        self._stopping = True
        self._thread.join(5.0)
        self._adapter_side.close()
        self._vehicle_side.close()

    def __enter__(self) -> FaultProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ----------------------------------------------------------------- thread

    def _run(self) -> None:
        deadline = time.monotonic() + self._max_seconds
        handled = 0
        next_injection = time.monotonic()
        sockets = [self._adapter_side, self._vehicle_side]
        while not self._stopping and time.monotonic() < deadline and handled < self._max_packets:
            now = time.monotonic()
            wake = now + 0.02
            if self._queue:
                wake = min(wake, self._queue[0][0])
            injector = self._injector
            if injector is not None:
                wake = min(wake, next_injection)
            readable, _, _ = select.select(sockets, [], [], max(0.0, wake - now))
            now = time.monotonic()
            for sock in readable:
                datagram, source = sock.recvfrom(65535)
                handled += 1
                if sock is self._adapter_side:
                    self._adapter = source
                    self._pass("up", datagram, now)
                else:
                    self._pass("down", datagram, now)
            if injector is not None and now >= next_injection:
                period, make = injector
                for datagram in make():
                    handled += 1
                    self.counts["injected"] += 1
                    self._send("down", datagram)
                next_injection = max(next_injection + period, now)
            self._release_due(now)

    def _rng(self, direction: str, message: int) -> random.Random:
        key = (direction, message)
        if key not in self._rngs:
            self._rngs[key] = random.Random(f"{self._seed}-{direction}-{message}")
        return self._rngs[key]

    def _pass(self, direction: str, datagram: bytes, now: float) -> None:
        with self._lock:
            faults, cut = self._faults[direction], now < self._cut_until
            message = message_id(datagram)
            forced = direction == "down" and self._drop_next.get(message, 0) > 0
            if forced:
                self._drop_next[message] -= 1
        if cut or forced:
            self.counts[f"{direction} {'cut' if cut else 'dropped'}"] += 1
            if forced:
                self.forced_drops.append(now)
            return
        rng = self._rng(direction, message)
        # one draw per decision, always in the same order: the pattern depends on the seed only
        lost, corrupted, doubled, late, held = (rng.random() for _ in range(5))
        if lost < faults.drop:
            self.counts[f"{direction} dropped"] += 1
            return
        if corrupted < faults.corrupt:
            position = rng.randrange(len(datagram))
            datagram = (
                datagram[:position] + bytes([datagram[position] ^ 0xFF]) + datagram[position + 1 :]
            )
            self.counts[f"{direction} corrupted"] += 1
        copies = 2 if doubled < faults.duplicate else 1
        self.counts[f"{direction} duplicated"] += copies - 1
        delay = faults.delay_s + late * faults.jitter_s
        for _ in range(copies):
            if delay > 0.0:
                heapq.heappush(self._queue, (now + delay, next(self._order), direction, datagram))
            elif held < faults.reorder and self._held[direction] is None:
                self._held[direction] = datagram
                self.counts[f"{direction} reordered"] += 1
            else:
                self._send(direction, datagram)

    def _release_due(self, now: float) -> None:
        while self._queue and self._queue[0][0] <= now:
            _, _, direction, datagram = heapq.heappop(self._queue)
            self._send(direction, datagram)

    def _send(self, direction: str, datagram: bytes) -> None:
        try:
            if direction == "up":
                self._vehicle_side.sendto(datagram, self._autopilot)
            elif self._adapter is not None:
                self._adapter_side.sendto(datagram, self._adapter)
            else:
                return
        except OSError:
            return
        self.counts[f"{direction} forwarded"] += 1
        if direction == "down" and message_id(datagram) == HEARTBEAT_ID:
            self.heartbeats_forwarded.append(time.monotonic())
        held = self._held[direction]
        if held is not None and held is not datagram:
            self._held[direction] = None
            self._send(direction, held)
