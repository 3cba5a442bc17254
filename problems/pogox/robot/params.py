"""Physical and simulation parameters of the 1-D PogoX (SI units).

The robot is a quadrotor body on a vertical slide joint with a pogo leg below
it: a sprung slide joint (the leg spring, stopped at full extension) ending
in a spherical foot. The numbers are plausible for a small flying-hopping
robot of the PogoX kind; they are not identified from hardware.

The *nominal ground* is the terrain surface at rest (world ``z = 0``), and the
body height ``z`` is its centre of mass above it. ``z_nominal = leg_length``
is the body height when the foot touches the undeformed terrain with the leg
spring uncompressed (thesis section 3.2: ``z_N1 = L_max``).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RobotParams:
    """The 1-D PogoX robot.

    Attributes
    ----------
    body_mass : float
        Mass of the quadrotor body: frame, motors, batteries, computers (kg).
    foot_mass : float
        Mass of the foot and the sliding lower leg (kg).
    leg_length : float
        ``L_max``: distance from the body centre of mass to the sole of the
        foot with the leg spring uncompressed (m).
    leg_stiffness : float
        Leg spring stiffness (N/m); with the body mass it sets a rigid-ground
        stance of about ``pi * sqrt(m / k)`` = 0.11 s.
    leg_damping : float
        Viscous friction of the leg slide (N s/m).
    leg_travel : float
        Maximum leg compression before the hard stop (m).
    foot_radius : float
        Radius of the spherical foot (m).
    thrust_min, thrust_max_ratio : float
        Thrust bounds: ``thrust_min`` (N) and ``thrust_max_ratio`` times the
        total weight.
    range_sensor_x, range_sensor_z : float
        Where the downward range sensor sits in the body frame (m): beside the
        leg, ``range_sensor_x`` from its axis (more than ``foot_radius``, so the
        beam passes the foot), and ``range_sensor_z`` above the body centre of
        mass (negative: below it, near the underside of the frame). It reads the
        distance to the terrain surface beside the foot. -0.025 m puts the
        touchdown range (:attr:`touchdown_range`, 0.475 m) midway between two
        centimetre readings of MAVLink's DISTANCE_SENSOR, so that contact from
        the range is exact without noise (see ``RangeContactModel``).
    """

    body_mass: float = 1.0
    foot_mass: float = 0.05
    leg_length: float = 0.5
    leg_stiffness: float = 800.0
    leg_damping: float = 1.0
    leg_travel: float = 0.3
    foot_radius: float = 0.03
    thrust_min: float = 0.0
    thrust_max_ratio: float = 2.0
    range_sensor_x: float = 0.06
    range_sensor_z: float = -0.025

    @property
    def mass(self) -> float:
        """Total mass (kg)."""
        return self.body_mass + self.foot_mass

    def thrust_max(self, gravity: float) -> float:
        """Upper thrust bound (N) for the gravitational acceleration ``gravity`` (m/s^2)."""
        return self.thrust_max_ratio * self.mass * gravity

    @property
    def z_nominal(self) -> float:
        """Body height at touchdown on the undeformed terrain, spring uncompressed (m)."""
        return self.leg_length

    @property
    def touchdown_range(self) -> float:
        """Range reading at touchdown on the undeformed terrain, spring uncompressed (m)."""
        return self.leg_length + self.range_sensor_z


@dataclass(frozen=True)
class SimulationParams:
    """Timing and solver settings shared by every terrain.

    Attributes
    ----------
    dt : float
        Control (and data sampling) period (s): 200 Hz as in the thesis.
    timestep : float
        MuJoCo time step (s); divides ``dt``. 0.5 ms keeps the stiffest
        element of every terrain well resolved with the semi-implicit
        ``Euler`` integrator (joint damping implicit, springs explicit):
        the stiffest spring-mass pair, the mattress's Maxwell spring on its
        node (``sqrt(k2 / node_mass)`` = 1.2e3 rad/s), has
        ``omega * timestep = 0.6 < 2``; the flex slab was checked stable for
        Young's moduli up to 2e4 Pa and drops from 2.5 m.
    gravity : float
        Gravitational acceleration (m/s^2).
    integrator : str
        MuJoCo integrator. ``Euler`` conserves the energy of undamped
        springs; ``implicitfast`` does not support flex elasticity and
        ``discrete`` damps the leg spring numerically.
    contact_timeconst : float
        Time constant of the foot contacts and the leg stop (``solref``, s),
        at least twice the timestep.
    """

    dt: float = 0.005
    timestep: float = 0.0005
    gravity: float = 9.81
    integrator: str = "Euler"
    contact_timeconst: float = 0.002
