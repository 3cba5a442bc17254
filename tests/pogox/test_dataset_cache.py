"""The dataset cache: one folder per terrain and settings, reused only for equal settings."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

from problems.pogox.commands.options import dataset_from_args
from problems.pogox.data import collect as collection
from problems.pogox.data.collect import (
    CollectionConfig,
    collect,
    collection_key,
    default_folder,
    ensure_dataset,
)
from problems.pogox.data.dataset import load_dataset
from problems.pogox.robot.terrains import make_terrain
from problems.pogox.types import PogoXError

SMALL = CollectionConfig(cycles=2, heights=(1.2, 1.3))


def arguments(*params: str, data: Path | None = None) -> argparse.Namespace:
    """The options ``pogox run/plan/predict`` give :func:`dataset_from_args`."""
    return argparse.Namespace(
        terrain="mattress", terrain_param=list(params), data=None if data is None else str(data)
    )


def test_every_setting_that_changes_the_data_changes_the_folder() -> None:
    mattress = make_terrain("mattress")
    folder = default_folder(mattress)
    assert folder.parent == Path("runs/pogox/mattress")
    assert default_folder(make_terrain("mattress", {"stiffness": "600"})) == folder
    assert default_folder(make_terrain("mattress", {"stiffness": "600.0"})) == folder
    others = [
        default_folder(make_terrain("mattress", {"stiffness": "900"})),
        default_folder(make_terrain("mattress", {"damping": "3"})),
        default_folder(mattress, CollectionConfig(seed=1)),
        default_folder(mattress, CollectionConfig(cycles=49)),
        default_folder(mattress, CollectionConfig(jitter=0.03)),
        default_folder(mattress, CollectionConfig(heights=(1.0, 1.5))),
        default_folder(make_terrain("rigid")),
    ]
    assert len({folder, *others}) == len(others) + 1
    assert folder.name == collection_key(mattress)


def test_two_terrain_parameters_give_two_datasets_and_equal_ones_reuse_theirs(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    soft = make_terrain("mattress", {"stiffness": "400"})
    stiff = make_terrain("mattress", {"stiffness": "900"})
    first = ensure_dataset(soft, progress=False, config=SMALL)
    second = ensure_dataset(stiff, progress=False, config=SMALL)
    assert capsys.readouterr().err.count("collecting one") == 2
    assert first.meta["terrain"]["stiffness"] == 400.0
    assert second.meta["terrain"]["stiffness"] == 900.0
    assert default_folder(soft, SMALL) != default_folder(stiff, SMALL)
    assert not np.array_equal(first.samples["force"], second.samples["force"])

    def no_collection(*args: object, **kwargs: object) -> None:
        raise AssertionError("collected again")

    monkeypatch.setattr(collection, "collect", no_collection)
    again = ensure_dataset(
        make_terrain("mattress", {"stiffness": "400"}), progress=False, config=SMALL
    )
    assert capsys.readouterr().err == ""
    np.testing.assert_array_equal(again.samples["force"], first.samples["force"])
    assert again.meta["terrain"] == first.meta["terrain"]


def test_an_interrupted_dataset_is_completed_not_read_as_it_is(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    terrain = make_terrain("rigid")
    hop_cycle = collection._hop_cycle
    calls = []

    def interrupted_in_the_last_cycle(*args, **kwargs):  # type: ignore[no-untyped-def]
        calls.append(1)
        if len(calls) == SMALL.cycles:
            raise KeyboardInterrupt
        return hop_cycle(*args, **kwargs)

    with monkeypatch.context() as patch:
        patch.setattr(collection, "_hop_cycle", interrupted_in_the_last_cycle)
        with pytest.raises(KeyboardInterrupt):
            collect(terrain, SMALL, tmp_path, progress=False)
    assert load_dataset(tmp_path).meta["cycles_completed"] == SMALL.cycles - 1
    dataset = ensure_dataset(terrain, tmp_path, progress=False, config=SMALL)
    assert dataset.meta["complete"] and dataset.meta["cycles_completed"] == SMALL.cycles
    assert load_dataset(tmp_path).meta["complete"]


def test_a_named_folder_of_other_settings_is_refused_not_overwritten(tmp_path: Path) -> None:
    collect(make_terrain("mattress"), SMALL, tmp_path, progress=False)
    before = load_dataset(tmp_path).samples["force"]
    stiff = make_terrain("mattress", {"stiffness": "900"})
    with pytest.raises(PogoXError, match="other settings \\(terrain"):
        ensure_dataset(stiff, tmp_path, progress=False, config=SMALL)
    np.testing.assert_array_equal(load_dataset(tmp_path).samples["force"], before)


def test_terrain_parameters_must_match_the_data_named_with_data(tmp_path: Path) -> None:
    collect(make_terrain("mattress"), SMALL, tmp_path, progress=False)
    dataset, folder = dataset_from_args(arguments("stiffness=600", data=tmp_path))
    assert folder == tmp_path and dataset.meta["terrain"]["stiffness"] == 600.0
    with pytest.raises(PogoXError, match="--terrain-param stiffness=900 does not match"):
        dataset_from_args(arguments("stiffness=900", data=tmp_path))


def test_a_dataset_in_the_folder_layout_without_a_key_is_named_and_not_read(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    terrain = make_terrain("rigid")
    collect(terrain, SMALL, Path("runs/pogox/rigid"), progress=False)
    dataset = ensure_dataset(terrain, progress=False, config=SMALL)
    err = capsys.readouterr().err
    assert "runs/pogox/rigid/ has no settings key" in err and "collecting one" in err
    assert (default_folder(terrain, SMALL) / "manifest.json").is_file()
    assert dataset.meta["complete"]
