"""Plots of closed-loop runs: tracking against the plan, ground-force predictions."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from problems.pogox.control.loop import RunResult
from problems.pogox.control.metrics import FORCE_LOOKAHEAD
from problems.pogox.control.reference import PLAN_LABELS
from problems.pogox.plotting import pyplot
from problems.pogox.types import TrackedHop

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def run_label(result: RunResult) -> str:
    """The run's controller and the plan it tracked, e.g. ``"sd-mpc on the DAMP plan"``."""
    plan = str(result.metrics["plan"])
    return f"{result.controller} on the {PLAN_LABELS.get(plan, plan)} plan"


def plot_tracking(results: list[RunResult], references: dict[str, TrackedHop], path: Path) -> None:
    """Save :func:`tracking_figure` of these runs to ``path`` (PNG)."""
    plt = pyplot()
    figure = tracking_figure(results, references)
    figure.savefig(path, dpi=120)
    plt.close(figure)


def tracking_figure(results: list[RunResult], references: dict[str, TrackedHop]) -> Figure:
    """Height, velocity and contact sequence against the plans (thesis Figure 3.4).

    Each run's curves are labelled with its controller and the plan it tracked
    (its ``"plan"`` metric, a key of ``references``); each plan the runs
    tracked is drawn once, dashed or dotted, with its planned ground phase,
    and each run's height error is to its own plan. A run that re-planned
    (:attr:`RunResult.plans <problems.pogox.control.loop.RunResult.plans>`)
    draws each plan from the apex it was taken at, the re-plans marked by
    vertical lines. Four panels: height (m), velocity (m/s), height error
    (mm), contact.
    """
    plt = pyplot()
    figure, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    plans = list(dict.fromkeys(str(r.metrics["plan"]) for r in results))
    for index, plan in enumerate(plans):
        run = next(r for r in results if r.metrics["plan"] == plan)
        s = run.samples
        time_s = s["time"].astype(float)
        style = {"color": str(0.45 * index), "ls": ("--", ":")[index % 2], "lw": 1.2}
        label = f"{PLAN_LABELS.get(plan, plan)} plan"
        axes[0].plot(time_s, s["z_ref"].astype(float), label=label, **style)
        axes[1].plot(time_s, s["zdot_ref"].astype(float), label=label, **style)
        spans = [(0.0, references[plan]), *run.plans[1:]]
        planned = planned_ground_phase(time_s, s["cycle_time"].astype(float), spans)
        for number, (start, _) in enumerate(spans[1:]):
            for axis in axes:
                axis.axvline(
                    start,
                    color=style["color"],
                    ls="-.",
                    lw=0.8,
                    label=f"{label}: re-planned" if number == 0 and axis is axes[0] else None,
                )
        axes[3].fill_between(
            time_s,
            0,
            planned.astype(float) * (1 - 0.1 * index),
            step="post",
            color=str(0.85 - 0.1 * index),
            alpha=0.7,
            label=f"{label}: ground phase",
        )
    for offset, result in enumerate(results):
        s = result.samples
        t = s["time"].astype(float)
        label = run_label(result)
        axes[0].plot(t, s["z"].astype(float), lw=1, label=label)
        axes[1].plot(t, s["zdot"].astype(float), lw=1, label=label)
        axes[2].plot(t, 1e3 * (s["z"].astype(float) - s["z_ref"].astype(float)), lw=1, label=label)
        axes[3].step(
            t,
            s["contact"].astype(float) * (1 - 0.1 * offset),
            where="post",
            lw=1,
            label=f"{label}: contact",
        )

    axes[0].set_ylabel("height z (m)")
    axes[1].set_ylabel("velocity (m/s)")
    axes[2].set_ylabel("height error to its plan (mm)")
    axes[3].set_ylabel("contact")
    axes[3].set_xlabel("time (s)")
    for axis in axes:
        axis.legend(loc="upper right", fontsize=7)
    figure.tight_layout()
    return figure


def planned_ground_phase(
    time_s: np.ndarray, cycle_time: np.ndarray, spans: Sequence[tuple[float, TrackedHop]]
) -> np.ndarray:
    """Where the plan tracked at each logged step is in its ground phase.

    Parameters
    ----------
    time_s, cycle_time : numpy.ndarray, shape (steps,)
        The log's plant time and time in the hop cycle (s).
    spans : sequence of (float, TrackedHop)
        Each plan and the time from which it was tracked, in order, the first from
        the start (:attr:`RunResult.plans <problems.pogox.control.loop.RunResult.plans>`).

    Returns
    -------
    numpy.ndarray of bool, shape (steps,)
    """
    starts = np.array([start for start, _ in spans])
    which = np.maximum(np.searchsorted(starts, time_s, side="right") - 1, 0)
    touchdown = np.array([hop.touchdown_time for _, hop in spans])[which]
    liftoff = np.array([hop.liftoff_time for _, hop in spans])[which]
    return (cycle_time >= touchdown) & (cycle_time < liftoff)


def plot_force_predictions(results: list[RunResult], path: Path) -> bool:
    """The leg force of one stance and its prediction :data:`FORCE_LOOKAHEAD` steps ahead.

    One panel per model-based controller (those with a ``force_predicted``
    column that is not all NaN), around the middle stance of its run: the true
    leg force and what the controller's ground model had predicted for each
    step ten steps (50 ms) before. Returns False, writing nothing, when no
    result has a prediction (``pd`` alone).
    """
    plt = pyplot()
    predicting = [
        r for r in results if np.isfinite(r.samples["force_predicted"].astype(float)).any()
    ]
    if not predicting:
        return False
    figure, axes = plt.subplots(1, len(predicting), figsize=(5 * len(predicting), 3.6), sharey=True)
    for axis, result in zip(np.atleast_1d(axes), predicting, strict=True):
        s = result.samples
        contact = s["contact"].astype(int)
        touchdowns = np.flatnonzero(np.diff(contact) == 1) + 1
        liftoffs = np.flatnonzero(np.diff(contact) == -1) + 1
        first = touchdowns[len(touchdowns) // 2]
        last = liftoffs[liftoffs > first][0] if (liftoffs > first).any() else contact.size
        window = slice(max(first - 6, 0), min(last + 6, contact.size))
        t = 1e3 * (s["time"][window].astype(float) - float(s["time"][first]))
        axis.plot(t, s["force_true"][window].astype(float), "k-", lw=1.2, label="true")
        axis.plot(
            t,
            s["force_predicted"][window].astype(float),
            "o--",
            ms=3,
            lw=1,
            label=f"predicted {FORCE_LOOKAHEAD} steps before",
        )
        rmse = result.metrics.get("ground_force_prediction_rmse_n", float("nan"))
        axis.set_title(f"{result.controller}: horizon RMSE {rmse:.2f} N", fontsize=10)
        axis.set_xlabel("time from touchdown (ms)")
        axis.legend(fontsize=8)
    np.atleast_1d(axes)[0].set_ylabel("leg force on the body (N)")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return True


def plot_step_times(results: list[RunResult], period_ms: float, path: Path) -> None:
    """Histogram of the controller step times of each run, with the control period marked."""
    plt = pyplot()
    figure, axis = plt.subplots(figsize=(8, 4))
    longest = max(float(result.step_ms.max()) for result in results)
    edges = np.geomspace(1e-3, max(longest, period_ms) * 1.1, 120)
    for result in results:
        axis.hist(result.step_ms, bins=edges, histtype="step", label=result.controller)
    axis.axvline(period_ms, color="k", ls="--", lw=1, label=f"control period {period_ms:g} ms")
    axis.set(xscale="log", yscale="log", xlabel="step time (ms)", ylabel="steps")
    axis.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
