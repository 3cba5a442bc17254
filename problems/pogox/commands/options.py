"""Command-line options shared by the ``hybrid-deepc pogox`` subcommands, and their parsing.

Every parse error is a :class:`~problems.pogox.types.PogoXError` naming the
option and the text given.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from problems.pogox.data.collect import default_folder, ensure_dataset
from problems.pogox.data.dataset import PogoXDataset, load_dataset
from problems.pogox.robot.terrain_change import TerrainChange
from problems.pogox.robot.terrains import (
    DEFAULT_TERRAIN,
    TERRAINS,
    Terrain,
    make_terrain,
    terrain_parameters,
)
from problems.pogox.types import PogoXError


def add_terrain_arguments(
    parser: argparse.ArgumentParser, default: str | None = DEFAULT_TERRAIN
) -> None:
    """Add ``--terrain NAME`` and repeatable ``--terrain-param KEY=VALUE`` to a parser."""
    parser.add_argument(
        "--terrain",
        default=default,
        choices=sorted(TERRAINS),
        help=f"terrain to hop on (default {default or DEFAULT_TERRAIN})",
    )
    parser.add_argument(
        "--terrain-param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a terrain parameter (repeatable), e.g. stiffness=800",
    )


def terrain_from_args(args: argparse.Namespace, default: str = DEFAULT_TERRAIN) -> Terrain:
    """The terrain selected by :func:`add_terrain_arguments` options (``default`` if none named)."""
    return make_terrain(
        args.terrain or default, parse_overrides(args.terrain_param, "--terrain-param")
    )


def parse_overrides(items: list[str], option: str) -> dict[str, str]:
    """``KEY=VALUE`` terrain parameters of ``option`` as text by name."""
    overrides = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise PogoXError(f"{option} expects KEY=VALUE, got {item!r}")
        overrides[key.strip()] = value.strip()
    return overrides


def add_terrain_change_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--terrain-change-at CYCLE``, ``--terrain-to NAME`` and ``--terrain-to-param``."""
    parser.add_argument(
        "--terrain-change-at",
        type=int,
        metavar="CYCLE",
        help="switch the plant's terrain at the apex that starts this cycle (MuJoCo plant)",
    )
    parser.add_argument(
        "--terrain-to",
        choices=sorted(TERRAINS),
        help="the terrain after --terrain-change-at",
    )
    parser.add_argument(
        "--terrain-to-param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a parameter of the --terrain-to terrain (repeatable)",
    )


def terrain_change_from_args(args: argparse.Namespace) -> TerrainChange | None:
    """The terrain change the :func:`add_terrain_change_arguments` options ask for, if any.

    Raises
    ------
    PogoXError
        If only one of ``--terrain-change-at`` and ``--terrain-to`` is given.
    """
    if (args.terrain_change_at is None) != (args.terrain_to is None):
        raise PogoXError("--terrain-change-at CYCLE and --terrain-to NAME go together")
    if args.terrain_to is None:
        if args.terrain_to_param:
            raise PogoXError("--terrain-to-param needs --terrain-to")
        return None
    terrain = make_terrain(
        args.terrain_to, parse_overrides(args.terrain_to_param, "--terrain-to-param")
    )
    return TerrainChange(args.terrain_change_at, terrain)


def dataset_from_args(args: argparse.Namespace, progress: bool = True) -> tuple[PogoXDataset, Path]:
    """The dataset a command's ``--data`` / ``--terrain`` options name, and its folder.

    Without ``--data`` the cache folder of the terrain with its
    ``--terrain-param`` values and the default collection settings is used,
    collected first if missing (:func:`ensure_dataset`, :func:`default_folder`).
    With ``--data`` the folder must hold a dataset; a ``--terrain`` given as
    well must match it, and so must the ``--terrain-param`` values.

    Raises
    ------
    PogoXError
        On a terrain mismatch; :func:`~problems.pogox.data.dataset.load_dataset`'s
        error when ``--data`` holds no dataset.
    """
    if args.data is None:
        terrain = terrain_from_args(args)
        folder = default_folder(terrain)
        return ensure_dataset(terrain, folder, progress), folder
    folder = Path(args.data)
    dataset = load_dataset(folder)
    if args.terrain is not None and args.terrain != dataset.terrain:
        raise PogoXError(
            f"--terrain {args.terrain} does not match the dataset in {folder} "
            f"(collected on '{dataset.terrain}')"
        )
    if args.terrain_param:
        wanted = json.loads(
            json.dumps(terrain_parameters(terrain_from_args(args, dataset.terrain)))
        )
        if wanted != dataset.meta["terrain"]:
            raise PogoXError(
                f"--terrain-param {' '.join(args.terrain_param)} does not match the dataset in "
                f"{folder} (collected on {dataset.meta['terrain']})"
            )
    return dataset, folder


def parse_heights(text: str) -> tuple[float, float]:
    """Parse ``LOW:HIGH`` (or a single height) in metres."""
    low, _, high = text.partition(":")
    try:
        values = (float(low), float(high or low))
    except ValueError as error:
        raise PogoXError(f"--heights expects LOW:HIGH in metres, got {text!r}") from error
    return values


def parse_settings(items: list[str]) -> dict[str, object]:
    """``KEY=VALUE`` solver settings; values parsed as JSON when possible (numbers, booleans)."""
    settings: dict[str, object] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise PogoXError(f"--solver-setting expects KEY=VALUE, got {item!r}")
        try:
            settings[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            settings[key.strip()] = value.strip()
    return settings
