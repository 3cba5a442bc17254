"""A command for the engine's tests: cells that square a number, shared work that writes a file.

``--x N`` is the number, ``--fail`` makes the cell raise, ``--table NAME`` names
the shared product (``<root>/<NAME>``, stage 0) and its index (``<NAME>.index``,
stage 1, made from the product); every production and cell run appends a
line to ``<root>/log`` so a test can count them.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Sequence
from functools import partial
from pathlib import Path

from hybrid_deepc.sweep.cells import CellCommand
from hybrid_deepc.sweep.shared import SharedWork

SQUARE = CellCommand("tests.sweep.cells", "square", "square_shared", out_option=None)
COMMANDS = {"square": SQUARE}


def parse(options: Sequence[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    parser.add_argument("--x", type=int, required=True)
    parser.add_argument("--fail", action="store_true")
    parser.add_argument("--table")
    parser.add_argument("--root", type=Path, required=True)
    parser.add_argument("--broken-table", action="store_true")
    return parser.parse_args(options)


def log(root: Path, line: str) -> None:
    with (root / "log").open("a") as handle:
        handle.write(line + "\n")


def square(options: Sequence[str]) -> dict[str, object]:
    args = parse(options)
    log(args.root, f"cell {args.x}")
    if args.fail:
        raise ValueError(f"x={args.x} asked to fail")
    metrics: dict[str, object] = {"square": args.x**2, "nested": {"half": args.x / 2}}
    if args.table:
        metrics["index"] = (args.root / f"{args.table}.index").read_text()
    return metrics


def make_table(root: Path, name: str, broken: bool) -> None:
    if (root / name).exists():
        return
    log(root, f"table {name}")
    if broken:
        raise OSError(f"cannot write table {name}")
    (root / name).write_text(f"table {name}")


def make_index(root: Path, name: str) -> None:
    log(root, f"index {name}")
    (root / f"{name}.index").write_text((root / name).read_text() + " indexed")


def square_shared(options: Sequence[str]) -> list[SharedWork]:
    args = parse(options)
    if not args.table:
        return []
    root = args.root
    return [
        SharedWork(
            f"table:{args.table}",
            root / args.table,
            0,
            f"table {args.table}",
            partial(make_table, root, args.table, args.broken_table),
        ),
        SharedWork(
            f"index:{args.table}",
            root / f"{args.table}.index",
            1,
            f"index {args.table}",
            partial(make_index, root, args.table),
        ),
    ]


def crash(options: Sequence[str]) -> dict[str, object]:
    """A cell that takes its process down with it when ``--x`` is odd."""
    args = parse(options)
    if args.x % 2:
        os._exit(3)
    return {"square": args.x**2}


CRASH = CellCommand("tests.sweep.cells", "crash", out_option=None)


def interval(root: Path, name: str, partner: str | None, timeout_s: float) -> tuple[float, float]:
    """A job that records when it ran: ``(start, end)`` in ``time.time()`` seconds.

    With ``partner``, it waits (up to ``timeout_s``) until the partner job has
    started too, so the two are known to have run at the same time.
    """
    start = time.time()
    (root / f"{name}.started").touch()
    if partner is not None:
        deadline = time.monotonic() + timeout_s
        while not (root / f"{partner}.started").exists():
            if time.monotonic() > deadline:
                raise TimeoutError(f"{name}: {partner} did not start within {timeout_s} s")
            time.sleep(0.01)
    return start, time.time()
