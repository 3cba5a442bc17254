"""A pymavlink connection that several threads can share.

pymavlink is told to speak MAVLink 2 with the ``common`` dialect: the
environment variable ``MAVLINK20`` is set before :mod:`pymavlink.mavutil` is
imported and every connection is opened with ``dialect="common"`` (pymavlink
keeps the dialect in module state, so this applies process-wide; ``common`` is
a subset of every other dialect). Constants and message classes come from
:mod:`pymavlink.dialects.v20.common`, imported here as ``mavlink2``.

A pymavlink connection is not thread-safe (the UDP server mode, for one, edits
its client list while receiving and iterates it while sending), so
:class:`MavlinkLink` holds one lock around every send and every receive; both
are non-blocking, the lock is held for microseconds. Received bytes go to a
parser of its own (pymavlink's ``recv_msg`` returns one message per datagram
read and lets a fake frame header swallow the datagrams after it).
"""

from __future__ import annotations

import logging
import os
import select
import threading

from hybrid_deepc.extras import requires_extra
from hybrid_deepc.plants.px4.errors import Px4Error

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "common")

# imported after MAVLINK20 is set, so that pymavlink starts in MAVLINK 2
with requires_extra("px4", "the PX4 adapter"):
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as mavlink2

__all__ = ["MavlinkLink", "mavlink2", "parse_connection"]

logger = logging.getLogger(__name__)

#: Messages read per :meth:`MavlinkLink.receive` at most, so a flood cannot hold the lock.
MAX_MESSAGES_PER_RECEIVE = 256

#: Bytes asked for per read on stream links (UDP reads one whole datagram).
READ_SIZE = 4096

#: Baud rate of ``serial:DEVICE`` without one (PX4's USB and TELEM2 companion default).
DEFAULT_SERIAL_BAUD = 921600


def parse_connection(connection: str) -> tuple[str, int]:
    """The pymavlink device string and baud rate of a connection string.

    ``udpin:HOST:PORT`` (listen), ``udpout:HOST:PORT`` (send to), ``tcp:HOST:PORT``
    pass through unchanged; ``serial:DEVICE[:BAUD]`` (default :data:`DEFAULT_SERIAL_BAUD`)
    becomes ``DEVICE`` and ``BAUD``.
    """
    if connection.startswith("serial:"):
        rest = connection[len("serial:") :]
        device, separator, baud = rest.rpartition(":")
        if not separator:
            return rest, DEFAULT_SERIAL_BAUD
        if not baud.isdigit():
            raise Px4Error(f"serial connection {connection!r}: baud rate {baud!r} is not a number")
        return device, int(baud)
    if connection.partition(":")[0] not in ("udpin", "udpout", "tcp"):
        raise Px4Error(
            f"connection {connection!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, "
            "tcp:HOST:PORT or serial:DEVICE[:BAUD]"
        )
    return connection, 115200


def _new_parser() -> mavlink2.MAVLink:
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    return parser


class MavlinkLink:
    """One MAVLink 2 connection, shared by threads.

    Parameters
    ----------
    connection : str
        Connection string, see :func:`parse_connection`.
    source_system, source_component : int
        MAVLink ids this end sends with.
    """

    def __init__(self, connection: str, source_system: int, source_component: int) -> None:
        device, baud = parse_connection(connection)
        try:
            with requires_extra("px4-serial", f"connection {connection!r}"):
                self._conn = mavutil.mavlink_connection(
                    device,
                    baud=baud,
                    source_system=source_system,
                    source_component=source_component,
                    dialect="common",
                )
        except (OSError, ValueError) as error:
            raise Px4Error(f"cannot open MAVLink connection {connection!r}: {error}") from error
        if not isinstance(self._conn.mav, mavlink2.MAVLink):
            self._conn.close()
            raise Px4Error(f"connection {connection!r} did not get the MAVLink 2 common dialect")
        self._parser = _new_parser()
        self._datagrams = isinstance(self._conn, mavutil.mavudp)
        self._lock = threading.Lock()
        self._closed = False

    @property
    def mav(self) -> mavlink2.MAVLink:
        """The pymavlink protocol object: use only its ``*_encode`` methods outside this class."""
        return self._conn.mav

    @property
    def local_port(self) -> int | None:
        """The local UDP/TCP port of this connection (useful after binding port 0), or None."""
        sock = getattr(self._conn, "port", None)
        getsockname = getattr(sock, "getsockname", None)
        return None if getsockname is None else int(getsockname()[1])

    def send(self, message: mavlink2.MAVLink_message) -> None:
        """Pack and send one message (a UDP send error is dropped by pymavlink, as UDP is lossy)."""
        with self._lock:
            if not self._closed:
                self._conn.mav.send(message)

    def receive(self, timeout: float) -> list[mavlink2.MAVLink_message]:
        """Wait up to ``timeout`` (s) for data, then return every message parsed so far.

        Garbage comes back as ``BAD_DATA`` messages and unknown ids as
        ``UNKNOWN_<id>`` messages; nothing raises for bad input. On UDP every
        datagram is parsed on its own: a truncated or fake frame at the end of
        one datagram is dropped instead of swallowing the next datagrams.
        """
        if self._closed:
            return []
        try:
            select.select([self._conn.fd], [], [], timeout)
        except (OSError, ValueError):  # closed under us
            return []
        messages: list[mavlink2.MAVLink_message] = []
        with self._lock:
            while not self._closed and len(messages) < MAX_MESSAGES_PER_RECEIVE:
                data = self._conn.recv(READ_SIZE)
                if not data:
                    break
                messages += self._parser.parse_buffer(data) or []
                if self._datagrams and self._parser.buf_len():
                    self._parser = _new_parser()
        return messages

    def close(self) -> None:
        """Close the connection; idempotent."""
        with self._lock:
            if not self._closed:
                self._closed = True
                self._conn.close()
