"""Data collection: PogoX hopping under the PD height controller (thesis section 3.5).

``hybrid-deepc pogox collect`` runs the PD height controller through the
hand-crafted apex-height schedule (levels 1.0 to 1.6 m by default) on a
terrain and records every control period (200 Hz) into a dataset folder,
cycle by cycle. The run is a pure function of its configuration and seed.
"""

from __future__ import annotations

import dataclasses
import json
import platform
import sys
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from tqdm import tqdm

from hybrid_deepc import __version__
from hybrid_deepc.errors import CacheError
from hybrid_deepc.io import warn_recompute
from hybrid_deepc.plants.base import GroundTruth
from hybrid_deepc.plants.mujoco import MeasurementNoise, MujocoPlant
from problems.pogox.control.pd import ControlOutput, PDGains, PDHeightController, height_schedule
from problems.pogox.data.dataset import FIELDS, DatasetWriter, PogoXDataset, load_dataset
from problems.pogox.robot.mjcf import make_plant
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.robot.terrains import Terrain, terrain_parameters
from problems.pogox.types import PogoXError, VerticalMeasurement


@dataclass(frozen=True)
class CollectionConfig:
    """What to collect.

    Attributes
    ----------
    cycles : int
        Number of hop cycles (apex to apex).
    heights : tuple of float
        Lowest and highest desired-height level (m).
    height_step : float
        Spacing of the levels (m).
    jitter : float
        Half width of the uniform per-cycle jitter of the apex target (m).
    seed : int
        Seed of the jitter and the measurement noise.
    noise : MeasurementNoise
        Measurement noise (off by default, as for the reference dataset).
    max_cycle_time : float
        A cycle that has not reached its apex after this long (s) aborts the run.
    """

    cycles: int = 50
    heights: tuple[float, float] = (1.0, 1.6)
    height_step: float = 0.1
    jitter: float = 0.02
    seed: int = 0
    noise: MeasurementNoise = field(default_factory=MeasurementNoise)
    max_cycle_time: float = 5.0


def _record(
    meas: VerticalMeasurement,
    truth: GroundTruth,
    out: ControlOutput,
    cycle: int,
    level: float,
    target: float,
) -> tuple[float, ...]:
    """One row of :data:`~problems.pogox.data.dataset.FIELDS`, in order."""
    return (
        meas.time,
        cycle,
        level,
        target,
        int(out.phase),
        out.thrust,
        out.z_ref,
        out.zdot_ref,
        truth.z,
        truth.zdot,
        truth.leg_force,
        truth.contact_force,
        truth.terrain_deflection,
        int(meas.contact),
        meas.z,
        meas.zdot,
        meas.accel_z,
        meas.leg_compression,
    )


def collection_meta(
    terrain: Terrain,
    config: CollectionConfig,
    robot: RobotParams,
    sim: SimulationParams,
    gains: PDGains,
) -> dict[str, Any]:
    """JSON-ready description of a collection run (parameters and versions)."""
    return {
        "terrain": terrain_parameters(terrain),
        "dt": sim.dt,
        "z_nominal": robot.z_nominal,
        "collection": dataclasses.asdict(config),
        "robot": dataclasses.asdict(robot),
        "simulation": dataclasses.asdict(sim),
        "controller": dataclasses.asdict(gains),
        "versions": {
            "hybrid_deepc": __version__,
            "mujoco": mujoco.__version__,
            "numpy": np.__version__,
            "python": platform.python_version(),
        },
    }


def _hop_cycle(
    plant: MujocoPlant,
    controller: PDHeightController,
    meas: VerticalMeasurement,
    output: ControlOutput,
    cycle: tuple[int, float, float],
    max_cycle_time: float,
) -> tuple[list[tuple[float, ...]], VerticalMeasurement, ControlOutput]:
    """Record one cycle, apex to apex, from ``meas`` and the ``output`` computed for it.

    ``cycle`` is ``(index, level, target)``. Returns the rows and the last
    measurement and output (those of the apex, the start of the next cycle).

    Raises
    ------
    PogoXError
        If the apex does not come within ``max_cycle_time`` (s).
    """
    index, level, target = cycle
    max_steps = round(max_cycle_time / plant.dt)
    rows = []
    while True:
        rows.append(_record(meas, plant.ground_truth(), output, index, level, target))
        if len(rows) > max_steps:
            raise PogoXError(
                f"cycle {index} (target {target:.3f} m) did not reach its apex "
                f"within {max_cycle_time} s"
            )
        plant.step(output.thrust)
        meas = VerticalMeasurement.of(plant.observe())
        output = controller.update(meas)
        if output.apex:
            return rows, meas, output


def collect(
    terrain: Terrain,
    config: CollectionConfig | None = None,
    out: str | Path | None = None,
    robot: RobotParams | None = None,
    sim: SimulationParams | None = None,
    gains: PDGains | None = None,
    progress: bool = True,
    resume: bool = True,
) -> PogoXDataset:
    """Hop through the height schedule and record every control period.

    With ``resume``, a dataset already in ``out`` made with the same settings
    is continued from its last committed cycle (returned as it is when
    complete): the run is a pure function of its settings, so the committed
    cycles are re-simulated, checked bit for bit against the stored ones and
    not written again, and recording goes on from the next cycle. A dataset
    that cannot be read (:class:`~hybrid_deepc.errors.CacheError`, one
    warning) or was made with other settings is replaced by a new collection;
    one that does not replay exactly raises.

    Parameters
    ----------
    terrain : Terrain
    config : CollectionConfig, optional
    out : str or pathlib.Path, optional
        Dataset folder; each finished cycle is written at once (see
        :class:`~problems.pogox.data.dataset.DatasetWriter`). Without it the data
        stays in memory.
    robot, sim, gains : optional
        Robot, simulation and controller parameters (defaults if omitted).
    progress : bool
        Show a progress bar over the cycles.
    resume : bool
        Continue the dataset in ``out`` (see above) instead of replacing it.

    Returns
    -------
    PogoXDataset

    Raises
    ------
    PogoXError
        On a bad schedule, when a cycle does not reach its apex in time, or
        when a resumed cycle does not replay exactly.
    SimulationDiverged
        If the simulation becomes unstable.
    """
    config = config or CollectionConfig()
    robot, sim, gains = robot or RobotParams(), sim or SimulationParams(), gains or PDGains()
    rng = np.random.default_rng(config.seed)
    levels, targets = height_schedule(
        config.cycles, *config.heights, config.height_step, config.jitter, rng
    )
    meta = collection_meta(terrain, config, robot, sim, gains)
    committed = _resumable(Path(out), meta) if out is not None and resume else None
    if committed is not None and committed.meta["complete"]:
        return committed
    done = committed.meta["cycles_completed"] if committed is not None else 0
    writer = DatasetWriter(out, meta, committed) if out is not None else None
    controller = PDHeightController(
        gains, robot.mass, sim.gravity, (robot.thrust_min, robot.thrust_max(sim.gravity))
    )
    parts: list[dict[str, np.ndarray]] = []
    summaries: list[dict[str, Any]] = []
    bar = tqdm(
        total=config.cycles,
        initial=done,
        desc=f"pogox {terrain.name}",
        unit="cycle",
        disable=not progress,
    )
    with make_plant(robot, terrain, sim, config.noise) as plant, writer or nullcontext(), bar:
        first = plant.reset({"z": float(targets[0])}, seed=int(rng.integers(2**63)))
        meas = VerticalMeasurement.of(first)
        controller.reset(meas, float(targets[0]))
        output = controller.update(meas)
        for cycle in range(config.cycles):
            rows, meas, output = _hop_cycle(
                plant,
                controller,
                meas,
                output,
                (cycle, levels[cycle], targets[cycle]),
                config.max_cycle_time,
            )
            table = dict(zip(FIELDS, np.array(rows).T, strict=True))
            summary = {
                "cycle": cycle,
                "level": float(levels[cycle]),
                "target": float(targets[cycle]),
                "apex": plant.ground_truth().z,
                "samples": len(rows),
            }
            if cycle + 1 < config.cycles:
                controller.set_target(float(targets[cycle + 1]))
            parts.append(table)
            summaries.append(summary)
            if cycle < done:
                if not _replays(committed, cycle, table, summary):
                    raise PogoXError(
                        f"cycle {cycle} of the dataset in {out} does not replay exactly "
                        "(other library versions?): collect it again with --restart"
                    )
                continue
            if writer is not None:
                writer.append(table, summary)
            bar.update()
            bar.set_postfix(apex=f"{summary['apex']:.3f}", target=f"{summary['target']:.3f}")
    samples = {name: np.concatenate([part[name] for part in parts]) for name in FIELDS}
    meta |= {"fields": FIELDS, "cycles": summaries, "cycles_completed": len(parts)}
    return PogoXDataset(samples, meta | {"complete": True})


def _resumable(out: Path, meta: dict[str, Any]) -> PogoXDataset | None:
    """The dataset in ``out`` if it was made with the settings in ``meta`` (versions aside)."""
    try:
        stored = load_dataset(out, allow_empty=True)
    except CacheError as error:
        warn_recompute(error, "collecting anew")
        return None
    except PogoXError:
        return None
    settings = json.loads(json.dumps({k: v for k, v in meta.items() if k != "versions"}))
    if {k: stored.meta.get(k) for k in settings} != settings:
        message = f"the dataset in {out} was made with other settings: collecting anew"
        print(message, file=sys.stderr)
        return None
    return stored


def _replays(
    committed: PogoXDataset | None, cycle: int, table: dict[str, np.ndarray], summary: dict
) -> bool:
    """Whether the re-simulated ``cycle`` equals the committed one, bit for bit."""
    if committed is None:
        return False
    stored = committed.samples
    rows = stored["cycle"] == cycle
    return summary == committed.meta["cycles"][cycle] and all(
        np.array_equal(stored[name][rows], np.asarray(table[name]).astype(stored[name].dtype))
        for name in FIELDS
    )


def default_folder(terrain: str) -> Path:
    """Default dataset folder of a terrain: ``runs/pogox/<terrain>``."""
    return Path("runs") / "pogox" / terrain


def ensure_dataset(
    terrain: Terrain,
    folder: Path | None = None,
    progress: bool = True,
    config: CollectionConfig | None = None,
) -> PogoXDataset:
    """The dataset in ``folder`` (default :func:`default_folder`), collected first if missing.

    A damaged dataset (:class:`~hybrid_deepc.errors.CacheError`) gives one
    warning naming the file and is collected anew (with ``config``, default
    :class:`CollectionConfig`).

    Raises
    ------
    PogoXError
        If the folder holds a dataset of another terrain.
    """
    folder = default_folder(terrain.name) if folder is None else folder
    config = config or CollectionConfig()
    try:
        dataset = load_dataset(folder)
    except CacheError as error:
        warn_recompute(error, f"collecting the dataset anew ({config.cycles} cycles)")
        dataset = collect(terrain, config, folder, progress=progress, resume=False)
    except PogoXError:
        print(f"no dataset in {folder}: collecting one ({config.cycles} cycles)", file=sys.stderr)
        dataset = collect(terrain, config, folder, progress=progress)
    if dataset.terrain != terrain.name:
        raise PogoXError(
            f"the dataset in {folder} was collected on '{dataset.terrain}', not '{terrain.name}'"
        )
    return dataset
