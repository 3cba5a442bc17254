"""Data collection: PogoX hopping under the PD height controller (thesis section 3.5).

``hybrid-deepc pogox collect`` runs the PD height controller through the
hand-crafted apex-height schedule (levels 1.0 to 1.6 m by default) on a
terrain and records every control period (200 Hz) into a dataset folder,
cycle by cycle. The run is a pure function of its configuration and seed.
"""

from __future__ import annotations

import dataclasses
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
from hybrid_deepc.io import MANIFEST_NAME, warn_recompute
from hybrid_deepc.plants.base import GroundTruth
from hybrid_deepc.plants.mujoco import MeasurementNoise, MujocoPlant
from problems.pogox.control.pd import ControlOutput, PDGains, PDHeightController, height_schedule
from problems.pogox.data.dataset import (
    FIELDS,
    DatasetWriter,
    PogoXDataset,
    data_settings,
    load_dataset,
    settings_key,
)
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
    """The dataset in ``out`` if it was made with the settings in ``meta`` (its ``SETTINGS``)."""
    try:
        stored = load_dataset(out, allow_empty=True)
    except CacheError as error:
        warn_recompute(error, "collecting anew")
        return None
    except PogoXError:
        return None
    if data_settings(stored.meta) != data_settings(meta):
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


#: Where the datasets are cached: one folder per terrain and settings (:func:`default_folder`).
CACHE_ROOT = Path("runs") / "pogox"


def collection_key(terrain: Terrain, config: CollectionConfig | None = None) -> str:
    """The settings key of a collection with the default robot, simulation and controller.

    The :func:`~problems.pogox.data.dataset.settings_key` of every setting
    that changes the data: the terrain's parameters, ``config`` (default
    :class:`CollectionConfig`: schedule, seed, noise) and the default
    :class:`RobotParams`, :class:`SimulationParams` and :class:`PDGains`.
    """
    config = config or CollectionConfig()
    return settings_key(
        collection_meta(terrain, config, RobotParams(), SimulationParams(), PDGains())
    )


def default_folder(terrain: Terrain, config: CollectionConfig | None = None) -> Path:
    """The cache folder of a dataset: ``runs/pogox/<terrain>/<key>`` (:func:`collection_key`).

    Different settings never share a folder, and equal ones reuse it.
    """
    return CACHE_ROOT / terrain.name / collection_key(terrain, config)


def ensure_dataset(
    terrain: Terrain,
    folder: Path | None = None,
    progress: bool = True,
    config: CollectionConfig | None = None,
) -> PogoXDataset:
    """The dataset of these settings in ``folder`` (default :func:`default_folder`), made if needed.

    A complete dataset made with these settings is read as it is; a missing
    one is collected (one message), an interrupted one resumed, a damaged one
    (:class:`~hybrid_deepc.errors.CacheError`) warned about once, naming the
    file, and collected anew (with ``config``, default :class:`CollectionConfig`).

    Raises
    ------
    PogoXError
        If ``folder`` holds a dataset made with other settings (another terrain
        or other parameters): a folder given by name is never overwritten here.
    """
    config = config or CollectionConfig()
    folder = default_folder(terrain, config) if folder is None else folder
    try:
        stored = load_dataset(folder, allow_empty=True)
    except CacheError as error:
        warn_recompute(error, f"collecting the dataset anew ({config.cycles} cycles)")
        return collect(terrain, config, folder, progress=progress, resume=False)
    except PogoXError:
        print(f"no dataset in {folder}: collecting one ({config.cycles} cycles)", file=sys.stderr)
        _mention_unkeyed(terrain)
        return collect(terrain, config, folder, progress=progress)
    wanted = data_settings(
        collection_meta(terrain, config, RobotParams(), SimulationParams(), PDGains())
    )
    made = data_settings(stored.meta)
    if made != wanted:
        differ = sorted(key for key in wanted if made.get(key) != wanted[key])
        raise PogoXError(
            f"the dataset in {folder} was made with other settings ({', '.join(differ)}; "
            f"terrain '{stored.terrain}' {made['terrain']}, wanted '{terrain.name}' "
            f"{wanted['terrain']}): give another folder or collect it again with "
            f"hybrid-deepc pogox collect --out {folder} --restart"
        )
    if stored.meta.get("complete"):
        return stored
    return collect(terrain, config, folder, progress=progress)


def _mention_unkeyed(terrain: Terrain) -> None:
    """Say that a dataset in the folder layout without the settings key is no longer read."""
    old = CACHE_ROOT / terrain.name
    if (old / MANIFEST_NAME).is_file():
        print(
            f"(the dataset in {old}/ has no settings key in its folder name and is not read; "
            f"datasets are cached in {old}/<key>/ now, one folder per settings)",
            file=sys.stderr,
        )
