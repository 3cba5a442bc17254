"""The loopback autopilot's PX4 behaviour, seen by a bare MAVLink client (socket + pymavlink).

The client is written here with a UDP socket and pymavlink's parser, not with
the adapter, so these tests check the emulator on its own: default streams,
commands (COMMAND_LONG, COMMAND_INT, broadcast), REQUEST_MESSAGE, PING,
PX4's offboard check and its refusal to disarm in the air.
"""

from __future__ import annotations

import socket
import time
from collections import Counter
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from hybrid_deepc.plants.point_mass import VerticalPointMass
from hybrid_deepc.plants.px4 import LoopbackAutopilot, LoopbackConfig, ThrustModel
from hybrid_deepc.plants.px4.link import mavlink2
from hybrid_deepc.plants.px4.loopback_streams import PX4_ONBOARD_STREAMS
from hybrid_deepc.plants.px4.modes import AUTO_LOITER, OFFBOARD, AutoSubMode, MainMode, Px4Mode

THRUST = ThrustModel(max_thrust_n=25.0)
PHYSICS_DT = 0.005
WAIT_S = 5.0


class Client:
    """A ground station (system 255, component 190) on a UDP socket, with pymavlink's parser."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.address = ("127.0.0.1", port)
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.received: list[Any] = []
        self.mark = 0

    def send(self, message: Any) -> None:
        self.sock.sendto(message.pack(self.mav), self.address)

    def poll(self, seconds: float) -> None:
        """Receive for ``seconds``, appending to :attr:`received`."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                continue
            parsed = self.mav.parse_buffer(data) or []
            self.received += [m for m in parsed if m.get_type() != "BAD_DATA"]

    def wait_for(
        self, match: Callable[[Any], bool], timeout: float = WAIT_S, since: int | None = None
    ) -> Any:
        """The first message received from now on (or from index ``since``) that ``match``es."""
        deadline = time.monotonic() + timeout
        start = len(self.received) if since is None else since
        while time.monotonic() < deadline:
            for message in self.received[start:]:
                if match(message):
                    return message
            start = len(self.received)
            self.poll(0.02)
        raise AssertionError(f"nothing matching within {timeout} s")

    def command(self, command: int, *params: float, target: int = 1, use_int: bool = False) -> int:
        """Send a COMMAND_LONG (or COMMAND_INT) and return the result of its COMMAND_ACK."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.mark = len(self.received)  # what arrives from here on answers this command
        if use_int:
            message = self.mav.command_int_encode(
                target, 0, mavlink2.MAV_FRAME_GLOBAL, command, 0, 0, *p[:4], 0, 0, p[6]
            )
        else:
            message = self.mav.command_long_encode(target, 0, command, 0, *p)
        self.send(message)
        ack = self.wait_for(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, since=self.mark
        )
        return ack.result

    def setpoint(self, thrust: float) -> None:
        q = [1.0, 0.0, 0.0, 0.0]
        self.send(self.mav.set_attitude_target_encode(0, 1, 1, 0b111, q, 0, 0, 0, thrust))

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def started() -> Iterator[Callable[..., tuple[LoopbackAutopilot, Client]]]:
    opened: list[tuple[LoopbackAutopilot, Client]] = []

    def start(**overrides: object) -> tuple[LoopbackAutopilot, Client]:
        config = LoopbackConfig(thrust_model=THRUST, **overrides)
        pilot = LoopbackAutopilot(VerticalPointMass(1.0, dt=PHYSICS_DT), config).start()
        client = Client(pilot.port)
        opened.append((pilot, client))
        client.send(client.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, 8, 0, 0, 0))
        client.wait_for(lambda m: m.get_type() == "HEARTBEAT")
        return pilot, client

    yield start
    for pilot, client in opened:
        client.close()
        pilot.stop()
        assert pilot.error is None


def test_default_streams_flow_unrequested_at_px4s_onboard_rates(started) -> None:
    pilot, client = started()
    client.poll(0.05)
    client.received.clear()
    ticks = pilot.stats.physics_steps
    client.poll(1.0)
    ticks = pilot.stats.physics_steps - ticks
    counts = Counter(m.get_type() for m in client.received)
    for name in ("HIGHRES_IMU", "ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT"):
        # one message every `every` physics ticks (a message in flight at either end of the
        # window may count or not)
        every = max(1, round(1.0 / (PX4_ONBOARD_STREAMS[name] * PHYSICS_DT)))
        expected = ticks / every
        assert abs(counts[name] - expected) <= 3 + 0.05 * expected, (name, counts[name], ticks)
    for name in ("LOCAL_POSITION_NED", "ODOMETRY", "SYS_STATUS", "EXTENDED_SYS_STATE"):
        assert counts[name] >= 1, name
    status = next(m for m in client.received if m.get_type() == "SYS_STATUS")
    assert status.voltage_battery == 16000 and status.battery_remaining == 90
    assert status.onboard_control_sensors_health & mavlink2.MAV_SYS_STATUS_PREARM_CHECK
    state = next(m for m in client.received if m.get_type() == "EXTENDED_SYS_STATE")
    assert state.landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND


def test_message_intervals_stop_restore_and_set_streams(started) -> None:
    _, client = started()
    imu = mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU
    assert client.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, imu, -1) == 0
    client.poll(0.1)
    start = len(client.received)
    client.poll(0.3)
    assert not any(m.get_type() == "HIGHRES_IMU" for m in client.received[start:])
    assert client.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, imu, 0) == 0  # default again
    client.wait_for(lambda m: m.get_type() == "HIGHRES_IMU")
    unknown = mavlink2.MAVLINK_MSG_ID_VFR_HUD
    result = client.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, unknown, 1e5)
    assert result == mavlink2.MAV_RESULT_UNSUPPORTED


@pytest.mark.parametrize("use_int", [False, True])
@pytest.mark.parametrize("target", [1, 0])
def test_commands_long_int_and_broadcast_are_acknowledged(started, use_int, target) -> None:
    pilot, client = started()
    version = mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION
    request = mavlink2.MAV_CMD_REQUEST_MESSAGE
    result = client.command(request, version, target=target, use_int=use_int)
    assert result == mavlink2.MAV_RESULT_ACCEPTED
    reply = client.wait_for(lambda m: m.get_type() == "AUTOPILOT_VERSION", since=client.mark)
    assert reply.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert reply.flight_sw_version >> 24 == 1
    land = client.command(mavlink2.MAV_CMD_NAV_LAND, target=target, use_int=use_int)
    assert land == mavlink2.MAV_RESULT_ACCEPTED and pilot.mode.name == "AUTO.LAND"
    unsupported = client.command(mavlink2.MAV_CMD_NAV_TAKEOFF, target=target, use_int=use_int)
    assert unsupported == mavlink2.MAV_RESULT_UNSUPPORTED


def test_capabilities_request_and_ping_are_answered(started) -> None:
    _, client = started()
    result = client.command(mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    assert result == mavlink2.MAV_RESULT_ACCEPTED
    client.wait_for(lambda m: m.get_type() == "AUTOPILOT_VERSION", since=client.mark)
    client.send(client.mav.ping_encode(123456, 77, 0, 0))  # a request to everyone
    reply = client.wait_for(lambda m: m.get_type() == "PING" and m.target_system == 255)
    assert (reply.time_usec, reply.seq, reply.target_component) == (123456, 77, 190)
    request = client.wait_for(lambda m: m.get_type() == "PING" and m.target_system == 0, 3.0)
    assert request.get_srcSystem() == 1  # PX4 pings its clients too


def test_offboard_needs_a_setpoint_younger_than_com_of_loss_t(started) -> None:
    pilot, client = started(offboard_loss_timeout_s=0.3)
    offboard = (mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    rejected = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
    assert client.command(*offboard, MainMode.OFFBOARD) == rejected  # no setpoint yet
    client.setpoint(0.0)
    assert client.command(*offboard, MainMode.OFFBOARD) == mavlink2.MAV_RESULT_ACCEPTED
    assert pilot.mode == OFFBOARD
    # no more setpoints: PX4's offboard loss failsafe, then the check refuses
    landing = Px4Mode(MainMode.AUTO, AutoSubMode.LAND).custom_mode
    assert client.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == landing)
    assert client.command(*offboard, MainMode.OFFBOARD) == rejected


def test_disarming_in_the_air_is_refused_unless_forced(started) -> None:
    pilot, client = started(initial_height_m=1.0, hold_until_offboard=True)
    arm = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
    client.setpoint(0.4)
    assert client.command(arm, 1) == mavlink2.MAV_RESULT_ACCEPTED  # arming in AUTO.LOITER
    state = client.wait_for(lambda m: m.get_type() == "EXTENDED_SYS_STATE")
    assert state.landed_state == mavlink2.MAV_LANDED_STATE_IN_AIR and not pilot.landed
    assert client.command(arm, 0) == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
    assert pilot.armed and pilot.mode == AUTO_LOITER
    assert client.command(arm, 0, 21196) == mavlink2.MAV_RESULT_ACCEPTED  # forced
    assert not pilot.armed
    assert client.command(arm, float("nan")) == mavlink2.MAV_RESULT_UNSUPPORTED
