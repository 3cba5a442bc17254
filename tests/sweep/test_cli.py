"""``hybrid-deepc sweep`` on the serial backend over ``lti-demo``: dry run, spec file, report."""

from __future__ import annotations

import json
import statistics
from pathlib import Path

import pytest

from hybrid_deepc.cli import main
from problems.lti.demo import sweep_cell

GRID = ["--grid", "seed=0,1,2", "--grid", "samples=300,1200"]
COMMAND = ["--", "lti-demo", "--noise", "0.05"]
DTM = "nrmse.data transition matrix"


def serial(out: Path, *extra: str) -> list[str]:
    return ["sweep", "--backend", "serial", "--no-progress", "--out", str(out), *extra]


def test_dry_run_lists_the_cells_and_runs_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert main([*serial(out, "--dry-run", "--json", *GRID), *COMMAND]) == 0
    listing = json.loads(capsys.readouterr().out)
    assert [(c["seed"], c["samples"]) for c in listing] == [
        (s, n) for s in (0, 1, 2) for n in (300, 1200)
    ]
    assert listing[0]["command"] == [*COMMAND[1:], "--seed", "0", "--samples", "300"]
    assert not any(c["finished"] for c in listing)
    assert not out.exists()
    assert main([*serial(out, "--dry-run", *GRID), *COMMAND]) == 0
    assert "6 cells, 6 to run, 0 finished" in capsys.readouterr().out


def test_rows_are_the_commands_own_metrics(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert main([*serial(out, "--json", "--grid", "seed=0,1"), *COMMAND]) == 0
    rows = json.loads(capsys.readouterr().out)
    for row in rows:
        expected = sweep_cell(["--noise", "0.05", "--seed", str(row["seed"])])
        assert row[DTM] == expected["nrmse"]["data transition matrix"]
        assert row["noise"] == 0.05 and row["status"] == "ok"
    assert main([*serial(out, "--dry-run", "--grid", "seed=0,1,2"), *COMMAND]) == 0
    assert "3 cells, 1 to run, 2 finished" in capsys.readouterr().out


def test_spec_file_sweep_with_an_error_row_and_its_report(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = tmp_path / "lti.toml"
    spec.write_text(
        'command = ["lti-demo", "--noise", "0.05"]\n'
        "[axes]\nsamples = [20, 300, 1200]\nseed = [0, 1, 2]\n"
    )
    out = tmp_path / "out"
    assert main([*serial(out, "--json", "--spec", str(spec))]) == 1  # 20 samples: error rows
    rows = json.loads(capsys.readouterr().out)
    assert [row["status"] for row in rows] == ["error"] * 3 + ["ok"] * 6
    assert all("not persistently exciting" in row["error"] for row in rows[:3])
    assert main(["sweep", "report", str(out), "--metric", DTM]) == 0
    text = capsys.readouterr().out
    medians = {
        n: statistics.median(row[DTM] for row in rows if row["samples"] == n) for n in (300, 1200)
    }
    assert "9 rows, 6 ok, 3 errors" in text
    assert f"| 300 | 3 | {medians[300]:.4g} | 1 |" in text
    assert f"| 1200 | 3 | {medians[1200]:.4g} | {medians[1200] / medians[300]:.4g} |" in text
    for name in (f"{DTM}_box.png", f"{DTM}_heatmap.png"):
        assert (out / "report" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "report" / "report.md").read_text().strip() in text


def test_report_of_a_folder_without_a_sweep_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["sweep", "report", str(tmp_path)]) == 2
    assert "holds no sweep results" in capsys.readouterr().err


def test_a_command_that_cannot_be_swept_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([*serial(tmp_path, "--grid", "seed=0"), "--", "pogox", "estimate"]) == 2
    error = capsys.readouterr().err
    assert "'pogox estimate' is not a command that can be swept" in error
    assert "lti-demo" in error and "pogox run" in error and "pogox plan" in error
    assert not (tmp_path / "rows").exists()


def test_options_the_command_refuses_are_an_error_row(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert main([*serial(out, "--json", "--grid", "seed=0,x"), *COMMAND]) == 1
    ok, refused = json.loads(capsys.readouterr().out)
    assert ok["status"] == "ok"
    assert refused["status"] == "error" and "--seed: invalid int value: 'x'" in refused["error"]
