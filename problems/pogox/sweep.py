"""``pogox run``, ``pogox plan`` and ``pogox collect`` as the cells of a sweep.

``hybrid-deepc sweep --grid seed=0,1 -- pogox run`` runs these cells.

:func:`run_cell` runs one closed loop through :func:`~problems.pogox.commands.run.execute`
and returns the JSON object ``pogox run --json`` prints (no plots).
:func:`run_shared` names what the cell reads from the caches: the terrain's
dataset (without ``--data``; collected when missing, stage 0) and the DAMP
and spring-damper plans for its apex (with ``--reference damp``; planned when
missing or stale, stage 1). Their cache folders are content-addressed by the
data's settings (the terrain with its parameters and the collection
settings: :func:`~problems.pogox.data.collect.default_folder`), and their
fingerprints are what the caches check: the dataset folder; the plan folder,
the dataset folder and the apex (the plan cache itself also checks the data's
SHA-256 and the ground models). A ``pogox plan`` cell
(:func:`plan_cell`: the report ``pogox plan --json`` prints) needs the
dataset alone. A ``pogox collect`` cell (:func:`collect_cell`) collects into
its own folder and needs nothing made before it; a cell rerun into a folder
holding its finished collection reuses it, as the command does (``--restart``
collects anew).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from functools import partial
from pathlib import Path

from hybrid_deepc.sweep.shared import SharedWork
from problems.pogox.commands import collect as collect_command
from problems.pogox.commands import plan as plan_command
from problems.pogox.commands import run as run_command
from problems.pogox.commands.options import dataset_from_args, terrain_from_args
from problems.pogox.control.reference import default_plan_folder, planned_hops
from problems.pogox.data.collect import collection_key, default_folder, ensure_dataset
from problems.pogox.data.dataset import load_dataset


def parse_run(options: Sequence[str]) -> argparse.Namespace:
    """``pogox run``'s options parsed as the command parses them (``--json`` on: no progress)."""
    parser = argparse.ArgumentParser(prog="hybrid-deepc pogox run")
    run_command.register_run(parser.add_subparsers())
    return parser.parse_args(["run", *options, "--json"])


def run_cell(options: Sequence[str]) -> dict[str, object]:
    """One ``pogox run`` cell: the JSON object of the run (``pogox run --json``)."""
    result, _, _ = run_command.execute(parse_run(options))
    return run_command.summary(result)


def parse_plan(options: Sequence[str]) -> argparse.Namespace:
    """``pogox plan``'s options parsed as the command parses them (no progress bars)."""
    parser = argparse.ArgumentParser(prog="hybrid-deepc pogox plan")
    plan_command.register(parser.add_subparsers())
    return parser.parse_args(["plan", *options, "--json", "--no-progress"])


def plan_cell(options: Sequence[str]) -> dict[str, object]:
    """One ``pogox plan`` cell: the report ``pogox plan --json`` prints."""
    _, report, _ = plan_command.plan_from_args(parse_plan(options))
    return report


def collect_cell(options: Sequence[str]) -> dict[str, object]:
    """One ``pogox collect`` cell: cycles, samples and apex errors of the collection."""
    parser = argparse.ArgumentParser(prog="hybrid-deepc pogox collect")
    collect_command.register(parser.add_subparsers())
    dataset, _ = collect_command.collect_from_args(
        parser.parse_args(["collect", *options, "--no-progress"])
    )
    return collect_command.summary(dataset)


#: The parsers of the commands whose cells read the caches, by command.
PARSERS = {"run": parse_run, "plan": parse_plan}


def produce_dataset(command: str, options: tuple[str, ...]) -> None:
    """The dataset a ``pogox COMMAND`` with these options reads, collected if missing."""
    ensure_dataset(terrain_from_args(PARSERS[command](options)), progress=False)


def produce_plans(options: tuple[str, ...]) -> None:
    """The plans a ``pogox run`` with these options tracks, planned if missing or stale."""
    args = parse_run(options)
    dataset, folder = dataset_from_args(args, progress=False)
    planned_hops(dataset, folder, args.apex, Path(args.plan) if args.plan else None, False)


def dataset_work(command: str, options: Sequence[str]) -> list[SharedWork]:
    """The dataset a ``pogox COMMAND`` cell reads from its cache folder (none with ``--data``).

    The folder is content-addressed (:func:`~problems.pogox.data.collect.default_folder`:
    the terrain and the settings key of the data), so the folder is the fingerprint.
    """
    args = PARSERS[command](options)
    if args.data is not None:
        return []
    terrain = terrain_from_args(args)
    folder = default_folder(terrain)
    return [
        SharedWork(
            f"pogox-dataset:{folder}",
            folder.resolve(),
            0,
            f"dataset {terrain.name} ({folder})",
            partial(produce_dataset, command, tuple(options)),
        )
    ]


def run_shared(options: Sequence[str]) -> list[SharedWork]:
    """The dataset (stage 0) and the plans (stage 1) a ``pogox run`` cell needs made first.

    The plans' default folder names the settings key of their data: that of
    the cache folder, or of the ``--data`` dataset (read here).
    """
    args = parse_run(options)
    works = dataset_work("run", options)
    if args.reference == "damp":
        terrain = terrain_from_args(args)
        data_folder = Path(args.data) if args.data else default_folder(terrain)
        if args.plan:
            plan_folder = Path(args.plan)
        elif args.data:
            data = load_dataset(data_folder)
            plan_folder = default_plan_folder(data.terrain, data.settings_key, args.apex)
        else:
            plan_folder = default_plan_folder(terrain.name, collection_key(terrain), args.apex)
        fingerprint = {"plan": str(plan_folder), "data": str(data_folder), "apex": args.apex}
        works.append(
            SharedWork(
                "pogox-plan:" + json.dumps(fingerprint),
                plan_folder.resolve(),
                1,
                f"plans {terrain.name} apex {args.apex} ({plan_folder})",
                partial(produce_plans, tuple(options)),
            )
        )
    return works


def plan_shared(options: Sequence[str]) -> list[SharedWork]:
    """The dataset a ``pogox plan`` cell plans from (stage 0)."""
    return dataset_work("plan", options)
