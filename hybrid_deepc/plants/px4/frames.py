"""Frame conversions between PX4 (NED world, FRD body) and the plant frame (z-up).

PX4 reports positions and velocities in a local North-East-Down (NED) frame and
attitudes as the rotation from a Forward-Right-Down (FRD) body frame to NED.
The plants of hybrid_deepc are z-up. Here the z-up world frame is
North-West-Up (NWU) and the body frame is Forward-Left-Up (FLU): both are the
PX4 frames turned by 180 degrees about their x axis, so

- a vector maps as ``(x, y, z) -> (x, -y, -z)`` in both directions,
- a quaternion ``(w, x, y, z)`` maps as ``(w, x, -y, -z)`` in both directions,
- level and facing north is the identity attitude in both conventions, so the
  identity attitude of the 1-D robot commands PX4 to hold level with yaw 0.

Heights and vertical velocities only change sign: ``z_up = -z_ned``.
Quaternions are ``(w, x, y, z)`` tuples of floats, unit norm, rotating body
vectors into the world frame.
"""

from __future__ import annotations

import math

Vector = tuple[float, float, float]
Quaternion = tuple[float, float, float, float]


def ned_to_zup(vector: Vector) -> Vector:
    """A NED (or FRD) vector in the NWU (or FLU) frame; the map is its own inverse."""
    x, y, z = vector
    return (x, -y, -z)


def quaternion_ned_to_zup(q: Quaternion) -> Quaternion:
    """The FRD->NED attitude ``q`` as the FLU->NWU attitude; the map is its own inverse."""
    w, x, y, z = q
    return (w, x, -y, -z)


# Both maps are involutions: the same function converts back.
zup_to_ned = ned_to_zup
quaternion_zup_to_ned = quaternion_ned_to_zup


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> Quaternion:
    """Quaternion of the aerospace Z-Y-X Euler angles (rad), as MAVLink ATTITUDE reports them.

    The result rotates FRD body vectors into NED: yaw about down, then pitch
    about the new right axis, then roll about forward.
    """
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quaternion_to_euler(q: Quaternion) -> tuple[float, float, float]:
    """Z-Y-X Euler angles ``(roll, pitch, yaw)`` (rad) of a unit quaternion.

    The inverse of :func:`euler_to_quaternion` (pitch in [-pi/2, pi/2]).
    """
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def rotate(q: Quaternion, vector: Vector) -> Vector:
    """Rotate ``vector`` by the unit quaternion ``q`` (body -> world)."""
    w, x, y, z = q
    vx, vy, vz = vector
    # v' = v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def conjugate(q: Quaternion) -> Quaternion:
    """The inverse rotation of the unit quaternion ``q``."""
    w, x, y, z = q
    return (w, -x, -y, -z)
