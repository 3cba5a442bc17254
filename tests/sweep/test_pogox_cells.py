"""The PogoX commands as sweep cells: the shared work their options name."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hybrid_deepc.cli import main
from hybrid_deepc.sweep.shared import unique
from problems.pogox.data.collect import CollectionConfig, collect, collection_key
from problems.pogox.data.dataset import load_dataset
from problems.pogox.robot.terrains import make_terrain
from problems.pogox.sweep import plan_shared, run_shared


def test_a_run_needs_its_dataset_then_its_plans(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.chdir(tmp_path)
    dataset, plans = run_shared(["--terrain", "flex", "--apex", "1.0"])
    assert (dataset.stage, plans.stage) == (0, 1)
    key = collection_key(make_terrain("flex"))
    assert dataset.target == tmp_path / "runs" / "pogox" / "flex" / key
    assert plans.target == tmp_path / "runs" / "pogox-plan" / "flex" / key / "apex-1.00"
    assert run_shared(["--terrain", "flex", "--cycles", "3"])[0].key == dataset.key
    assert run_shared(["--terrain", "flex", "--terrain-param", "young=2500"])[0].key != dataset.key
    (recorded,) = run_shared(["--terrain", "flex", "--reference", "recorded"])
    assert recorded.key == dataset.key
    assert run_shared(["--data", "elsewhere", "--reference", "recorded"]) == []
    (plan_data,) = plan_shared(["--terrain", "flex", "--apex", "1.6"])
    assert plan_data.key == dataset.key


def test_two_stiffnesses_get_their_own_dataset_and_plan_folders(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.chdir(tmp_path)
    soft, stiff = (
        run_shared(["--terrain", "mattress", "--terrain-param", f"stiffness={value}"])
        for value in (800, 900)
    )
    assert soft[0].target != stiff[0].target and soft[1].target != stiff[1].target
    assert soft[1].target.parent.name == soft[0].target.name
    stages = unique([*soft, *stiff])
    assert [len(stage) for stage in stages] == [2, 2]
    same = run_shared(["--terrain", "mattress", "--terrain-param", "stiffness=800.0"])
    assert [work.key for work in same] == [work.key for work in soft]


def test_a_plan_from_named_data_is_keyed_by_its_settings(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.chdir(tmp_path)
    data = tmp_path / "data"
    collect(
        make_terrain("rigid"), CollectionConfig(cycles=2, heights=(1.2, 1.3)), data, progress=False
    )
    (plans,) = run_shared(["--terrain", "rigid", "--data", str(data)])
    key = load_dataset(data).settings_key
    assert plans.target == tmp_path / "runs" / "pogox-plan" / "rigid" / key / "apex-1.30"


def test_a_collect_sweep_gives_each_seed_the_collection_of_the_library(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    arguments = ["sweep", "--backend", "serial", "--out", str(out), "--json", "--no-progress"]
    arguments += ["--grid", "seed=0,1", "--", "pogox", "collect", "--terrain", "mattress"]
    assert main([*arguments, "--cycles", "1", "--heights", "1.2"]) == 0, capsys.readouterr().err
    rows = json.loads(capsys.readouterr().out)
    assert [(row["seed"], row["status"]) for row in rows] == [(0, "ok"), (1, "ok")]
    for row in rows:
        config = CollectionConfig(cycles=1, heights=(1.2, 1.2), seed=row["seed"])
        reference = collect(
            make_terrain("mattress"), config, tmp_path / f"ref{row['seed']}", progress=False
        )
        cycle = reference.meta["cycles"][0]
        assert (row["cycles"], row["samples"]) == (1, len(reference))
        assert row["apex_error_mean_m"] == cycle["apex"] - cycle["target"]
    assert rows[0]["apex_error_mean_m"] != rows[1]["apex_error_mean_m"]  # the seeds' jitters differ
