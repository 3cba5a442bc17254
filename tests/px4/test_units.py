"""PX4 adapter pieces without a network: thrust, frames, telemetry conversion, modes, config."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hybrid_deepc.plants import PlantError
from hybrid_deepc.plants.point_mass import VerticalPointMass
from hybrid_deepc.plants.px4 import (
    AutoSubMode,
    MainMode,
    MessageTimeout,
    Px4Config,
    Px4Error,
    Px4Mode,
    RangeContactModel,
    ThrustLimits,
    ThrustModel,
    thrust_command,
)
from hybrid_deepc.plants.px4.commands import CommandClient
from hybrid_deepc.plants.px4.frames import (
    euler_to_quaternion,
    ned_to_zup,
    quaternion_ned_to_zup,
    quaternion_to_euler,
    rotate,
)
from hybrid_deepc.plants.px4.link import mavlink2, parse_connection
from hybrid_deepc.plants.px4.monitor import LinkMonitor
from hybrid_deepc.plants.px4.receiver import TelemetryReceiver
from hybrid_deepc.plants.px4.streamer import SetpointStreamer
from hybrid_deepc.plants.px4.telemetry import measurement, usable

angles = st.floats(-3.0, 3.0)


def rotation_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Body FRD -> NED rotation R = Rz(yaw) Ry(pitch) Rx(roll), written independently."""
    cr, sr, cp, sp, cy, sy = (f(a) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


# ---------------------------------------------------------------- thrust


def test_linear_thrust_model_normalises_by_max_thrust() -> None:
    model = ThrustModel(max_thrust_n=20.0)
    assert model.normalised(5.0) == pytest.approx(0.25)
    assert model.newtons(0.25) == pytest.approx(5.0)
    assert model.normalised(-3.0) == 0.0


@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_quadratic_thrust_model_inverts_its_curve(normalised: float, factor: float) -> None:
    model = ThrustModel(max_thrust_n=30.0, quadratic_factor=factor)
    assert model.normalised(model.newtons(normalised)) == pytest.approx(normalised, abs=1e-9)


def test_pure_quadratic_model_takes_square_root() -> None:
    model = ThrustModel(max_thrust_n=40.0, quadratic_factor=1.0)
    assert model.normalised(10.0) == pytest.approx(0.5)


def test_thrust_is_clamped_to_the_safe_range_and_reported() -> None:
    model, limits = ThrustModel(20.0), ThrustLimits(minimum=0.1, maximum=0.8)
    assert thrust_command(10.0, model, limits) == (pytest.approx(0.5), False)
    assert thrust_command(19.0, model, limits) == (0.8, True)
    assert thrust_command(1.0, model, limits) == (0.1, True)
    assert thrust_command(-5.0, model, limits) == (0.1, True)
    assert thrust_command(-5.0, model, ThrustLimits()) == (0.0, True)


@pytest.mark.parametrize(
    "make",
    [
        lambda: ThrustModel(0.0),
        lambda: ThrustModel(math.nan),
        lambda: ThrustModel(10.0, quadratic_factor=1.5),
        lambda: ThrustLimits(0.5, 0.5),
        lambda: ThrustLimits(0.0, 1.2),
    ],
)
def test_bad_thrust_configuration_is_rejected(make) -> None:
    with pytest.raises(PlantError):
        make()


# ---------------------------------------------------------------- frames


def test_ned_vectors_flip_y_and_z() -> None:
    assert ned_to_zup((1.0, 2.0, -3.0)) == (1.0, -2.0, 3.0)


@given(angles, st.floats(-1.5, 1.5), angles)
def test_euler_quaternion_matches_rotation_matrix(roll: float, pitch: float, yaw: float) -> None:
    q = euler_to_quaternion(roll, pitch, yaw)
    matrix = rotation_matrix(roll, pitch, yaw)
    for axis in np.eye(3):
        np.testing.assert_allclose(rotate(q, tuple(axis)), matrix @ axis, atol=1e-12)
    np.testing.assert_allclose(quaternion_to_euler(q), (roll, pitch, yaw), atol=1e-9)


@given(angles, st.floats(-1.5, 1.5), angles)
def test_zup_attitude_is_the_ned_attitude_in_flipped_frames(r: float, p: float, y: float) -> None:
    q_ned = euler_to_quaternion(r, p, y)
    q_zup = quaternion_ned_to_zup(q_ned)
    flip = np.diag([1.0, -1.0, -1.0])
    for axis in np.eye(3):
        # rotating a FLU vector into NWU == flipping, rotating FRD -> NED, flipping back
        expected = flip @ np.asarray(rotate(q_ned, tuple(flip @ axis)))
        np.testing.assert_allclose(rotate(q_zup, tuple(axis)), expected, atol=1e-12)


# ------------------------------------------------------------- telemetry


def messages(z_ned=-1.5, vz_ned=0.4, roll=0.0, pitch=0.0, yaw=0.0, accel_frd=(0.0, 0.0, -9.81)):
    """A consistent set of telemetry messages as the receiver would keep them."""
    position = mavlink2.MAVLink_local_position_ned_message(2500, 0.3, -0.2, z_ned, 0.0, 0.0, vz_ned)
    attitude = mavlink2.MAVLink_attitude_message(2500, roll, pitch, yaw, 0.0, 0.0, 0.0)
    imu = mavlink2.MAVLink_highres_imu_message(
        2_500_000, *accel_frd, 0, 0, 0, 0, 0, 0, 0, 0, 0, 20.0, 7, 0
    )
    return position, attitude, imu


def test_local_position_ned_becomes_height_and_upward_velocity() -> None:
    position, attitude, imu = messages(z_ned=-1.5, vz_ned=0.4)
    m = measurement(position, attitude, imu, None, origin_height_m=0.1, contact_model=None)
    assert m.time == pytest.approx(2.5)
    assert m["z"] == pytest.approx(1.6)  # 1.5 m above the origin, origin 0.1 m above ground
    assert m["zdot"] == pytest.approx(-0.4)  # moving down in NED
    assert m["accel_z"] == pytest.approx(9.81, rel=1e-6)  # at rest, FRD z reads -g
    assert m["attitude"] == pytest.approx((1.0, 0.0, 0.0, 0.0))
    assert (m["contact"], m["leg_compression"]) == (0.0, 0.0)
    assert "range_m" not in m.channels  # no DISTANCE_SENSOR


def test_odometry_body_velocity_is_rotated_into_the_world() -> None:
    pitch = 0.3
    q = euler_to_quaternion(0.0, pitch, 0.0)
    v_ned = (1.0, 0.0, -0.5)  # forward and climbing
    v_body = rotate((q[0], -q[1], -q[2], -q[3]), v_ned)
    odometry = mavlink2.MAVLink_odometry_message(
        3_000_000, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD,
        0.0, 0.0, -2.0, list(q), *v_body, 0.0, 0.0, 0.0, [math.nan] * 21, [math.nan] * 21, 0, 0, 0,
    )  # fmt: skip
    _, attitude, imu = messages(pitch=pitch)
    m = measurement(odometry, attitude, imu, None, 0.0, None)
    assert (m.time, m["z"], m["zdot"]) == pytest.approx((3.0, 2.0, 0.5))


def test_yaw_east_and_tilted_imu_in_zup() -> None:
    # yaw +90 deg in NED (facing east) is yaw -90 deg about up in NWU
    _, attitude, imu = messages(yaw=math.pi / 2)
    position, _, _ = messages()
    m = measurement(position, attitude, imu, None, 0.0, None)
    assert m["attitude"] == pytest.approx(
        (math.cos(-math.pi / 4), 0.0, 0.0, math.sin(-math.pi / 4))
    )
    # rolled 90 deg right at rest: "up" is the body -y axis
    _, attitude, imu = messages(roll=math.pi / 2, accel_frd=(0.0, -9.81, 0.0))
    m = measurement(position, attitude, imu, None, 0.0, None)
    assert m["accel_z"] == pytest.approx(9.81, rel=1e-6)


def test_distance_sensor_gives_range_contact_and_compression() -> None:
    position, attitude, imu = messages()
    model = RangeContactModel(touchdown_range_m=0.30, contact_threshold_m=0.01)

    def at(cm: int):
        distance = mavlink2.MAVLink_distance_sensor_message(
            2500, 5, 400, cm, mavlink2.MAV_DISTANCE_SENSOR_LASER, 0,
            mavlink2.MAV_SENSOR_ROTATION_PITCH_270, 0, 0.0, 0.0, [0.0] * 4, 0,
        )  # fmt: skip
        return measurement(position, attitude, imu, distance, 0.0, model)

    flight = at(45)
    assert (flight["range_m"], flight["contact"], flight["leg_compression"]) == (0.45, 0.0, 0.0)
    stance = at(22)
    assert stance["contact"] and stance["leg_compression"] == pytest.approx(0.08)
    assert math.isnan(at(3)["range_m"])  # below min_distance: invalid reading, no contact guess
    assert not at(3)["contact"]


def test_telemetry_with_nan_is_unusable() -> None:
    position, attitude, _ = messages(z_ned=math.nan)
    assert not usable(position)
    assert usable(attitude)


# ----------------------------------------------------------- modes, config


def test_px4_custom_mode_packs_main_mode_in_bits_16_to_23() -> None:
    offboard = Px4Mode(MainMode.OFFBOARD)
    assert offboard.custom_mode == 6 << 16
    land = Px4Mode(MainMode.AUTO, AutoSubMode.LAND)
    assert land.custom_mode == (4 << 16) | (6 << 24)
    assert Px4Mode.from_custom_mode(land.custom_mode | 0x1234) == land
    assert (offboard.name, land.name, Px4Mode(42).name) == ("OFFBOARD", "AUTO.LAND", "UNKNOWN(42)")


def test_connection_strings() -> None:
    assert parse_connection("udpin:0.0.0.0:14540") == ("udpin:0.0.0.0:14540", 115200)
    assert parse_connection("serial:/dev/ttyACM0:57600") == ("/dev/ttyACM0", 57600)
    assert parse_connection("serial:/dev/ttyUSB0") == ("/dev/ttyUSB0", 921600)
    with pytest.raises(Px4Error, match="expected udpin"):
        parse_connection("/dev/ttyACM0")
    with pytest.raises(Px4Error, match="baud"):
        parse_connection("serial:/dev/ttyACM0:fast")


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("setpoint_rate_hz", 2.0, "2.0 Hz"),
        ("heartbeat_timeout_s", 2.9, "three missed beats"),
        ("link_timeout_s", 0.0, "link_timeout_s"),
        ("position_source", "GPS_RAW_INT", "position_source"),
        ("on_exit", "hover", "on_exit"),
        ("attitude", (1.0, 1.0, 0.0, 0.0), "unit quaternion"),
    ],
)
def test_bad_px4_config_is_rejected(field: str, value: object, match: str) -> None:
    with pytest.raises(Px4Error, match=match):
        Px4Config(thrust_model=ThrustModel(20.0), **{field: value})


def test_monitored_telemetry_follows_the_config() -> None:
    base = Px4Config(thrust_model=ThrustModel(20.0))
    assert base.telemetry == ("LOCAL_POSITION_NED", "ATTITUDE", "HIGHRES_IMU")
    with_range = Px4Config(
        thrust_model=ThrustModel(20.0),
        position_source="ODOMETRY",
        contact_model=RangeContactModel(0.3),
    )
    assert with_range.telemetry == ("ODOMETRY", "ATTITUDE", "HIGHRES_IMU", "DISTANCE_SENSOR")


# ------------------------------------------------------------ point mass


def test_point_mass_flies_exactly_and_lands_on_the_ground() -> None:
    body = VerticalPointMass(mass=2.0, dt=0.01)
    body.reset({"z": 1.0})
    for _ in range(20):  # 0.2 s of free fall with 5 N of thrust
        body.step(5.0)
    accel = 5.0 / 2.0 - 9.81
    m = body.observe()
    assert m["z"] == pytest.approx(1.0 + 0.5 * accel * 0.2**2)
    assert m["zdot"] == pytest.approx(accel * 0.2)
    assert m["accel_z"] == pytest.approx(2.5)
    for _ in range(100):
        body.step(0.0)
    m = body.observe()
    readings = (m["z"], m["zdot"], m["contact"], m["accel_z"], m["range_m"])
    assert readings == (0.0, 0.0, 1.0, 9.81, 0.0)
    body.step(2.0 * 9.81 + 4.0)  # thrust above weight lifts it off
    assert body.observe()["z"] > 0.0 and not body.observe()["contact"]
    with pytest.raises(PlantError, match="not finite"):
        body.step(math.inf)


# -------------------------------------------------------------- streamer


class FakeLink:
    """Stands in for MavlinkLink: encodes with a real MAVLink object, records what is sent."""

    def __init__(self) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
        self.sent: list[str] = []

    def send(self, message) -> None:
        self.sent.append(message.get_type())


def stream(send_on_update: bool, monitor: LinkMonitor | None = None) -> tuple[FakeLink, float]:
    """Update the setpoint 100 times, every 2 ms, against a 25 Hz stream; also the time taken."""
    link = FakeLink()
    streamer = SetpointStreamer(link, monitor or LinkMonitor({}), 25.0, send_on_update)
    started = time.monotonic()
    streamer.start()
    streamer.enable()
    try:
        for k in range(100):
            streamer.set_setpoint((1.0, 0.0, 0.0, 0.0), k / 100)
            time.sleep(0.002)
    finally:
        streamer.stop()
    return link, time.monotonic() - started


def test_streamer_sends_updates_at_once_or_at_the_stream_rate() -> None:
    (prompt, _), (paced, elapsed) = stream(send_on_update=True), stream(send_on_update=False)
    assert prompt.sent[0] == paced.sent[0] == "HEARTBEAT"
    setpoints = paced.sent.count("SET_ATTITUDE_TARGET")
    assert 1 <= setpoints <= elapsed * 25 + 2
    assert prompt.sent.count("SET_ATTITUDE_TARGET") > 2 * setpoints


def test_streamer_stops_setpoints_once_the_link_is_lost() -> None:
    monitor = LinkMonitor({"HEARTBEAT": 1.5})
    monitor.mark("HEARTBEAT", time.monotonic() - 2.0)
    monitor.activate()
    link, elapsed = stream(send_on_update=True, monitor=monitor)
    assert link.sent.count("HEARTBEAT") <= elapsed + 1
    assert "SET_ATTITUDE_TARGET" not in link.sent
    assert monitor.lost is not None and "HEARTBEAT" in monitor.lost


# -------------------------------------------------- link monitor, receiver


def test_a_missing_heartbeat_alone_is_lost_only_after_its_own_timeout() -> None:
    monitor = LinkMonitor({"HEARTBEAT": 3.5, "ATTITUDE": 0.5}, link_timeout=0.5)
    monitor.mark("HEARTBEAT", 0.0)
    monitor.activate()
    for now in (0.25, 1.0, 2.0, 3.0, 3.45):  # telemetry keeps the link alive
        monitor.mark("ATTITUDE", now)
        assert monitor.check(now + 0.01) is None
    monitor.mark("ATTITUDE", 3.5)
    lost = monitor.check(3.52)
    assert lost is not None and "no HEARTBEAT" in lost and "threshold 3.500 s" in lost


def test_silence_is_link_lost_after_the_link_timeout_even_with_a_fresh_heartbeat() -> None:
    monitor = LinkMonitor({"HEARTBEAT": 3.5}, link_timeout=0.5)
    monitor.mark("HEARTBEAT", 0.0)
    monitor.activate()
    monitor.mark_alive(0.3)  # e.g. a stale sample or an unexpected message
    assert monitor.check(0.79) is None
    lost = monitor.check(0.81)
    assert lost is not None and "no valid message from the autopilot" in lost
    monitor.mark_alive(0.9)
    assert monitor.check(0.91) == lost  # latched


def receiver(target_system: int | None = 1) -> TelemetryReceiver:
    link = FakeLink()
    return TelemetryReceiver(
        link, LinkMonitor({}), CommandClient(link, 0.1, 0), (1, 191), target_system, 1
    )


def from_system(message, system: int, component: int = 1):
    """``message`` packed and parsed again as if sent by ``(system, component)``."""
    sender = mavlink2.MAVLink(None, srcSystem=system, srcComponent=component)
    return mavlink2.MAVLink(None).parse_char(message.pack(sender))


def heartbeat(autopilot: int = mavlink2.MAV_AUTOPILOT_PX4, kind: int = 2):
    return mavlink2.MAVLink_heartbeat_message(kind, autopilot, 0, 0, 0, 3)


@given(st.lists(st.integers(0, 50), min_size=1, max_size=30))
def test_telemetry_is_kept_in_its_own_timestamp_order(stamps: list[int]) -> None:
    rx = receiver()
    rx._sort(from_system(heartbeat(), 1), 0.0)
    kept = []
    for stamp in stamps:
        rx._sort(from_system(mavlink2.MAVLink_attitude_message(stamp, 0, 0, 0, 0, 0, 0), 1), 0.01)
        kept.append(rx.latest["ATTITUDE"].time_boot_ms)
    assert kept == [max(stamps[: k + 1]) for k in range(len(stamps))]  # never backwards
    newer = sum(1 for k, s in enumerate(stamps) if s > max(stamps[:k], default=-1))
    assert rx.counts.stale == len(stamps) - newer


def test_an_implausibly_far_ahead_timestamp_is_invalid() -> None:
    rx = receiver()
    rx._sort(from_system(heartbeat(), 1), 0.0)
    for stamp_ms, now in ((1000, 0.0), (1010, 0.01), (900_000, 0.02), (1030, 0.03)):
        attitude = mavlink2.MAVLink_attitude_message(stamp_ms, 0, 0, 0, 0, 0, 0)
        rx._sort(from_system(attitude, 1), now)
    assert rx.latest["ATTITUDE"].time_boot_ms == 1030
    assert rx.counts.invalid == 1 and rx.counts.stale == 0


def test_candidate_autopilots_are_px4_vehicles_of_the_wanted_system_only() -> None:
    rx = receiver(target_system=None)
    rx._sort(from_system(heartbeat(mavlink2.MAV_AUTOPILOT_INVALID, 6), 255, 190), 0.0)  # a GCS
    rx._sort(from_system(heartbeat(mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA), 3), 0.0)
    rx._sort(from_system(heartbeat(kind=mavlink2.MAV_TYPE_GIMBAL), 4), 0.0)
    rx._sort(from_system(heartbeat(), 7, 100), 0.0)  # a PX4 on another component
    assert rx.target is None and not rx.candidates
    assert set(rx.other_autopilots) == {(3, 1), (4, 1), (7, 100)}
    rx._sort(from_system(heartbeat(), 2), 0.1)
    rx._sort(from_system(heartbeat(), 1), 0.2)
    assert rx.target == (2, 1) and set(rx.candidates) == {(2, 1), (1, 1)}
    assert "system 1 component 1 (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4)" in rx.candidates[(1, 1)]
    named = receiver(target_system=1)
    named._sort(from_system(heartbeat(), 2), 0.1)
    named._sort(from_system(heartbeat(), 1), 0.2)
    assert named.target == (1, 1) and set(named.candidates) == {(1, 1)}
    named._sort(from_system(mavlink2.MAVLink_attitude_message(5, 0, 0, 0, 0, 0, 0), 2), 0.3)
    assert named.counts.foreign == 2 and "ATTITUDE" not in named.latest


def test_unanswered_commands_are_resent_with_a_bounded_backoff() -> None:
    link = FakeLink()
    sent = []
    link.send = lambda message: sent.append(message)  # type: ignore[method-assign]
    client = CommandClient(link, timeout=0.01, retries=4)
    with pytest.raises(MessageTimeout, match="5 attempts") as silent:
        client.run(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 31, 1e4)
    # waits 1, 2, 4, 4, 4 times the first attempt's timeout (doubling, at most 4x)
    assert silent.value.timeout == pytest.approx(0.01 * (1 + 2 + 4 + 4 + 4))
    assert [m.confirmation for m in sent] == [0, 1, 2, 3, 4]
    assert {(m.command, m.param1, m.param2) for m in sent} == {(511, 31.0, 1e4)}
