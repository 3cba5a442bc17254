"""What the loopback autopilot publishes: PX4's default streams and their MAVLink encoding.

:data:`PX4_ONBOARD_STREAMS` is the part of PX4's default stream set for an
onboard (companion) link (``mavlink start -m onboard``, PX4 SITL's port
14540) that the loopback can produce, at PX4's default rates.
:data:`PX4_NORMAL_STREAMS` is the same for a ground-station link (``-m normal``,
SITL's 14550). :class:`StreamEncoder` turns the physics core's
:class:`~hybrid_deepc.plants.Measurement` and the vehicle state into those
messages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from hybrid_deepc.plants.base import Measurement
from hybrid_deepc.plants.px4.frames import (
    conjugate,
    quaternion_to_euler,
    quaternion_zup_to_ned,
    rotate,
    zup_to_ned,
)
from hybrid_deepc.plants.px4.link import mavlink2

#: PX4's default onboard-link streams the loopback emulates (Hz).
PX4_ONBOARD_STREAMS = {
    "HIGHRES_IMU": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "ATTITUDE": 100.0,
    "DISTANCE_SENSOR": 10.0,
    "ODOMETRY": 30.0,
    "ATTITUDE_QUATERNION": 50.0,
    "BATTERY_STATUS": 0.5,
    "EXTENDED_SYS_STATE": 5.0,
    "GLOBAL_POSITION_INT": 50.0,
    "HOME_POSITION": 0.5,
    "PING": 1.0,
    "SYS_STATUS": 5.0,
}

#: PX4's default ground-station-link streams the loopback emulates (Hz).
PX4_NORMAL_STREAMS = {
    "ATTITUDE": 15.0,
    "ATTITUDE_QUATERNION": 10.0,
    "BATTERY_STATUS": 0.5,
    "DISTANCE_SENSOR": 0.5,
    "EXTENDED_SYS_STATE": 1.0,
    "GLOBAL_POSITION_INT": 5.0,
    "HOME_POSITION": 0.5,
    "LOCAL_POSITION_NED": 1.0,
    "PING": 0.1,
    "SYS_STATUS": 1.0,
}

#: Every message the loopback can publish, by MAVLink message id.
PUBLISHABLE = {
    getattr(mavlink2, f"MAVLINK_MSG_ID_{name}"): name
    for name in (
        "LOCAL_POSITION_NED",
        "ODOMETRY",
        "ATTITUDE",
        "ATTITUDE_QUATERNION",
        "HIGHRES_IMU",
        "DISTANCE_SENSOR",
        "GLOBAL_POSITION_INT",
        "EXTENDED_SYS_STATE",
        "SYS_STATUS",
        "BATTERY_STATUS",
        "HOME_POSITION",
        "PING",
        "AUTOPILOT_VERSION",
    )
}

#: SYS_STATUS sensors reported present, enabled and healthy (PREARM_CHECK: ready to arm).
SENSORS = (
    mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink2.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink2.MAV_SYS_STATUS_SENSOR_LASER_POSITION
    | mavlink2.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink2.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink2.MAV_SYS_STATUS_AHRS
    | mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY
    | mavlink2.MAV_SYS_STATUS_PREARM_CHECK
)

#: AUTOPILOT_VERSION capabilities: only what the loopback implements.
CAPABILITIES = (
    mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
)

#: uint16 "unknown" of MAVLink (BATTERY_STATUS cells, GLOBAL_POSITION_INT heading).
UINT16_UNKNOWN = 0xFFFF


@dataclass(frozen=True)
class VehicleInfo:
    """What the loopback says about itself beyond the physics.

    Attributes
    ----------
    home : tuple of float
        Latitude, longitude (deg) and altitude above mean sea level (m) of the
        local origin (the nominal ground under the vehicle); PX4 SITL's default.
    battery_voltage_v : float
        Battery voltage reported (V), constant.
    battery_remaining_percent : int
        Battery charge reported (%), constant.
    firmware_version : tuple of int
        ``(major, minor, patch)`` reported in AUTOPILOT_VERSION.
    """

    home: tuple[float, float, float] = (47.397742, 8.545594, 488.0)
    battery_voltage_v: float = 16.0
    battery_remaining_percent: int = 90
    firmware_version: tuple[int, int, int] = (1, 15, 0)


def int16(value: int) -> int:
    """``value`` clamped to the int16 range of a MAVLink field."""
    return min(max(value, -0x8000), 0x7FFF)


class StreamEncoder:
    """Encodes the loopback's telemetry with a pymavlink protocol object.

    Parameters
    ----------
    mav : MAVLink
        The autopilot's pymavlink protocol object (its ids go into the headers).
    info : VehicleInfo
        Home, battery, firmware.
    range_limits_m : tuple of float
        DISTANCE_SENSOR ``(min_distance, max_distance)`` (m).
    """

    def __init__(self, mav: Any, info: VehicleInfo, range_limits_m: tuple[float, float]) -> None:
        self._mav = mav
        self._info = info
        self._range_limits_m = range_limits_m
        self._ping_seq = 0

    def encode(self, name: str, m: Measurement, boot_s: float, landed_state: int) -> Any | None:
        """The message ``name`` for measurement ``m`` at ``boot_s`` (s since boot), or None.

        None: nothing to report (DISTANCE_SENSOR without a range).
        """
        mav, boot_ms, boot_us = self._mav, int(boot_s * 1e3) & 0xFFFFFFFF, int(boot_s * 1e6)
        z = m.scalar("z")
        w, x, y, q_z = (float(value) for value in m.vector("attitude"))
        q_ned = quaternion_zup_to_ned((w, x, y, q_z))
        velocity_ned = zup_to_ned((0.0, 0.0, m.scalar("zdot")))
        if name == "LOCAL_POSITION_NED":
            return mav.local_position_ned_encode(boot_ms, 0.0, 0.0, -z, *velocity_ned)
        if name == "ODOMETRY":
            nan21 = [math.nan] * 21
            return mav.odometry_encode(
                boot_us,
                mavlink2.MAV_FRAME_LOCAL_NED,
                mavlink2.MAV_FRAME_BODY_FRD,
                0.0,
                0.0,
                -z,
                list(q_ned),
                *rotate(conjugate(q_ned), velocity_ned),
                0.0,
                0.0,
                0.0,
                nan21,
                nan21,
            )
        if name == "ATTITUDE":
            return mav.attitude_encode(boot_ms, *quaternion_to_euler(q_ned), 0.0, 0.0, 0.0)
        if name == "ATTITUDE_QUATERNION":
            return mav.attitude_quaternion_encode(boot_ms, *q_ned, 0.0, 0.0, 0.0)
        if name == "HIGHRES_IMU":
            force_body = rotate(conjugate(q_ned), zup_to_ned((0.0, 0.0, m.scalar("accel_z"))))
            return mav.highres_imu_encode(
                boot_us, *force_body, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 20.0, 0b111
            )
        if name == "DISTANCE_SENSOR":
            return self._distance(m, boot_ms)
        if name == "GLOBAL_POSITION_INT":
            lat, lon, alt = self._info.home
            return mav.global_position_int_encode(
                boot_ms,
                round(lat * 1e7),
                round(lon * 1e7),
                round((alt + z) * 1e3),
                round(z * 1e3),
                *(int16(round(v * 100)) for v in velocity_ned),
                UINT16_UNKNOWN,
            )
        if name == "EXTENDED_SYS_STATE":
            return mav.extended_sys_state_encode(mavlink2.MAV_VTOL_STATE_UNDEFINED, landed_state)
        if name == "SYS_STATUS":
            info = self._info
            return mav.sys_status_encode(
                SENSORS,
                SENSORS,
                SENSORS,
                0,
                round(info.battery_voltage_v * 1e3),
                -1,
                info.battery_remaining_percent,
                0,
                0,
                0,
                0,
                0,
                0,
            )
        if name == "BATTERY_STATUS":
            cells = [round(self._info.battery_voltage_v * 1e3)] + [UINT16_UNKNOWN] * 9
            return mav.battery_status_encode(
                0,
                mavlink2.MAV_BATTERY_FUNCTION_ALL,
                mavlink2.MAV_BATTERY_TYPE_LIPO,
                0x7FFF,
                cells,
                -1,
                -1,
                -1,
                self._info.battery_remaining_percent,
            )
        if name == "HOME_POSITION":
            lat, lon, alt = self._info.home
            return mav.home_position_encode(
                round(lat * 1e7),
                round(lon * 1e7),
                round(alt * 1e3),
                0.0,
                0.0,
                0.0,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
                boot_us,
            )
        if name == "PING":  # a ping request to everyone, as PX4 sends
            self._ping_seq = (self._ping_seq + 1) & 0xFFFFFFFF
            return mav.ping_encode(boot_us, self._ping_seq, 0, 0)
        if name == "AUTOPILOT_VERSION":
            return self.autopilot_version()
        raise KeyError(name)

    def autopilot_version(self) -> Any:
        """AUTOPILOT_VERSION: the capabilities implemented, the firmware version as PX4 packs it."""
        major, minor, patch = self._info.firmware_version
        official = 255  # FIRMWARE_VERSION_TYPE_OFFICIAL
        version = (major & 0xFF) << 24 | (minor & 0xFF) << 16 | (patch & 0xFF) << 8 | official
        zeros = [0] * 8
        return self._mav.autopilot_version_encode(
            CAPABILITIES, version, 0, 0, 0, zeros, zeros, zeros, 0, 0, 1
        )

    def _distance(self, m: Measurement, boot_ms: int) -> Any | None:
        reading = m.channels.get("range_m", math.nan)
        if math.isnan(reading):
            return None
        low, high = self._range_limits_m
        return self._mav.distance_sensor_encode(
            boot_ms,
            round(low * 100),
            round(high * 100),
            round(min(max(float(reading), 0.0), 655.35) * 100),
            mavlink2.MAV_DISTANCE_SENSOR_LASER,
            0,
            mavlink2.MAV_SENSOR_ROTATION_PITCH_270,
            0,
        )
