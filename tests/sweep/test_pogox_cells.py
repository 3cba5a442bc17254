"""The PogoX commands as sweep cells: the shared work their options name."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hybrid_deepc.cli import main
from problems.pogox.data.collect import CollectionConfig, collect
from problems.pogox.robot.terrains import make_terrain
from problems.pogox.sweep import plan_shared, run_shared


def test_a_run_needs_its_dataset_then_its_plans(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.chdir(tmp_path)
    dataset, plans = run_shared(["--terrain", "flex", "--apex", "1.0"])
    assert (dataset.stage, plans.stage) == (0, 1)
    assert dataset.target == tmp_path / "runs" / "pogox" / "flex"
    assert plans.target == tmp_path / "runs" / "pogox-plan" / "flex" / "apex-1.00"
    assert run_shared(["--terrain", "flex", "--cycles", "3"])[0].key == dataset.key
    assert run_shared(["--terrain", "flex", "--terrain-param", "young=2500"])[0].key != dataset.key
    (recorded,) = run_shared(["--terrain", "flex", "--reference", "recorded"])
    assert recorded.key == dataset.key
    assert run_shared(["--data", "elsewhere", "--reference", "recorded"]) == []
    (plan_data,) = plan_shared(["--terrain", "flex", "--apex", "1.6"])
    assert plan_data.key == dataset.key


def test_two_stiffnesses_in_one_dataset_folder_are_refused_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    arguments = ["sweep", "--backend", "serial", "--out", str(tmp_path / "out")]
    arguments += ["--grid", "terrain-param=stiffness=800,stiffness=900", "--", "pogox", "run"]
    assert main(arguments) == 2
    assert "different contents in one cache folder" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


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
