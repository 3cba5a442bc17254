"""Terrains the PogoX hops on, selectable by name, with configurable parameters.

* ``rigid``: a rigid plane at ``z = 0``.
* ``mattress`` (default): a lumped visco-elastic air mattress whose force
  depends on its deformation history: a surface plate of mass ``m_s`` on a
  *standard linear solid* suspension (a spring ``k1`` and a damper ``c1`` in
  parallel with a Maxwell branch, spring ``k2`` in series with damper ``c2``).
* ``flex``: a deformable slab made with MuJoCo ``flexcomp`` (3-D
  Saint Venant-Kirchhoff elasticity with Rayleigh damping), bottom pinned.

Each terrain contributes MJCF fragments (:class:`TerrainMjcf`) and names the
body whose drop is the terrain deflection. The surface at rest is the
nominal ground ``z = 0``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar, Protocol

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
    """

    worldbody: str
    tendon: str = ""
    surface_body: str | None = None
    range_visible: bool = True


class Terrain(Protocol):
    """A terrain: a frozen dataclass of parameters that writes its MJCF."""

    name: ClassVar[str]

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
TERRAINS: dict[str, type] = {t.name: t for t in (RigidTerrain, MattressTerrain, FlexTerrain)}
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
