"""``hybrid-deepc pogox collect``: hop PogoX under the PD height controller and record a dataset.

An interrupted collection (Ctrl-C, SIGKILL) keeps every finished cycle; the
same command run again resumes from there (``--restart`` starts over).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from hybrid_deepc.plants.mujoco import MeasurementNoise
from problems.pogox.commands.options import (
    add_terrain_arguments,
    parse_heights,
    terrain_from_args,
)
from problems.pogox.data.collect import CollectionConfig, collect, default_folder
from problems.pogox.data.dataset import PogoXDataset


def collection_config(args: argparse.Namespace) -> CollectionConfig:
    """What ``pogox collect`` collects with these options."""
    return CollectionConfig(
        cycles=args.cycles,
        heights=parse_heights(args.heights),
        height_step=args.height_step,
        jitter=args.jitter,
        seed=args.seed,
        noise=MeasurementNoise(args.noise_position, args.noise_velocity, args.noise_acceleration),
    )


def collection_folder(args: argparse.Namespace) -> Path:
    """The folder ``pogox collect`` writes: ``--out``, else the default folder of its settings."""
    if args.out:
        return Path(args.out)
    return default_folder(terrain_from_args(args), collection_config(args))


def collect_from_args(args: argparse.Namespace) -> tuple[PogoXDataset, Path]:
    """The collection ``pogox collect`` makes with these options, and its folder.

    Ctrl-C (:class:`KeyboardInterrupt`) keeps the finished cycles in the folder.
    """
    out = collection_folder(args)
    dataset = collect(
        terrain_from_args(args),
        collection_config(args),
        out,
        progress=not args.no_progress,
        resume=not args.restart,
    )
    return dataset, out


def summary(dataset: PogoXDataset) -> dict[str, object]:
    """What a collection gives: cycles, samples, rate (Hz) and the apex errors (m)."""
    cycles = dataset.meta["cycles"]
    errors = np.array([c["apex"] - c["target"] for c in cycles])
    return {
        "terrain": dataset.terrain,
        "cycles": len(cycles),
        "samples": len(dataset),
        "rate_hz": 1 / dataset.dt,
        "apex_error_mean_m": float(errors.mean()),
        "apex_error_max_m": float(np.abs(errors).max()),
    }


def run(args: argparse.Namespace) -> int:
    """Handler of ``hybrid-deepc pogox collect``."""
    start = time.perf_counter()
    try:
        dataset, out = collect_from_args(args)
    except KeyboardInterrupt:
        kept = collection_folder(args)
        print(f"interrupted: the finished cycles are kept in {kept}", file=sys.stderr)
        return 130
    elapsed = time.perf_counter() - start
    report = summary(dataset)
    print(
        f"{report['cycles']} cycles, {report['samples']} samples at {report['rate_hz']:.0f} Hz "
        f"on '{report['terrain']}' in {elapsed:.1f} s; apex error mean "
        f"{report['apex_error_mean_m']:+.3f} m, max |error| {report['apex_error_max_m']:.3f} m"
    )
    print(f"dataset: {out}/ (samples.npz, samples.csv, meta.json, manifest.json)")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``pogox collect`` subcommand."""
    parser = subparsers.add_parser(
        "collect", help="hop PogoX under the PD height controller and record a dataset"
    )
    add_terrain_arguments(parser)
    parser.add_argument("--cycles", type=int, default=50, help="hop cycles (apex to apex)")
    parser.add_argument("--heights", default="1.0:1.6", help="desired-height levels LOW:HIGH (m)")
    parser.add_argument("--height-step", type=float, default=0.1, help="level spacing (m)")
    parser.add_argument("--jitter", type=float, default=0.02, help="per-cycle target jitter (m)")
    parser.add_argument("--seed", type=int, default=0, help="seed of jitter and noise")
    parser.add_argument("--noise-position", type=float, default=0.0, help="z noise std (m)")
    parser.add_argument("--noise-velocity", type=float, default=0.0, help="zdot noise std (m/s)")
    parser.add_argument(
        "--noise-acceleration", type=float, default=0.0, help="accelerometer noise std (m/s^2)"
    )
    parser.add_argument(
        "--out",
        help="dataset folder (default runs/pogox/<terrain>/<key>, <key> the fingerprint of "
        "every setting that changes the data)",
    )
    parser.add_argument(
        "--restart",
        action="store_true",
        help="replace the dataset in --out instead of resuming it from its last finished cycle",
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(handler=run)
