"""The MJCF model of the 1-D PogoX on a terrain, and its MuJoCo plant.

Kinematic tree (world z up)::

    world
    +-- terrain bodies (see problems.pogox.robot.terrains)
    +-- pogo_body    slide joint body_z (the thrust motor acts on it), IMU site,
    |                downward range-sensor site beside the leg
        +-- pogo_foot    slide joint leg (+z = compression, spring k, stop at
                         0 = full extension), foot sphere, touch site

The body frame origin is its centre of mass. At ``qpos = 0`` the body is at
``z = 1 m`` with the leg fully extended; :meth:`MujocoPlant.reset` moves it.

The range sensor (``RobotParams.range_sensor_x``, ``range_sensor_z``) reads the
distance from the underside of the body to the terrain surface beside the
foot; it is bound (``Measurement.range_m``) on every terrain whose surface a
MuJoCo rangefinder can see (not ``flex``).
"""

from __future__ import annotations

from hybrid_deepc.plants.mujoco import MeasurementNoise, MujocoBindings, MujocoPlant
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.robot.terrains import Terrain, TerrainMjcf

#: The robot's joints (the body's height and the leg), carried over when the terrain changes.
ROBOT_JOINTS = ("body_z", "leg")


def pogox_mjcf(robot: RobotParams, terrain: Terrain, sim: SimulationParams) -> str:
    """MJCF XML of PogoX on ``terrain``.

    Parameters
    ----------
    robot : RobotParams
    terrain : Terrain
    sim : SimulationParams

    Returns
    -------
    str
        A complete ``<mujoco>`` document.
    """
    return _assemble(robot, terrain.mjcf(sim), sim)


def _assemble(robot: RobotParams, ground: TerrainMjcf, sim: SimulationParams) -> str:
    r = robot
    solref = f"{sim.contact_timeconst} 1"
    foot_offset = r.leg_length - r.foot_radius
    tendon = f"<tendon>{ground.tendon}\n  </tendon>" if ground.tendon else ""
    return f"""<mujoco model="pogox-1d-{ground.surface_body or "rigid"}">
  <compiler autolimits="true"/>
  <option timestep="{sim.timestep}" integrator="{sim.integrator}" gravity="0 0 {-sim.gravity}"/>
  <default>
    <geom condim="1" solref="{solref}"/>
  </default>
  <worldbody>
    <light pos="0 -2 3" dir="0 1 -1"/>
    <geom name="floor_visual" type="plane" size="2 2 0.1" pos="0 0 -0.4" contype="0"
          conaffinity="0" rgba="0.5 0.5 0.5 1"/>{ground.worldbody}
    <body name="pogo_body" pos="0 0 1">
      <joint name="body_z" type="slide" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="{r.body_mass}" diaginertia="0.01 0.01 0.02"/>
      <geom name="frame" type="box" size="0.15 0.15 0.03" mass="0" contype="0" conaffinity="0"
            rgba="0.8 0.3 0.2 1"/>
      <site name="imu" pos="0 0 0"/>
      <site name="range" pos="{r.range_sensor_x} 0 {r.range_sensor_z}" zaxis="0 0 -1"
            size="0.005"/>
      <body name="pogo_foot" pos="0 0 {-foot_offset}">
        <joint name="leg" type="slide" axis="0 0 1" stiffness="{r.leg_stiffness}"
               damping="{r.leg_damping}" range="0 {r.leg_travel}" solreflimit="{solref}"/>
        <inertial pos="0 0 0" mass="{r.foot_mass}" diaginertia="1e-5 1e-5 1e-5"/>
        <geom name="foot" type="sphere" size="{r.foot_radius}" mass="0" rgba="0.1 0.1 0.1 1"/>
        <geom name="leg_tube" type="capsule" fromto="0 0 0 0 0 {foot_offset}" size="0.01"
              mass="0" contype="0" conaffinity="0"/>
        <site name="foot_touch" type="sphere" size="{1.2 * r.foot_radius}"/>
      </body>
    </body>
  </worldbody>
  {tendon}
  <actuator>
    <motor name="thrust" joint="body_z" ctrlrange="{r.thrust_min} {r.thrust_max(sim.gravity)}"/>
  </actuator>
  <sensor>
    <accelerometer name="imu_accel" site="imu"/>
    <touch name="foot_touch" site="foot_touch"/>
    <rangefinder name="range" site="range"/>
  </sensor>
</mujoco>
"""


def pogox_bindings(terrain: Terrain, sim: SimulationParams) -> MujocoBindings:
    """The adapter bindings of :func:`pogox_mjcf`'s element names."""
    ground = terrain.mjcf(sim)
    return MujocoBindings(
        body="pogo_body",
        body_joint="body_z",
        thrust_actuator="thrust",
        accelerometer="imu_accel",
        touch_sensor="foot_touch",
        foot_geom="foot",
        leg_joint="leg",
        terrain_body=ground.surface_body,
        range_sensor="range" if ground.range_visible else None,
    )


def make_plant(
    robot: RobotParams,
    terrain: Terrain,
    sim: SimulationParams,
    noise: MeasurementNoise | None = None,
) -> MujocoPlant:
    """The MuJoCo plant of PogoX on ``terrain`` at the control period ``sim.dt``.

    The terrain's passive force laws (:attr:`TerrainMjcf.passive_forces`) act
    on its joints before every MuJoCo step.
    """
    return MujocoPlant(
        pogox_mjcf(robot, terrain, sim),
        pogox_bindings(terrain, sim),
        sim.dt,
        noise=noise,
        passive_forces=terrain.mjcf(sim).passive_forces,
    )
