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


def run(args: argparse.Namespace) -> int:
    """Handler of ``hybrid-deepc pogox collect``."""
    terrain = terrain_from_args(args)
    config = CollectionConfig(
        cycles=args.cycles,
        heights=parse_heights(args.heights),
        height_step=args.height_step,
        jitter=args.jitter,
        seed=args.seed,
        noise=MeasurementNoise(args.noise_position, args.noise_velocity, args.noise_acceleration),
    )
    out = Path(args.out) if args.out else default_folder(terrain, config)
    start = time.perf_counter()
    try:
        dataset = collect(
            terrain, config, out, progress=not args.no_progress, resume=not args.restart
        )
    except KeyboardInterrupt:
        print(f"interrupted: the finished cycles are kept in {out}", file=sys.stderr)
        return 130
    elapsed = time.perf_counter() - start
    cycles = dataset.meta["cycles"]
    errors = np.array([c["apex"] - c["target"] for c in cycles])
    print(
        f"{len(cycles)} cycles, {len(dataset)} samples at {1 / dataset.dt:.0f} Hz on "
        f"'{terrain.name}' in {elapsed:.1f} s; apex error mean {errors.mean():+.3f} m, "
        f"max |error| {np.abs(errors).max():.3f} m"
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
