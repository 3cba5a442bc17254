"""The sweep engine on the serial backend: rows, error rows, shared work, resume, the table."""

from __future__ import annotations

import csv
import math
import multiprocessing
import os
import signal
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from hybrid_deepc.errors import SweepError
from hybrid_deepc.sweep.backends import SerialBackend
from hybrid_deepc.sweep.engine import plan_sweep, run_sweep
from hybrid_deepc.sweep.grid import Cell, SweepSpec
from hybrid_deepc.sweep.shared import SharedWork, produce, unique
from hybrid_deepc.sweep.store import ResultStore, Row
from tests.sweep.cells import COMMANDS


def sweep(root: Path, axes: dict[str, tuple[str, ...]], *words: str, force: bool = False):
    spec = SweepSpec(("square", "--root", str(root), *words), axes)
    return run_sweep(spec, root / "out", SerialBackend(), force, False, COMMANDS)


def log(root: Path) -> list[str]:
    return (root / "log").read_text().splitlines() if (root / "log").exists() else []


def test_rows_hold_the_axes_the_metrics_and_the_status(tmp_path: Path) -> None:
    outcome = sweep(tmp_path, {"x": ("1", "2", "3")})
    assert [row["x"] for row in outcome.rows] == [1, 2, 3]
    assert [row["square"] for row in outcome.rows] == [1, 4, 9]
    assert [row["nested.half"] for row in outcome.rows] == [0.5, 1.0, 1.5]
    assert all(row["status"] == "ok" and row["error"] == "" for row in outcome.rows)
    assert all(row["wall_s"] >= 0.0 and row["host"] for row in outcome.rows)
    assert (outcome.ran, outcome.skipped, outcome.errors) == (3, 0, [])


def test_a_failing_cell_is_an_error_row_and_the_sweep_goes_on(tmp_path: Path) -> None:
    spec = SweepSpec(("square", "--root", str(tmp_path)), {"x": ("1", "2")})
    failing = SweepSpec(("square", "--root", str(tmp_path), "--fail"), {"x": ("3",)})
    out = tmp_path / "out"
    run_sweep(failing, out, SerialBackend(), progress=False, commands=COMMANDS)
    outcome = run_sweep(spec, out, SerialBackend(), progress=False, commands=COMMANDS)
    assert [row["status"] for row in outcome.rows] == ["ok", "ok"]
    (row,) = ResultStore(out).write_table(failing.cells())
    assert row["status"] == "error" and "ValueError: x=3 asked to fail" in row["error"]
    assert "square" not in row


def test_resume_runs_only_missing_and_failed_cells_and_force_reruns_all(tmp_path: Path) -> None:
    out = tmp_path / "out"
    spec = SweepSpec(("square", "--root", str(tmp_path)), {"x": ("1", "2", "3", "4")})
    run_sweep(
        SweepSpec(spec.command, {"x": ("1", "3")}), out, SerialBackend(), False, False, COMMANDS
    )
    store = ResultStore(out)
    (out / "rows" / f"{spec.cells()[2].key}.json").unlink()  # x=3 lost
    first = log(tmp_path)
    outcome = run_sweep(spec, out, SerialBackend(), False, False, COMMANDS)
    assert (outcome.ran, outcome.skipped) == (3, 1)
    assert log(tmp_path)[len(first) :] == ["cell 2", "cell 3", "cell 4"]
    assert store.finished() == {cell.key for cell in spec.cells()}
    again = run_sweep(spec, out, SerialBackend(), False, False, COMMANDS)
    assert (again.ran, again.skipped, len(again.rows)) == (0, 4, 4)
    forced = run_sweep(spec, out, SerialBackend(), True, False, COMMANDS)
    assert (forced.ran, forced.skipped) == (4, 0)


def test_shared_work_is_made_once_per_fingerprint_stage_by_stage_before_the_cells(
    tmp_path: Path,
) -> None:
    outcome = sweep(tmp_path, {"table": ("a", "b"), "x": ("1", "2", "3")})
    lines = log(tmp_path)
    assert sorted(lines[:2]) == ["table a", "table b"]
    assert sorted(lines[2:4]) == ["index a", "index b"]
    assert sorted(lines[4:]) == sorted(f"cell {x}" for x in (1, 2, 3) for _ in "ab")
    assert [row["index"] for row in outcome.rows] == [f"table {t} indexed" for t in "aaabbb"]


def test_failed_shared_work_makes_error_rows_of_its_cells_only(tmp_path: Path) -> None:
    spec = SweepSpec(
        ("square", "--root", str(tmp_path), "--broken-table", "--table", "z"), {"x": ("1", "2")}
    )
    outcome = run_sweep(spec, tmp_path / "out", SerialBackend(), progress=False, commands=COMMANDS)
    assert [row["status"] for row in outcome.rows] == ["error", "error"]
    assert all("table z: OSError: cannot write table z" in row["error"] for row in outcome.rows)
    assert "cell 1" not in log(tmp_path) and "index z" not in log(tmp_path)


def test_two_contents_for_one_cache_folder_are_refused(tmp_path: Path) -> None:
    def nothing() -> None:
        return None

    def work(key: str, stage: int = 0) -> SharedWork:
        return SharedWork(key, tmp_path / "data", stage, f"dataset {key}", nothing)

    assert unique([work("a"), work("a")]) == [[work("a")]]
    with pytest.raises(SweepError, match="different contents in one cache folder"):
        unique([work("a"), work("b")])
    with pytest.raises(SweepError, match="stage"):
        unique([work("a"), work("a", 1)])


def produce_counted(target: Path, barrier: multiprocessing.synchronize.Barrier) -> None:
    def make() -> None:
        if not target.exists():
            with (target.parent / "productions").open("a") as handle:
                handle.write("made\n")
            target.write_text("product")

    barrier.wait(timeout=120)
    produce(SharedWork("k", target, 0, "product", make))


def test_one_producer_per_target_among_concurrent_processes(tmp_path: Path) -> None:
    context = multiprocessing.get_context("fork")
    barrier = context.Barrier(4)
    processes = [
        context.Process(target=produce_counted, args=(tmp_path / "product", barrier))
        for _ in range(4)
    ]
    for process in processes:
        process.start()
    for process in processes:
        process.join(timeout=300)
        assert process.exitcode == 0
    assert (tmp_path / "productions").read_text() == "made\n"


def test_the_table_files_hold_the_rows(tmp_path: Path) -> None:
    out = tmp_path / "out"
    spec = SweepSpec(("square", "--root", str(tmp_path)), {"x": ("1", "2")})
    failing = SweepSpec(("square", "--root", str(tmp_path), "--fail"), {"x": ("1",)})
    run_sweep(spec, out, SerialBackend(), progress=False, commands=COMMANDS)
    run_sweep(failing, out, SerialBackend(), progress=False, commands=COMMANDS)
    (out / "rows" / "cut.json").write_text("{not json")  # a cut file is not a row
    rows = ResultStore(out).write_table(spec.cells() + failing.cells())
    assert [row["status"] for row in rows] == ["ok", "ok", "error"]
    parquet = pq.read_table(out / "results.parquet").to_pylist()
    with (out / "results.csv").open() as handle:
        text = list(csv.DictReader(handle))
    assert [r["cell"] for r in parquet] == [r["cell"] for r in text] == [r["cell"] for r in rows]
    assert parquet[2]["square"] is None and text[2]["square"] == ""
    assert [r["square"] for r in parquet[:2]] == [1, 4]
    assert [float(r["nested.half"]) for r in text[:2]] == [0.5, 1.0]
    assert [r["error"] for r in parquet] == [r["error"] for r in rows]
    assert math.isclose(parquet[1]["wall_s"], rows[1]["wall_s"])


def test_an_unknown_command_is_named(tmp_path: Path) -> None:
    spec = SweepSpec(("cube", "--x", "1"), {"x": ("1",)})
    with pytest.raises(SweepError, match="'cube --x' is not a command that can be swept"):
        plan_sweep(spec, ResultStore(tmp_path), commands=COMMANDS)


def test_ctrl_c_while_a_row_is_written_stops_the_sweep_after_the_row_and_table(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    write_table = ResultStore.write_table
    signalled: list[int] = []

    def ctrl_c_then_write(self: ResultStore, cells: list[Cell]) -> list[Row]:
        if not signalled:  # Ctrl-C as the first table starts (pyarrow may still be importing)
            signalled.append(os.getpid())
            os.kill(os.getpid(), signal.SIGINT)
        return write_table(self, cells)

    monkeypatch.setattr(ResultStore, "write_table", ctrl_c_then_write)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # as a fresh process
    try:
        outcome = sweep(tmp_path, {"x": ("1", "2", "3")})
    finally:
        signal.signal(signal.SIGINT, previous)
    assert outcome.interrupted and outcome.ran == 1 and signalled
    assert [row["square"] for row in outcome.rows] == [1]
    assert pq.read_table(tmp_path / "out" / "results.parquet").column("square").to_pylist() == [1]
    assert log(tmp_path) == ["cell 1"]  # the sweep stopped before the next cell
