"""Terrains the PogoX hops on, selectable by name, with configurable parameters.

* ``rigid``: a rigid plane at ``z = 0``.
* ``mattress`` (default): a lumped visco-elastic air mattress whose force
  depends on its deformation history: a surface plate of mass ``m_s`` on a
  *standard linear solid* suspension (a spring ``k1`` and a damper ``c1`` in
  parallel with a Maxwell branch, spring ``k2`` in series with damper ``c2``).
* ``air-mattress``: the section of a camping air mattress under the foot, a
  light plate on a sealed air volume (an adiabatic gas spring, stiffening with
  the deflection) with the fabric's damping; derived from a physical
  description in :class:`AirMattressTerrain`. Its surface rings after the
  foot leaves.
* ``flex``: a deformable slab made with MuJoCo ``flexcomp`` (3-D
  Saint Venant-Kirchhoff elasticity with Rayleigh damping), bottom pinned.

Each terrain contributes MJCF fragments (:class:`TerrainMjcf`), names the
body whose drop is the terrain deflection, and may give passive force laws of
its joints (forces MuJoCo's linear joint springs cannot express, applied by
:class:`~hybrid_deepc.plants.mujoco.MujocoPlant`). The surface at rest is the
nominal ground ``z = 0``.

Measured response (``hybrid-deepc pogox terrain --terrain NAME``, see
:mod:`problems.pogox.robot.response`: the robot dropped without thrust from a
1.3 m apex; the energy lost over the first contact as a fraction of the energy
at touchdown, the robot's own leg damping and leg-stop impact included; the
surface's ringing after the foot leaves, from the zero crossings of its
motion sampled at every MuJoCo step):

=============  ==================  ====================  ==================
terrain        energy lost         ringing (Hz)          damping ratio
=============  ==================  ====================  ==================
rigid          0.195               none                  -
mattress       0.714               none (creeps back)    -
air-mattress   0.134               76.3 (derived 76.8)   0.102 (derived 0.1)
flex           0.203               10.2                  0.39
=============  ==================  ====================  ==================

The rigid floor's loss is the robot's own (the foot's impact, the leg's
damping and its stop). The air mattress loses less than the rigid floor: its
light plate takes the foot's impact and gives most of the energy back.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

from hybrid_deepc.plants.mujoco import PassiveForceLaw
from problems.pogox.robot.params import SimulationParams
from problems.pogox.types import PogoXError


@dataclass(frozen=True)
class TerrainMjcf:
    """MJCF fragments of a terrain.

    Attributes
    ----------
    worldbody : str
        Elements inside ``<worldbody>``.
    tendon : str
        Elements inside ``<tendon>`` (may be empty).
    surface_body : str or None
        Body whose drop below its rest height is the terrain deflection.
    range_visible : bool
        Whether a MuJoCo ``rangefinder`` sees the surface; rangefinders
        intersect geoms only, so a flex surface is invisible to them.
    passive_forces : dict of str to PassiveForceLaw
        Joint name to its nonlinear passive force law (empty: none).
    """

    worldbody: str
    tendon: str = ""
    surface_body: str | None = None
    range_visible: bool = True
    passive_forces: dict[str, PassiveForceLaw] = field(default_factory=dict)


class Terrain(Protocol):
    """A terrain: a frozen dataclass of parameters that writes its MJCF."""

    name: ClassVar[str]
    #: What makes it a dataclass (``dataclasses.asdict`` reads its parameters).
    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]

    def mjcf(self, sim: SimulationParams) -> TerrainMjcf:
        """The terrain's MJCF fragments for the simulation settings ``sim``."""
        ...


@dataclass(frozen=True)
class RigidTerrain:
    """A rigid floor: the plane ``z = 0``."""

    name: ClassVar[str] = "rigid"

    def mjcf(self, sim: SimulationParams) -> TerrainMjcf:
        """A collidable plane at the nominal ground."""
        return TerrainMjcf(worldbody='<geom name="ground" type="plane" size="2 2 0.1"/>')


@dataclass(frozen=True)
class MattressTerrain:
    """Lumped air mattress: surface mass on a standard-linear-solid suspension.

    With ``s`` the surface displacement (m, up), the suspension force on the
    plate is ``-k1 s - c1 sdot - f_M`` with the Maxwell force obeying
    ``f_M + (c2 / k2) fdot_M = c2 sdot``: fast presses meet the stiffness
    ``k1 + k2``, slow ones only ``k1``, and the force depends on the
    deformation history through ``f_M`` (relaxation time ``c2 / k2``).

    MuJoCo realisation, with no callbacks: the plate is a body on a slide
    joint with stiffness ``k1`` (preloaded through ``springref`` so that it
    rests at ``z = 0`` under its weight) and damping ``c1``; the Maxwell node
    is a second slide body with damping ``c2`` to the world, gravity
    compensated and of small mass ``node_mass`` (its inertial time constant
    ``node_mass / c2`` is far below the time step, so it acts massless), tied
    to the plate by a fixed tendon ``q_plate - q_node`` of stiffness ``k2``.

    Attributes
    ----------
    surface_mass : float
        Moving mass of the top membrane and the air it drags (kg).
    stiffness, damping : float
        ``k1`` (N/m) and ``c1`` (N s/m), the parallel branch (air pressure).
    maxwell_stiffness, maxwell_damping : float
        ``k2`` (N/m) and ``c2`` (N s/m), the Maxwell branch (air flow).
    node_mass : float
        Mass of the Maxwell node (kg), small.
    half_width, thickness : float
        Half width and thickness of the top plate (m).
    """

    name: ClassVar[str] = "mattress"
    surface_mass: float = 0.3
    stiffness: float = 600.0
    damping: float = 2.0
    maxwell_stiffness: float = 1500.0
    maxwell_damping: float = 30.0
    node_mass: float = 1e-3
    half_width: float = 0.4
    thickness: float = 0.04

    def mjcf(self, sim: SimulationParams) -> TerrainMjcf:
        """Plate, Maxwell node and the tendon spring between them."""
        preload = self.surface_mass * sim.gravity / self.stiffness
        worldbody = f"""
    <body name="mattress_surface" pos="0 0 {-self.thickness / 2}">
      <joint name="mattress_z" type="slide" axis="0 0 1" stiffness="{self.stiffness}"
             springref="{preload}" damping="{self.damping}"/>
      <inertial pos="0 0 0" mass="{self.surface_mass}" diaginertia="0.01 0.01 0.01"/>
      <geom name="mattress_top" type="box" mass="0" rgba="0.2 0.4 0.8 1"
            size="{self.half_width} {self.half_width} {self.thickness / 2}"/>
    </body>
    <body name="mattress_maxwell_node" pos="0 0 -0.3" gravcomp="1">
      <joint name="mattress_maxwell" type="slide" axis="0 0 1" damping="{self.maxwell_damping}"/>
      <inertial pos="0 0 0" mass="{self.node_mass}" diaginertia="1e-6 1e-6 1e-6"/>
    </body>"""
        tendon = f"""
    <fixed name="mattress_maxwell_spring" stiffness="{self.maxwell_stiffness}" springlength="0">
      <joint joint="mattress_z" coef="1"/>
      <joint joint="mattress_maxwell" coef="-1"/>
    </fixed>"""
        return TerrainMjcf(worldbody=worldbody, tendon=tendon, surface_body="mattress_surface")


@dataclass(frozen=True)
class AirMattressTerrain:
    """The section of a camping air mattress under the foot: a plate on a sealed gas spring.

    Physical description (every parameter below follows from it, fixed before
    any controller ran on this terrain): a flocked-PVC camping air mattress,
    1.90 m x 0.60 m, made of six longitudinal tubes of diameter
    ``D = 0.10 m``, each sealed by its own valve (a multi-chamber mattress:
    one puncture does not empty it), inflated to a gauge pressure of 3 kPa
    (the middle of the 2-4 kPa of such mattresses), at 20 degC. The foot
    lands on one tube.

    * **Sealed volume**: one tube, ``V0 = pi (D/2)^2 L`` = pi 0.05^2 1.90 =
      0.0149 m^3.
    * **Section under the foot** (the plate): the width of the tube by a
      dent of one and a half tube diameters along it (the fabric's tension
      spreads the dent beyond the 3 cm foot), ``A = 0.10 m x 0.15 m`` =
      0.015 m^2. Pressing it by ``d`` reduces the volume by ``A d``.
    * **Gas spring** (adiabatic, ``p V^gamma = const``, ``gamma = 1.4``; the
      stance lasts about 0.1 s, too short for heat exchange through the
      fabric), absolute inflation pressure ``p0 = 101325 + 3000 Pa``::

          F_gas(d) = A (p0 (V0 / (V0 - A d))^gamma - p0)       (N, up)

      on top of the preload that holds the plate at rest (its weight, carried
      by the fabric tension against the gauge pressure). Its stiffness at
      rest is ``k0 = gamma p0 A^2 / V0`` = 1.4 104325 0.015^2 / 0.0149 =
      2.20e3 N/m and grows with the deflection (``(1 - A d / V0)^-(gamma+1)``:
      +7 % at the 27 mm a 60 N stance force presses).
    * **Plate mass** ``m``: the fabric of the section, 0.35 mm PVC (1.3
      g/cm^3) plus flocking, 0.5 kg/m^2 x 0.015 m^2 = 7.5 g, plus the air
      under it that moves with it, ``rho A D`` = 1.24 kg/m^3 x 0.015 m^2 x
      0.10 m = 1.9 g: ``m = 9.4 g``.
    * **Damping**: the fabric's hysteresis, a loss factor ``eta = 0.2`` of
      plasticised PVC at room temperature and tens of hertz, is at resonance
      a viscous damping ratio ``zeta = eta / 2 = 0.1``:
      ``c = 2 zeta sqrt(k0 m)`` = 0.2 sqrt(2.20e3 0.0094) = 0.91 N s/m.
      The air's flow along the tube is taken as part of it.
    * **Bottoming**: the plate cannot go deeper than the tube, ``D``
      (a joint limit; never reached by the robot).

    Predicted ringing after the foot leaves: ``omega0 = sqrt(k0 / m)`` = 484
    rad/s, damped ``omega0 sqrt(1 - zeta^2)``: 76.8 Hz, below the 100 Hz
    Nyquist frequency of the 200 Hz data. At MuJoCo's 0.5 ms step
    ``omega0 h = 0.24``: the explicit gas spring is well resolved.

    MuJoCo realisation: the plate is a body on a slide joint with the damping
    ``c`` (MuJoCo's, implicit) and a range ``[-D, D]``; the preload and the
    gas spring are its passive force law (:attr:`TerrainMjcf.passive_forces`).

    Attributes
    ----------
    gauge_pressure : float
        Inflation pressure above the atmosphere (Pa).
    atmospheric_pressure : float
        (Pa).
    gamma : float
        Heat-capacity ratio of air (adiabatic compression).
    tube_diameter, tube_length : float
        The sealed tube (m).
    section_length : float
        Length of the dent along the tube (m); the section is
        ``tube_diameter x section_length``.
    fabric_areal_density : float
        (kg/m^2).
    air_density : float
        At the inflation pressure and 20 degC (kg/m^3).
    damping_ratio : float
        ``zeta`` of the fabric at resonance.
    plate_thickness : float
        Thickness of the plate's collision box (m); its mass is the section's.
    """

    name: ClassVar[str] = "air-mattress"
    gauge_pressure: float = 3000.0
    atmospheric_pressure: float = 101325.0
    gamma: float = 1.4
    tube_diameter: float = 0.10
    tube_length: float = 1.90
    section_length: float = 0.15
    fabric_areal_density: float = 0.5
    air_density: float = 1.24
    damping_ratio: float = 0.1
    plate_thickness: float = 0.01

    @property
    def area(self) -> float:
        """``A``, the section under the foot (m^2)."""
        return self.tube_diameter * self.section_length

    @property
    def volume(self) -> float:
        """``V0``, the sealed tube (m^3)."""
        return math.pi * (self.tube_diameter / 2) ** 2 * self.tube_length

    @property
    def absolute_pressure(self) -> float:
        """``p0`` (Pa)."""
        return self.atmospheric_pressure + self.gauge_pressure

    @property
    def plate_mass(self) -> float:
        """``m``: the section's fabric and the air under it (kg)."""
        return self.area * (self.fabric_areal_density + self.air_density * self.tube_diameter)

    @property
    def stiffness(self) -> float:
        """``k0 = gamma p0 A^2 / V0``, the gas spring's stiffness at rest (N/m)."""
        return self.gamma * self.absolute_pressure * self.area**2 / self.volume

    @property
    def damping(self) -> float:
        """``c = 2 zeta sqrt(k0 m)`` (N s/m)."""
        return 2 * self.damping_ratio * math.sqrt(self.stiffness * self.plate_mass)

    @property
    def ringing_frequency(self) -> float:
        """Predicted damped ringing frequency ``sqrt(k0 / m) sqrt(1 - zeta^2) / (2 pi)`` (Hz)."""
        omega0 = math.sqrt(self.stiffness / self.plate_mass)
        return omega0 * math.sqrt(1 - self.damping_ratio**2) / (2 * math.pi)

    def gas_force(self, deflection: float) -> float:
        """``F_gas(d)`` (N, up) for the deflection ``d`` (m, down), zero at rest."""
        area, volume, pressure = self.area, self.volume, self.absolute_pressure
        return area * pressure * ((volume / (volume - area * deflection)) ** self.gamma - 1.0)

    def mjcf(self, sim: SimulationParams) -> TerrainMjcf:
        """The plate on its slide joint, with the preload and gas spring as its force law."""
        if not 0 < self.tube_diameter * self.area < self.volume:
            raise PogoXError("air-mattress: the section's stroke must be smaller than the tube")
        preload = self.plate_mass * sim.gravity
        half = (self.tube_diameter / 2, self.section_length / 2, self.plate_thickness / 2)
        worldbody = f"""
    <body name="air_mattress_surface" pos="0 0 {-self.plate_thickness / 2}">
      <joint name="air_mattress_z" type="slide" axis="0 0 1" damping="{self.damping}"
             range="{-self.tube_diameter} {self.tube_diameter}"/>
      <inertial pos="0 0 0" mass="{self.plate_mass}" diaginertia="1e-5 1e-5 1e-5"/>
      <geom name="air_mattress_top" type="box" mass="0" rgba="0.2 0.6 0.8 1"
            size="{half[0]} {half[1]} {half[2]}"/>
    </body>"""

        def law(position: float, velocity: float) -> float:
            return preload + self.gas_force(-position)

        return TerrainMjcf(
            worldbody=worldbody,
            surface_body="air_mattress_surface",
            passive_forces={"air_mattress_z": law},
        )


@dataclass(frozen=True)
class FlexTerrain:
    """A deformable slab built with MuJoCo ``flexcomp`` (quadratic dofs, bottom pinned).

    The slab is a 3-D grid of tetrahedra whose motion is parametrised by the
    nodes of a quadratic interpolation (``dof="quadratic"``, ``2 cells + 1``
    nodes along each horizontal axis, 3 through the thickness); the bottom
    nodes are pinned to the world. Collisions use the finer vertex grid
    ``vertices`` x ``vertices`` x 3. Under its own weight the default slab
    sags by about 1 mm, which is left in (the nominal ground is the
    undeformed top). Flex elasticity needs the ``Euler`` (explicit) or
    ``discrete`` integrator; the parameters are tuned on MuJoCo 4.0, whose
    elastic constants differ from 3.x (see its changelog).

    Attributes
    ----------
    young : float
        Young's modulus (Pa).
    poisson : float
        Poisson's ratio.
    rayleigh_damping : float
        Stiffness-proportional Rayleigh damping (s).
    mass : float
        Total mass of the slab (kg).
    width, thickness : float
        Side length and thickness of the slab (m).
    cells : int
        Interpolation cells along each horizontal axis (1 or 2).
    vertices : int
        Collision vertices along each horizontal axis.
    radius : float
        Collision radius of the flex elements (m).
    """

    name: ClassVar[str] = "flex"
    young: float = 2e3
    poisson: float = 0.3
    rayleigh_damping: float = 0.002
    mass: float = 1.0
    width: float = 0.6
    thickness: float = 0.15
    cells: int = 1
    vertices: int = 7
    radius: float = 0.005

    def mjcf(self, sim: SimulationParams) -> TerrainMjcf:
        """The flexcomp, positioned so that its undeformed top surface is at ``z = 0``."""
        if self.cells not in (1, 2):
            raise PogoXError(f"flex terrain cells must be 1 or 2, got {self.cells}")
        if self.vertices < 3:
            raise PogoXError(f"flex terrain vertices must be at least 3, got {self.vertices}")
        nodes = 2 * self.cells
        spacing = self.width / (self.vertices - 1)
        worldbody = f"""
    <flexcomp name="flex" type="grid" dim="3" dof="quadratic" mass="{self.mass}"
              count="{self.vertices} {self.vertices} 3" cellcount="{self.cells} {self.cells} 1"
              spacing="{spacing} {spacing} {self.thickness / 2}"
              pos="0 0 {-self.thickness / 2 - self.radius}" radius="{self.radius}"
              rgba="0.2 0.4 0.8 1">
      <contact condim="1" selfcollide="none" solref="{sim.contact_timeconst} 1"/>
      <elasticity young="{self.young}" poisson="{self.poisson}" damping="{self.rayleigh_damping}"/>
      <pin gridrange="0 0 0 {nodes} {nodes} 0"/>
    </flexcomp>"""
        center = self.cells
        return TerrainMjcf(
            worldbody=worldbody, surface_body=f"flex_{center}_{center}_2", range_visible=False
        )


#: Terrains by name; ``mattress`` is the default.
TERRAINS: dict[str, type] = {
    t.name: t for t in (RigidTerrain, MattressTerrain, AirMattressTerrain, FlexTerrain)
}
DEFAULT_TERRAIN = MattressTerrain.name


def make_terrain(name: str, overrides: dict[str, str] | None = None) -> Terrain:
    """Build a terrain by name, overriding parameters given as text.

    Parameters
    ----------
    name : str
        One of :data:`TERRAINS`.
    overrides : dict of str to str, optional
        Parameter name to value (parsed with the field's type).

    Raises
    ------
    PogoXError
        On an unknown terrain, parameter, or a value that does not parse.
    """
    if name not in TERRAINS:
        raise PogoXError(f"unknown terrain '{name}'; choose one of {', '.join(TERRAINS)}")
    cls = TERRAINS[name]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values = {}
    for key, text in (overrides or {}).items():
        if key not in fields:
            known = ", ".join(fields) or "none"
            raise PogoXError(f"terrain '{name}' has no parameter '{key}' (parameters: {known})")
        kind = int if fields[key].type in ("int", int) else float
        try:
            values[key] = kind(text)
        except ValueError as error:
            raise PogoXError(
                f"terrain parameter {key}={text!r} is not a valid {kind.__name__}"
            ) from error
    return cls(**values)


def terrain_parameters(terrain: Terrain) -> dict[str, float | int | str]:
    """The terrain's name and parameters as a JSON-ready dict."""
    return {"name": terrain.name, **dataclasses.asdict(terrain)}
