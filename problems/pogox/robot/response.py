"""A terrain's response to one hop: energy lost over a contact and the surface's ringing.

The robot is dropped without thrust from ``apex`` (its body centre of mass,
at rest, the leg at full extension) and simulated with the control period set
to the MuJoCo step, so every physics step is sampled:

* **energy lost per contact**: the robot's energy at the next apex against
  its energy at touchdown, both above the touchdown height:
  ``1 - (apex_1 - z_nominal) / (apex_0 - z_nominal)``. At an apex the body
  and the foot are at rest and the leg relaxed, so this is the loss of the
  whole contact: the terrain's, the leg's damping and the leg-stop impact at
  liftoff (the rigid terrain shows the robot's own share);
* **ringing**: the surface deflection from the first liftoff until the next
  touchdown (at most ``window`` seconds), less its rest level (the mean of
  the last quarter of that stretch); its frequency from
  the zero crossings (half a period between two), its damping ratio from the
  decay of the peaks between the first and the last crossing (logarithmic
  decrement). A surface that crosses its mean fewer than
  :data:`MIN_CROSSINGS` times with an amplitude over ``1e-6 m`` does not
  ring (None).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np

from problems.pogox.robot.mjcf import make_plant
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.robot.terrains import Terrain

#: Zero crossings below which a surface does not ring.
MIN_CROSSINGS = 4


@dataclass(frozen=True)
class TerrainResponse:
    """What :func:`terrain_response` measured.

    Attributes
    ----------
    terrain : str
    energy_loss : float
        Fraction of the energy at touchdown lost by the next apex.
    apexes : tuple of float
        The drop apex and the next apex (m).
    ringing_hz : float or None
        Frequency of the surface motion after liftoff (Hz); None: no ringing.
    damping_ratio : float or None
        From the logarithmic decrement of the ringing; None without ringing.
    time : numpy.ndarray
        Times (s) of the surface samples after liftoff.
    deflection : numpy.ndarray
        Surface deflection (m, down) at those times.
    """

    terrain: str
    energy_loss: float
    apexes: tuple[float, float]
    ringing_hz: float | None
    damping_ratio: float | None
    time: np.ndarray
    deflection: np.ndarray

    def report(self) -> dict[str, object]:
        """JSON-ready figures."""
        return {
            "terrain": self.terrain,
            "energy_loss": self.energy_loss,
            "apexes_m": list(self.apexes),
            "ringing_hz": self.ringing_hz,
            "damping_ratio": self.damping_ratio,
        }


def ringing(time: np.ndarray, signal: np.ndarray) -> tuple[float | None, float | None]:
    """Frequency (Hz) and damping ratio of a decaying oscillation, or (None, None).

    Parameters
    ----------
    time, signal : numpy.ndarray, shape (T,)
        Sample times (s) and the oscillating signal, long enough to have
        settled over its last quarter.
    """
    x = signal - signal[3 * signal.size // 4 :].mean()  # the rest level the ringing decays to
    if np.abs(x).max() <= 1e-6:
        return None, None
    k = np.flatnonzero(np.sign(x[:-1]) * np.sign(x[1:]) < 0)
    if k.size < MIN_CROSSINGS:
        return None, None
    crossings = time[k] - x[k] * (time[k + 1] - time[k]) / (x[k + 1] - x[k])
    frequency = (k.size - 1) / (2 * (crossings[-1] - crossings[0]))
    peaks = [np.abs(x[a + 1 : b + 1]).max() for a, b in itertools.pairwise(k)]
    half_periods = len(peaks) - 1
    if half_periods < 1 or peaks[-1] <= 0:
        return float(frequency), None
    delta = 2 * math.log(peaks[0] / peaks[-1]) / half_periods  # per period
    return float(frequency), float(delta / math.sqrt(4 * math.pi**2 + delta**2))


def terrain_response(
    terrain: Terrain,
    robot: RobotParams | None = None,
    sim: SimulationParams | None = None,
    apex: float = 1.3,
    window: float = 0.15,
) -> TerrainResponse:
    """Drop the robot without thrust from ``apex`` (m) and measure the first contact.

    Parameters
    ----------
    terrain : Terrain
    robot, sim : RobotParams, SimulationParams, optional
        Defaults; the control period is set to ``sim.timestep``.
    apex : float
        Drop height of the body centre of mass (m).
    window : float
        Longest stretch of surface motion analysed after liftoff (s).
    """
    robot = robot or RobotParams()
    sim = dataclasses.replace(sim or SimulationParams(), dt=(sim or SimulationParams()).timestep)
    steps = round(4 * math.sqrt(2 * apex / sim.gravity) / sim.dt) + round(1 / sim.dt)
    with make_plant(robot, terrain, sim) as plant:
        plant.reset({"z": apex})
        rows = []
        for _ in range(steps):
            plant.step(0.0)
            truth, measured = plant.ground_truth(), plant.observe()
            rows.append(
                (
                    truth.time,
                    truth.z,
                    truth.zdot,
                    truth.terrain_deflection,
                    measured.scalar("contact"),
                )
            )
    t, z, zdot, deflection, contact = (np.array(column) for column in zip(*rows, strict=True))
    contact = contact.astype(bool)
    touchdown = int(np.argmax(contact))
    liftoff = touchdown + int(np.argmax(~contact[touchdown:]))
    rising = liftoff + int(np.argmax(zdot[liftoff:] <= 0.0))  # the next apex
    next_touchdown = (
        liftoff + int(np.argmax(contact[liftoff:])) if contact[liftoff:].any() else t.size
    )
    end = min(next_touchdown, liftoff + round(window / sim.dt))
    frequency, damping = ringing(t[liftoff:end], deflection[liftoff:end])
    z_nominal = robot.z_nominal
    loss = 1.0 - (float(z[rising]) - z_nominal) / (apex - z_nominal)
    return TerrainResponse(
        terrain.name,
        float(loss),
        (float(apex), float(z[rising])),
        frequency,
        damping,
        t[liftoff:end],
        deflection[liftoff:end],
    )
