"""The evidence table's hop metrics and bootstrap ratios against hand-computed values."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from problems.pogox.checks.study import (
    RUNS,
    Hops,
    load_cell,
    merge,
    metric,
    ratio_interval,
    save_cell,
    split_hops,
)
from problems.pogox.commands.study import verdict

DT = 0.005


def synthetic_log(hops: int, steps: int, offset: float) -> dict[str, np.ndarray]:
    """``hops`` plan periods of ``steps`` samples; contact in the middle third of each."""
    phase = np.tile(np.arange(steps), hops)
    contact = (phase >= steps // 3) & (phase < 2 * steps // 3)
    z_ref = np.tile(1.0 - 0.5 * np.sin(np.pi * np.arange(steps) / steps), hops)
    error = offset * (1 + (phase % 2))  # alternating errors offset, 2 offset
    return {
        "cycle_time": phase * DT,
        "contact": contact.astype(int),
        "z": z_ref + error,
        "z_ref": z_ref,
        "force_true": np.where(contact, 10.0, 0.0),
        "force_predicted": np.where(contact, 10.0 + 3 * offset, np.nan),
        "thrust": np.full(phase.size, 2.0),
    }


@settings(max_examples=20, deadline=None)
@given(hops=st.integers(2, 6), steps=st.integers(9, 40), offset=st.floats(1e-3, 0.1))
def test_split_hops_leaves_the_first_hop_out_and_sums_each_hop(
    hops: int, steps: int, offset: float
) -> None:
    log = synthetic_log(hops, steps, offset)
    result = split_hops(log, apex=1.0, touchdown_time=(steps // 3) * DT, dt=DT)
    assert result.size == hops - 1
    errors = offset * (1 + (np.arange(steps) % 2))
    assert metric(result, "height") == pytest.approx(np.sqrt(np.mean(errors**2)))
    assert metric(result, "force_prediction") == pytest.approx(3 * offset)
    assert metric(result, "thrust_effort") == pytest.approx(4.0 * steps * DT)
    assert metric(result, "touchdown_error") == pytest.approx(0.0, abs=1e-12)


def test_the_ratio_of_a_run_to_itself_is_one_and_its_interval_holds_it() -> None:
    log = synthetic_log(6, 30, 0.01)
    log["z"] = log["z"] + 0.002 * np.random.default_rng(0).standard_normal(log["z"].size)
    hops = split_hops(log, 1.0, 10 * DT, DT)
    point, low, high = ratio_interval(hops, hops, "height", np.random.default_rng(1), 500)
    assert point == 1.0 and low < 1.0 < high
    twice = Hops(
        {n: 4 * v for n, v in hops.squares.items()},
        hops.counts,
        {n: 2 * v for n, v in hops.values.items()},
    )
    point, low, high = ratio_interval(twice, hops, "height", np.random.default_rng(1), 500)
    assert point == pytest.approx(2.0) and low < 2.0 < high
    assert ratio_interval(twice, hops, "thrust_effort", np.random.default_rng(1), 50)[0] == 2.0
    assert merge([hops, twice]).size == 2 * hops.size


@settings(max_examples=10, deadline=None)
@given(
    hops=st.integers(2, 5),
    steps=st.integers(9, 30),
    offsets=st.lists(st.floats(1e-3, 0.1), min_size=3, max_size=3),
)
def test_a_saved_cell_reads_back_bit_for_bit_for_its_settings_only(
    tmp_path_factory: pytest.TempPathFactory, hops: int, steps: int, offsets: list[float]
) -> None:
    folder: Path = tmp_path_factory.mktemp("cell")
    runs = {
        run: split_hops(synthetic_log(hops, steps, offset), 1.0, (steps // 3) * DT, DT)
        for run, offset in zip(RUNS, offsets, strict=True)
    }
    reports = [{"controller": c, "plan": p, "fell": False, "fallbacks": 0} for p, c in RUNS]
    settings_ = {"terrain": "flex", "apex": 1.3, "seed": 2, "cycles": hops}
    assert load_cell(folder, settings_) is None
    save_cell(folder, settings_, runs, reports)
    loaded = load_cell(folder, settings_)
    assert loaded is not None
    hops_back, reports_back = loaded
    assert reports_back == reports
    for run in RUNS:
        for table, back in (
            (runs[run].squares, hops_back[run].squares),
            (runs[run].counts, hops_back[run].counts),
            (runs[run].values, hops_back[run].values),
        ):
            assert table.keys() == back.keys()
            for name in table:
                np.testing.assert_array_equal(back[name], table[name])
    assert load_cell(folder, settings_ | {"cycles": hops + 1}) is None
    assert load_cell(folder, settings_ | {"seed": 3}) is None
    (folder / "hops.npz").write_bytes(b"cut")
    assert load_cell(folder, settings_) is None


def test_a_study_of_finished_cells_runs_no_loop_and_tables_them(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from hybrid_deepc.cli import main
    from hybrid_deepc.sweep.store import ResultStore, make_row
    from problems.pogox.commands import run as run_command
    from problems.pogox.commands.study import study_spec

    def no_loop(*_: object) -> None:
        raise AssertionError("a finished cell was run again")

    monkeypatch.setattr(run_command, "prepare", no_loop)
    out = tmp_path / "study"
    store = ResultStore(out)
    options = {"terrains": ["flex"], "apexes": [1.3], "seeds": [0, 1], "cycles": 4}
    cells = study_spec(argparse.Namespace(**options, data=None, plan=None)).cells()
    offsets = {("damp", "dapc"): 0.01, ("spring-damper", "sd-mpc"): 0.03, ("damp", "sd-mpc"): 0.04}
    for seed, cell in zip((0, 1), cells, strict=True):
        folder = store.cell_folder(cell)
        folder.mkdir(parents=True)
        runs = {}
        for (plan, controller), offset in offsets.items():
            log = synthetic_log(4, 30, offset)
            log["zdot"] = np.gradient(log["z"]) / DT
            log["force_true"] = np.where(log["contact"] == 1, -900 * (log["z"] - 1.0), np.nan)
            log["force_predicted"] = log["force_true"] + 3 * offset
            with (folder / f"{plan}_{controller}_log.csv").open("w") as handle:
                handle.write(",".join(log) + "\n")
                for row in zip(*log.values(), strict=True):
                    handle.write(",".join(repr(float(v)) for v in row) + "\n")
            runs[(plan, controller)] = split_hops(log, 1.3, 9 * DT, DT)  # touchdown 1 step late
        settings_ = {"terrain": "flex", "apex": 1.3, "seed": seed, "cycles": 4}
        reports = [
            {"terrain": "flex", "apex": 1.3, "controller": c, "plan": p, "fell": False}
            | {"fallbacks": 2 * seed if c == "dapc" else 0}
            for p, c in offsets
        ]
        reports[1]["fell"] = seed == 1
        save_cell(folder, settings_, runs, reports)
        store.commit(make_row(cell, {"damp/dapc": {"fell": False}}, "", 1.0, "here"))
    arguments = ["pogox", "study", "--terrains", "flex", "--apexes", "1.3", "--seeds", "0", "1"]
    assert main([*arguments, "--cycles", "4", "--out", str(out), "--no-progress"]) == 0
    table = (out / "table.md").read_text()
    # force prediction (same plan) 3*0.01 over 3*0.04, height 0.01 over 0.03 and over 0.04
    assert "| flex | 1.3 | 0.25 [0.25, 0.25] | 0.33 [0.33, 0.33] | 0.25 [0.25, 0.25] |" in table
    assert "| 1.33 [1.33, 1.33] | yes | yes | yes | 1 | 2 |" in table  # same-mpc; goals; falls
    assert (out / "ratios.png").stat().st_size > 0
    law = (out / "ground_law.csv").read_text().splitlines()
    assert law[0].startswith("terrain,apex,affine_nrmse,cubic_nrmse")
    assert float(law[1].split(",")[2]) < 1e-9  # the synthetic force is affine in z
    captured = capsys.readouterr()
    assert "flex" in captured.out and "0 cells run, 2 finished before" in captured.err


@pytest.mark.parametrize(
    ("low", "high", "expected"),
    [(0.3, 0.5, "yes"), (0.45, 0.55, "open"), (0.5001, 0.7, "no"), (1.2, 1.3, "no")],
)
def test_a_goal_holds_only_when_the_whole_interval_meets_it(
    low: float, high: float, expected: str
) -> None:
    assert (
        verdict({"ratio": (low + high) / 2, "ratio_low": low, "ratio_high": high}, 0.5) == expected
    )


#: Row columns that measure time or memory: they differ between any two runs.
TIMING = ("wall_s", "host", "step_ms_", "rss_mb", "gc", "steps_over_period")


@pytest.mark.integration
def test_a_study_gives_the_same_rows_and_tables_on_ray_and_serially(
    tmp_path: Path, mattress_folder: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import tempfile

    from hybrid_deepc.cli import main
    from hybrid_deepc.sweep.store import read_table

    ray_folder = Path(tempfile.mkdtemp(prefix="hdray", dir="/tmp"))  # a short socket path
    arguments = ["pogox", "study", "--terrains", "mattress", "--apexes", "1.3", "--seeds", "0"]
    arguments += ["1", "--cycles", "2", "--data", str(mattress_folder), "--no-progress"]
    arguments += ["--plan", str(tmp_path / "plan"), "--num-cpus", "2"]
    arguments += ["--ray-temp-dir", str(ray_folder)]
    outputs = {}
    for backend in ("serial", "ray"):
        out = tmp_path / backend
        assert main([*arguments, "--backend", backend, "--out", str(out)]) == 0
        assert "2 cells run, 0 finished before" in capsys.readouterr().err
        rows = [
            {
                k: v
                for k, v in row.items()
                if not any(part.startswith(TIMING) for part in k.split("."))
            }
            for row in read_table(out)
        ]
        tables = {name: (out / name).read_text() for name in ("cells.csv", "table.csv")}
        outputs[backend] = (rows, tables)
    assert [(row["terrain"], row["apex"], row["seed"]) for row in outputs["ray"][0]] == [
        ("mattress", 1.3, 0),
        ("mattress", 1.3, 1),
    ]
    assert all(row["status"] == "ok" for row in outputs["ray"][0])
    assert outputs["ray"][0][0]["damp/dapc.height_rmse_m"] > 0
    assert (
        outputs["ray"][0][0]["damp/dapc.height_rmse_m"]
        != outputs["ray"][0][1]["damp/dapc.height_rmse_m"]
    )
    assert json.dumps(outputs["ray"][0], sort_keys=True) == json.dumps(
        outputs["serial"][0], sort_keys=True
    )
    assert outputs["ray"][1] == outputs["serial"][1]
    table = (tmp_path / "ray" / "table.md").read_text()
    assert "| mattress | 1.3 |" in table and "nan" not in table
    assert main([*arguments, "--backend", "serial", "--out", str(tmp_path / "ray")]) == 0
    assert "0 cells run, 2 finished before" in capsys.readouterr().err
