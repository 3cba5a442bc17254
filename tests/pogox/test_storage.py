"""PogoX datasets and plans that lose nothing: killed collections, damaged caches.

Every case ends in a consistent dataset (its manifest, files and counts agree)
or in one warning naming the file and a recompute, never in a traceback.
"""

from __future__ import annotations

import json
import shutil
import signal
import sys
from pathlib import Path

import numpy as np
import pytest

from hybrid_deepc.cli import main
from hybrid_deepc.errors import CacheError
from hybrid_deepc.io import MANIFEST_NAME, CacheWarning
from problems.pogox.control import reference as plan_reference
from problems.pogox.control.reference import damp_reference
from problems.pogox.data.collect import CollectionConfig, collect, ensure_dataset
from problems.pogox.data.dataset import (
    CSV_NAME,
    FIELDS,
    META_NAME,
    NPZ_NAME,
    DatasetWriter,
    load_dataset,
    read_csv,
)
from problems.pogox.planning import hop_plan
from problems.pogox.robot.terrains import make_terrain
from tests.interrupt import interrupt_after

CYCLES = 9
KILL_CONFIG = CollectionConfig(cycles=CYCLES)
SMALL = CollectionConfig(cycles=7)


def committed_cycles(folder: Path) -> int:
    """Cycles of the last commit in ``folder`` (0 before the first)."""
    try:
        return int(json.loads((folder / MANIFEST_NAME).read_text())["cycles"])
    except (OSError, ValueError, KeyError):
        return 0


def assert_consistent(folder: Path) -> int:
    """The dataset in ``folder`` agrees with itself; returns its finished cycles."""
    dataset = load_dataset(folder, allow_empty=True)
    manifest = json.loads((folder / MANIFEST_NAME).read_text())
    assert len(dataset) == manifest["samples"] == read_csv(folder / CSV_NAME)["time"].size
    cycles = dataset.meta["cycles"]
    assert len(cycles) == dataset.meta["cycles_completed"] == manifest["cycles"]
    counts = np.bincount(dataset.samples["cycle"], minlength=len(cycles))
    assert counts.tolist() == [c["samples"] for c in cycles]
    return len(cycles)


@pytest.fixture(scope="module")
def uninterrupted() -> dict[str, np.ndarray]:
    return collect(make_terrain("rigid"), KILL_CONFIG, progress=False).samples


@pytest.mark.integration  # a `pogox collect` subprocess, stopped and resumed
@pytest.mark.parametrize("signal_number", [signal.SIGINT, signal.SIGKILL], ids=["INT", "KILL"])
def test_killed_collect_keeps_its_finished_cycles_and_resumes(
    tmp_path: Path,
    signal_number: int,
    uninterrupted: dict[str, np.ndarray],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng()
    after = int(rng.integers(1, 5))
    out = tmp_path / "data"
    command = [sys.executable, "-m", "hybrid_deepc.cli", "pogox", "collect", "--terrain", "rigid"]
    command += ["--cycles", str(CYCLES), "--out", str(out), "--no-progress"]
    # A rigid-floor cycle can take only milliseconds on a quiet machine: the child is
    # stopped at a random moment after its commit `after`, then signalled (bounded retries).
    moment, returncode, stderr = interrupt_after(
        command,
        lambda: committed_cycles(out),
        after,
        CYCLES,
        signal_number,
        [float(rng.uniform(0.0, 0.2)), 0.05, 0.0, 0.0, 0.0],
        lambda: shutil.rmtree(out, ignore_errors=True),
        "commit",
    )
    assert returncode == (130 if signal_number == signal.SIGINT else -9), (moment, stderr)
    kept = assert_consistent(out)
    assert after <= kept < CYCLES, moment
    appended = []
    append = DatasetWriter.append

    def counting_append(self: DatasetWriter, *args: object) -> None:
        appended.append(1)
        append(self, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(DatasetWriter, "append", counting_append)
    assert main(command[3:]) == 0
    assert len(appended) == CYCLES - kept, moment  # resumed, not started over
    assert assert_consistent(out) == CYCLES
    resumed = load_dataset(out)
    assert resumed.meta["complete"]
    for name in FIELDS:
        np.testing.assert_array_equal(resumed.samples[name], uninterrupted[name], err_msg=moment)


def truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def empty(path: Path) -> None:
    path.write_bytes(b"")


DATASET_DAMAGE = {
    "truncated samples.npz": (NPZ_NAME, truncate),
    "emptied samples.npz": (NPZ_NAME, empty),
    "truncated meta.json": (META_NAME, truncate),
    "truncated samples.csv": (CSV_NAME, truncate),
    "truncated manifest": (MANIFEST_NAME, truncate),
    "emptied manifest": (MANIFEST_NAME, empty),
    "no manifest": (MANIFEST_NAME, Path.unlink),
}


@pytest.mark.parametrize("case", DATASET_DAMAGE)
def test_damaged_dataset_is_named_and_collected_anew(tmp_path: Path, case: str) -> None:
    name, damage = DATASET_DAMAGE[case]
    terrain = make_terrain("rigid")
    collect(terrain, SMALL, tmp_path, progress=False)
    damage(tmp_path / name)
    with pytest.raises(CacheError, match=name) as caught:
        load_dataset(tmp_path)
    assert caught.value.path in (tmp_path / name, tmp_path / MANIFEST_NAME)
    with pytest.warns(CacheWarning, match=f"{name}.*collecting the dataset anew") as warned:
        dataset = ensure_dataset(terrain, tmp_path, progress=False, config=SMALL)
    assert len(warned) == 1
    assert assert_consistent(tmp_path) == 7 and dataset.meta["complete"]


def test_collect_over_a_damaged_dataset_warns_and_starts_over(tmp_path: Path) -> None:
    terrain = make_terrain("rigid")
    collect(terrain, SMALL, tmp_path, progress=False)
    truncate(tmp_path / NPZ_NAME)
    with pytest.warns(CacheWarning, match="samples.npz.*collecting anew") as warned:
        dataset = collect(terrain, SMALL, tmp_path, progress=False)
    assert len(warned) == 1 and dataset.meta["complete"]
    assert assert_consistent(tmp_path) == 7


def cut_mid_line(path: Path) -> None:
    text = path.read_text()
    path.write_text(text[: text.index("\n", len(text) // 2) - 3])


def alter_a_value(path: Path) -> None:
    lines = path.read_text().splitlines()
    cells = lines[5].split(",")
    cells[2] = repr(float(cells[2]) + 1e-3)
    lines[5] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


PLAN_DAMAGE = {
    "emptied plan.csv": (hop_plan.CSV_NAME, empty),
    "plan.csv cut mid-line": (hop_plan.CSV_NAME, cut_mid_line),
    "plan.csv with an altered value": (hop_plan.CSV_NAME, alter_a_value),
    "truncated plan.json": (hop_plan.META_NAME, truncate),
    "emptied plan.json": (hop_plan.META_NAME, empty),
    "truncated plan manifest": (MANIFEST_NAME, truncate),
}


@pytest.fixture(scope="module")
def planned(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A small dataset and its DAMP plan for apex 1.3 m (copied before a test damages it)."""
    root = tmp_path_factory.mktemp("planned")
    data = root / "data"
    dataset = collect(make_terrain("mattress"), SMALL, data, progress=False)
    damp_reference(dataset, data, 1.3, root / "plan", progress=False)
    return data, root / "plan"


@pytest.mark.integration  # each case runs the DAMP planning pipeline again
@pytest.mark.parametrize("case", PLAN_DAMAGE)
def test_damaged_plan_is_named_and_planned_anew(
    planned: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, case: str
) -> None:
    data, original = planned
    plans = tmp_path / "plan"
    plans.mkdir()
    for path in original.iterdir():
        if path.is_file():
            (plans / path.name).write_bytes(path.read_bytes())
    name, damage = PLAN_DAMAGE[case]
    damage(plans / name)
    dataset = load_dataset(data)
    planned_again = []
    plan_hops = plan_reference.plan_hops

    def counting_plan_hops(*args: object, **kwargs: object) -> object:
        planned_again.append(1)
        return plan_hops(*args, **kwargs)

    monkeypatch.setattr(plan_reference, "plan_hops", counting_plan_hops)
    with pytest.warns(CacheWarning, match=f"{name}.*planning anew") as warned:
        again = damp_reference(dataset, data, 1.3, plans, progress=False)
    assert len(warned) == 1 and planned_again == [1]
    assert "planned now" in again.source
    assert hop_plan.load_plan(plans).apex == pytest.approx(1.3)
