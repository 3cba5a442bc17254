"""The tracking plot names the plan each run tracks and draws each plan it was tracking."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from problems.pogox.control.loop import RunResult
from problems.pogox.control.plots import (
    planned_ground_phase,
    plot_tracking,
    run_label,
    tracking_figure,
)
from problems.pogox.plotting import pyplot

DT = 0.005


@dataclass(frozen=True)
class Hop:
    """A reference with the ground phase between ``touchdown_time`` and ``liftoff_time`` (s)."""

    period: float
    touchdown_time: float
    liftoff_time: float

    def state_at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Height 1 m and velocity 0 at every time (unused by the plot)."""
        return np.ones_like(times), np.zeros_like(times)

    def thrust_at(self, times: np.ndarray) -> np.ndarray:
        """No thrust (unused by the plot)."""
        return np.zeros_like(times)


def logged_run(path: Path, controller: str, plan: str, z_ref: np.ndarray) -> RunResult:
    """A run of ``controller`` on ``plan`` whose log holds ``z_ref`` and a 1 mm error."""
    steps = z_ref.size
    columns = {
        "time": DT * np.arange(steps),
        "cycle_time": DT * (np.arange(steps) % 40),
        "z": z_ref + 1e-3,
        "zdot": np.zeros(steps),
        "z_ref": z_ref,
        "zdot_ref": np.zeros(steps),
        "contact": ((np.arange(steps) % 40) >= 20).astype(int),
    }
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        writer.writerows(zip(*columns.values(), strict=True))
    return RunResult(controller, {"plan": plan}, path, np.zeros(steps))


def test_each_curve_names_its_plan_and_each_plan_is_drawn_once(tmp_path: Path) -> None:
    steps = 120
    damp_ref = 1.0 + 0.1 * np.sin(np.arange(steps) / 7)
    sd_ref = 1.0 + 0.2 * np.cos(np.arange(steps) / 5)
    runs = [
        logged_run(tmp_path / "a.csv", "dapc", "damp", damp_ref),
        logged_run(tmp_path / "b.csv", "sd-mpc", "spring-damper", sd_ref),
        logged_run(tmp_path / "c.csv", "sd-mpc", "damp", damp_ref),
    ]
    references = {"damp": Hop(0.2, 0.1, 0.15), "spring-damper": Hop(0.2, 0.09, 0.16)}
    assert [run_label(r) for r in runs] == [
        "dapc on the DAMP plan",
        "sd-mpc on the spring-damper plan",
        "sd-mpc on the DAMP plan",
    ]
    figure = tracking_figure(runs, references)
    height = figure.axes[0]
    lines = {line.get_label(): np.asarray(line.get_ydata()) for line in height.get_lines()}
    assert list(lines) == ["DAMP plan", "spring-damper plan", *map(run_label, runs)]
    np.testing.assert_array_equal(lines["DAMP plan"], damp_ref)
    np.testing.assert_array_equal(lines["spring-damper plan"], sd_ref)
    errors = [np.asarray(line.get_ydata()) for line in figure.axes[2].get_lines()]
    for error in errors:  # each run's error is to its own plan
        np.testing.assert_allclose(error, 1.0, rtol=1e-9)
    legend = [text.get_text() for text in figure.axes[3].get_legend().get_texts()]
    assert "DAMP plan: ground phase" in legend and "spring-damper plan: ground phase" in legend
    pyplot().close(figure)
    plot_tracking(runs[:1], {"damp": references["damp"]}, tmp_path / "one.png")
    assert (tmp_path / "one.png").stat().st_size > 0


def test_a_run_without_its_plan_named_is_refused_by_key(tmp_path: Path) -> None:
    run = logged_run(tmp_path / "a.csv", "dapc", "damp", np.ones(40))
    with pytest.raises(KeyError):
        tracking_figure([run], {"spring-damper": Hop(0.2, 0.1, 0.15)})


def test_a_run_that_re_planned_draws_each_plan_from_the_apex_it_was_taken_at(
    tmp_path: Path,
) -> None:
    first, second = Hop(0.2, 0.10, 0.15), Hop(0.2, 0.02, 0.08)
    run = logged_run(tmp_path / "a.csv", "dapc", "damp", np.ones(120))
    run = RunResult(
        run.controller, run.metrics, run.log_path, run.step_ms, ((0.0, first), (0.3, second))
    )
    s = run.samples
    time_s, cycle_time = s["time"].astype(float), s["cycle_time"].astype(float)
    planned = planned_ground_phase(time_s, cycle_time, run.plans)
    before, after = time_s < 0.3, time_s >= 0.3
    np.testing.assert_array_equal(
        planned[before], ((cycle_time >= 0.10) & (cycle_time < 0.15))[before]
    )
    np.testing.assert_array_equal(
        planned[after], ((cycle_time >= 0.02) & (cycle_time < 0.08))[after]
    )
    assert planned[after].any() and not np.array_equal(
        planned[after], ((cycle_time >= 0.10) & (cycle_time < 0.15))[after]
    )
    figure = tracking_figure([run], {"damp": first})
    marks = [
        line for line in figure.axes[0].get_lines() if line.get_label() == "DAMP plan: re-planned"
    ]
    assert len(marks) == 1 and list(marks[0].get_xdata()) == [0.3, 0.3]
    band = figure.axes[3].collections[0].get_paths()[0].vertices
    top = band[band[:, 1] > 0.5, 0]  # the band's upper edge: where the plan is on the ground
    assert (top >= 0.3).any() and (top < 0.3).any()
    pyplot().close(figure)
