"""PX4 telemetry messages -> :class:`~hybrid_deepc.plants.Measurement` (z-up, SI).

The measurement reports the :data:`~hybrid_deepc.plants.base.VERTICAL_CHANNELS`.

Sources: the body's position and velocity from LOCAL_POSITION_NED or ODOMETRY,
its attitude from ATTITUDE, the specific force from HIGHRES_IMU and the
downward range from DISTANCE_SENSOR. See :mod:`hybrid_deepc.plants.px4.frames`
for the frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from hybrid_deepc.plants.base import Measurement, Reading
from hybrid_deepc.plants.px4.frames import (
    Quaternion,
    euler_to_quaternion,
    quaternion_ned_to_zup,
    rotate,
)
from hybrid_deepc.plants.px4.link import mavlink2

#: Position sources the adapter can read.
POSITION_SOURCES = ("LOCAL_POSITION_NED", "ODOMETRY")

#: The fields each telemetry message contributes to a measurement.
USED_FIELDS = {
    "LOCAL_POSITION_NED": ("z", "vz"),
    "ODOMETRY": ("z", "vx", "vy", "vz", "q"),
    "ATTITUDE": ("roll", "pitch", "yaw"),
    "HIGHRES_IMU": ("xacc", "yacc", "zacc"),
    "DISTANCE_SENSOR": ("current_distance",),
}


#: The field that stamps each telemetry message (autopilot boot time, ms or us).
TIMESTAMP_FIELDS = {
    "LOCAL_POSITION_NED": "time_boot_ms",
    "ODOMETRY": "time_usec",
    "ATTITUDE": "time_boot_ms",
    "HIGHRES_IMU": "time_usec",
    "DISTANCE_SENSOR": "time_boot_ms",
}


def sample_stamp(message: Any) -> float:
    """The message's own timestamp: seconds since the autopilot booted."""
    field = TIMESTAMP_FIELDS[message.get_type()]
    return getattr(message, field) * (1e-3 if field == "time_boot_ms" else 1e-6)


def usable(message: Any) -> bool:
    """Whether every field of ``message`` named in :data:`USED_FIELDS` is finite.

    PX4 sends NaN for estimates it does not have; such messages are dropped at
    the boundary (and then count as missing for the link monitor).
    """
    for field in USED_FIELDS[message.get_type()]:
        value = getattr(message, field)
        values = value if isinstance(value, list | tuple) else (value,)
        if not all(math.isfinite(v) for v in values):
            return False
    return True


@dataclass(frozen=True)
class RangeContactModel:
    """Foot contact and leg compression from the downward range sensor.

    The range sensor looks down from the body; with the leg at rest length and
    the foot just touching the surface it reads ``touchdown_range_m``. A
    shorter reading means the leg is compressed by the difference (the surface
    may itself be deflected, e.g. an air mattress: the range sees the surface).

    Attributes
    ----------
    touchdown_range_m : float
        Range reading at touchdown with the leg at rest length (m).
    contact_threshold_m : float
        Compression above which the foot counts as in contact (m). DISTANCE_SENSOR
        reports whole centimetres. With ``touchdown_range_m`` midway between two
        whole centimetres (e.g. 0.475 m) every reading is either below it or
        above it, and a threshold of 0 decides contact exactly for a noiseless
        sensor; with ``touchdown_range_m`` on a whole centimetre, the reading
        equal to it stands for compressions of -0.5 to 0.5 cm and the contact
        events come up to 0.5 cm of leg travel early or late. A noisy sensor
        needs a threshold above its noise.
    """

    touchdown_range_m: float
    contact_threshold_m: float = 0.01

    def leg(self, range_m: float) -> tuple[bool, float]:
        """``(contact, leg_compression)`` (m, >= 0) for the range reading ``range_m`` (m)."""
        compression = max(0.0, self.touchdown_range_m - range_m)
        return compression > self.contact_threshold_m, compression


def vertical_state(message: Any, origin_height_m: float) -> tuple[float, float, float]:
    """``(time, z, zdot)`` (s, m, m/s; z-up) from LOCAL_POSITION_NED or ODOMETRY.

    ``origin_height_m`` is the height of the local NED origin above the nominal
    ground. ODOMETRY velocities in the body frame (``child_frame_id``
    MAV_FRAME_BODY_FRD, as PX4 sends them) are rotated into NED first.
    """
    if message.get_type() == "LOCAL_POSITION_NED":
        return message.time_boot_ms * 1e-3, origin_height_m - message.z, -message.vz
    velocity = (message.vx, message.vy, message.vz)
    if message.child_frame_id == mavlink2.MAV_FRAME_BODY_FRD:
        velocity = rotate(tuple(message.q), velocity)
    return message.time_usec * 1e-6, origin_height_m - message.z, -velocity[2]


def attitude_ned(message: Any) -> Quaternion:
    """The FRD -> NED attitude quaternion of an ATTITUDE message."""
    return euler_to_quaternion(message.roll, message.pitch, message.yaw)


def specific_force_z(imu: Any, q_ned: Quaternion) -> float:
    """Vertical specific force (m/s^2, z-up; +9.81 at rest) from HIGHRES_IMU body-FRD accels."""
    return -rotate(q_ned, (imu.xacc, imu.yacc, imu.zacc))[2]


def range_reading(message: Any) -> float | None:
    """The DISTANCE_SENSOR reading (m), or None when outside its valid interval."""
    if message.min_distance <= message.current_distance <= message.max_distance:
        return message.current_distance * 1e-2
    return None


def measurement(
    position: Any,
    attitude: Any,
    imu: Any,
    distance: Any | None,
    origin_height_m: float,
    contact_model: RangeContactModel | None,
) -> Measurement:
    """Assemble a :class:`Measurement` (the vertical channels) from the newest telemetry messages.

    Parameters
    ----------
    position : LOCAL_POSITION_NED or ODOMETRY message
        Gives ``time`` (autopilot boot time of the sample, s), ``z``, ``zdot``.
    attitude : ATTITUDE message
        Body attitude, reported as a z-up (FLU -> NWU) quaternion.
    imu : HIGHRES_IMU message
        Gives ``accel_z``.
    distance : DISTANCE_SENSOR message or None
        Gives ``range_m`` (NaN outside the sensor's interval; no such channel
        without the message), and contact and leg compression through
        ``contact_model``.
    origin_height_m : float
        Height of the local NED origin above the nominal ground (m).
    contact_model : RangeContactModel or None
        Without one (or without a valid range), ``contact`` is 0.0 and
        ``leg_compression`` 0: PX4 itself has no contact sensor.
    """
    time, z, zdot = vertical_state(position, origin_height_m)
    q_ned = attitude_ned(attitude)
    range_m = None if distance is None else range_reading(distance)
    contact, compression = False, 0.0
    if contact_model is not None and range_m is not None:
        contact, compression = contact_model.leg(range_m)
    channels: dict[str, Reading] = {
        "z": z,
        "zdot": zdot,
        "accel_z": specific_force_z(imu, q_ned),
        "contact": float(contact),
        "leg_compression": compression,
        "attitude": np.array(quaternion_ned_to_zup(q_ned)),
    }
    if distance is not None:
        channels["range_m"] = math.nan if range_m is None else range_m
    return Measurement(time, channels)
