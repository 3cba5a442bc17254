"""Shared work: what several cells need (a dataset, a plan), produced once per fingerprint.

A command lists a cell's shared work as :class:`SharedWork` items in stages
(stage 0 before stage 1: a plan is made from a dataset). The engine gathers
them over all cells, keeps one per fingerprint, and runs each stage's items
(in parallel on Ray) before the cells. The products live in content-addressed
cache folders that the cells then read: on a cluster that is a shared
filesystem, the same path on every node.

Safe under concurrent writers: :func:`produce` holds an exclusive lock
(``flock``) on a lock file next to the target while it runs, so two sweeps,
or two nodes on a shared filesystem, never produce the same target at once;
the second finds the cache made (the producer functions reuse a valid cache)
and the products themselves are committed atomically
(:mod:`hybrid_deepc.io`).
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from hybrid_deepc.errors import SweepError


@dataclass(frozen=True)
class SharedWork:
    """One product several cells may need.

    Attributes
    ----------
    key : str
        Fingerprint of the product: everything it is made from (equal keys,
        equal products).
    target : pathlib.Path
        The cache folder it is written to (its lock file is ``.<name>.lock`` beside it).
    stage : int
        Products of stage ``s`` are made after every product of the stages below.
    description : str
        For messages and the progress bar (``dataset mattress``).
    produce : callable
        Makes the product, reusing a valid cache in ``target``.
    """

    key: str
    target: Path
    stage: int
    description: str
    produce: Callable[[], object]


def lock_path(target: Path) -> Path:
    """The lock file of ``target``: ``.<name>.lock`` in its parent folder."""
    return target.parent / f".{target.name}.lock"


@contextmanager
def exclusive(target: Path) -> Iterator[None]:
    """Hold the exclusive lock of ``target`` (blocking until other holders release it)."""
    path = lock_path(target)
    path.parent.mkdir(parents=True, exist_ok=True)
    descriptor = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(descriptor, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(descriptor, fcntl.LOCK_UN)
    finally:
        os.close(descriptor)


def produce(work: SharedWork) -> None:
    """Run ``work.produce`` under the lock of its target."""
    with exclusive(work.target):
        work.produce()


def unique(works: list[SharedWork]) -> list[list[SharedWork]]:
    """One item per fingerprint, grouped by stage (lowest first).

    Raises
    ------
    SweepError
        If two different fingerprints share a target folder (two cells want
        different contents in one cache folder), or one fingerprint has two
        targets or stages.
    """
    by_key: dict[str, SharedWork] = {}
    by_target: dict[Path, SharedWork] = {}
    for work in works:
        first = by_key.setdefault(work.key, work)
        if (first.target, first.stage) != (work.target, work.stage):
            raise SweepError(
                f"shared work {work.key} is both {first.target} (stage {first.stage}) "
                f"and {work.target} (stage {work.stage})"
            )
        other = by_target.setdefault(work.target, work)
        if other.key != work.key:
            raise SweepError(
                f"cells need different contents in one cache folder {work.target}: "
                f"{other.description} and {work.description}; give them their own folders"
            )
    stages = sorted({work.stage for work in by_key.values()})
    return [[work for work in by_key.values() if work.stage == stage] for stage in stages]
