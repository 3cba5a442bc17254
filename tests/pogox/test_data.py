"""PogoX data collection: PD height control, dataset storage, reproducibility, interruption."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hybrid_deepc.cli import main
from problems.pogox.control.pd import Phase, height_schedule
from problems.pogox.data import collect as collect_module
from problems.pogox.data.collect import CollectionConfig, collect
from problems.pogox.data.dataset import CSV_NAME, FIELDS, load_dataset, read_csv
from problems.pogox.data.interaction import interaction_signals, interaction_trajectories
from problems.pogox.robot.terrains import make_terrain
from problems.pogox.types import PogoXError

SMOKE = CollectionConfig(cycles=7)  # one cycle per level 1.0, 1.1, ..., 1.6 m


def test_pd_controller_reaches_its_apex_targets_on_rigid_ground() -> None:
    config = CollectionConfig(cycles=7, jitter=0.0)
    dataset = collect(make_terrain("rigid"), config, progress=False)
    cycles = dataset.meta["cycles"]
    targets = [c["target"] for c in cycles]
    np.testing.assert_allclose(targets, np.round(np.arange(1.0, 1.65, 0.1), 6))
    np.testing.assert_allclose([c["apex"] for c in cycles], targets, atol=0.01)
    phases = dataset.samples["phase"]
    assert set(np.unique(phases)) == {int(p) for p in Phase}
    # every cycle runs apex -> descent -> stance -> ascent
    for segment in dataset.segments():
        changes = segment["phase"][np.r_[True, np.diff(segment["phase"]) != 0]]
        assert len(changes) >= 3 * len(cycles)


def test_height_schedule_visits_every_level_in_blocks() -> None:
    levels, targets = height_schedule(50, 1.0, 1.6)
    counts = np.unique(levels, return_counts=True)[1]
    assert counts.tolist() == [8, 7, 7, 7, 7, 7, 7]
    assert np.all(np.diff(levels) >= 0)
    np.testing.assert_array_equal(levels, targets)
    rng = np.random.default_rng(0)
    _, jittered = height_schedule(50, 1.0, 1.6, jitter=0.02, rng=rng)
    assert np.abs(jittered - levels).max() <= 0.02
    with pytest.raises(PogoXError, match="cannot visit the 7 height levels"):
        height_schedule(3, 1.0, 1.6)


def test_dataset_round_trip(mattress_folder: Path) -> None:
    in_memory = collect(make_terrain("mattress"), SMOKE, progress=False)
    loaded = load_dataset(mattress_folder)
    from_csv = read_csv(mattress_folder / CSV_NAME)
    assert list(loaded.samples) == list(FIELDS)
    for name in FIELDS:
        np.testing.assert_array_equal(loaded.samples[name], in_memory.samples[name])
        np.testing.assert_array_equal(from_csv[name], in_memory.samples[name])
        assert from_csv[name].dtype == loaded.samples[name].dtype
    meta = loaded.meta
    assert meta["complete"] and meta["cycles_completed"] == 7
    assert meta["dt"] == 0.005 and meta["z_nominal"] == 0.5
    assert meta["terrain"]["name"] == "mattress" and "maxwell_damping" in meta["terrain"]
    assert {"hybrid_deepc", "mujoco", "numpy", "python"} <= set(meta["versions"])
    assert meta["collection"]["seed"] == 0 and meta["collection"]["heights"] == [1.0, 1.6]
    assert np.allclose(np.diff(loaded.samples["time"]), 0.005)


def test_collection_is_reproducible_from_the_seed() -> None:
    config = CollectionConfig(cycles=7, seed=5)
    first = collect(make_terrain("mattress"), config, progress=False)
    again = collect(make_terrain("mattress"), config, progress=False)
    other = collect(make_terrain("mattress"), CollectionConfig(cycles=7, seed=6), progress=False)
    for name in FIELDS:
        np.testing.assert_array_equal(first.samples[name], again.samples[name])
    assert not np.array_equal(first.samples["target"], other.samples["target"])


def test_interrupted_collection_keeps_the_finished_cycles(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real_make_plant = collect_module.make_plant

    def interrupting_plant(*args: object, **kwargs: object) -> object:
        plant = real_make_plant(*args, **kwargs)
        step, count = plant.step, [0]

        def step_then_interrupt(u: float) -> None:
            count[0] += 1
            if count[0] == 600:  # in the fourth cycle (about 180 samples each)
                raise KeyboardInterrupt
            step(u)

        plant.step = step_then_interrupt
        return plant

    monkeypatch.setattr(collect_module, "make_plant", interrupting_plant)
    status = main(["pogox", "collect", "--cycles", "7", "--out", str(tmp_path), "--no-progress"])
    assert status == 130
    dataset = load_dataset(tmp_path)
    finished = dataset.meta["cycles_completed"]
    assert finished == 3 and not dataset.meta["complete"]
    assert sorted(dataset.cycle_levels) == [0, 1, 2]
    assert read_csv(tmp_path / CSV_NAME)["time"].size == len(dataset)


def test_interaction_signals_are_zero_in_flight(mattress_folder: Path) -> None:
    dataset = load_dataset(mattress_folder)
    u, y = interaction_signals(dataset.samples, dataset.z_nominal)
    contact = dataset.samples["contact"] == 1
    assert np.all(u[~contact] == 0) and np.all(y[~contact] == 0)
    np.testing.assert_array_equal(u[contact, 0], dataset.samples["z"][contact] - 0.5)
    np.testing.assert_array_equal(y[contact, 0], dataset.samples["force"][contact])
    # near touchdown the body is about L_max above the ground
    touchdowns = np.flatnonzero(np.diff(contact.astype(int)) == 1) + 1
    assert np.abs(u[touchdowns, 0]).max() < 0.03
    (whole,) = interaction_trajectories(dataset)
    assert (whole.m, whole.p, len(whole), whole.dt) == (2, 1, len(dataset), 0.005)
    assert len(interaction_trajectories(dataset, {0, 1, 5})) == 2


def test_collect_command_on_the_flex_terrain_writes_the_three_files(tmp_path: Path) -> None:
    args = "pogox collect --terrain flex --terrain-param young=3000 --cycles 4 --heights 1.0:1.3"
    status = main([*args.split(), "--seed", "2", "--no-progress", "--out", str(tmp_path)])
    assert status == 0
    assert {p.name for p in tmp_path.iterdir()} == {"samples.npz", "samples.csv", "meta.json"}
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["terrain"]["name"] == "flex" and meta["terrain"]["young"] == 3000.0
    assert meta["collection"]["seed"] == 2 and meta["cycles_completed"] == 4
    dataset = load_dataset(tmp_path)
    assert dataset.samples["terrain_deflection"].max() > 0.02  # the slab really deforms


def test_collect_command_reports_bad_input_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = main(["pogox", "collect", "--heights", "high", "--out", str(tmp_path)])
    assert status == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("hybrid-deepc: error: --heights expects LOW:HIGH")
    assert "\n" not in err
    assert main(["pogox", "collect", "--terrain-param", "k=1", "--out", str(tmp_path)]) == 2


def test_load_dataset_explains_a_missing_dataset(tmp_path: Path) -> None:
    with pytest.raises(PogoXError, match="no PogoX dataset"):
        load_dataset(tmp_path)


def test_pogox_command_group_lists_its_subcommands(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["pogox"]) == 0
    out = capsys.readouterr().out
    assert "collect" in out and "predict" in out
