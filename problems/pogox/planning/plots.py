"""Plots of a planning result: both plans with their open-loop replays, and ``J(N2)``."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from problems.pogox.plotting import pyplot

if TYPE_CHECKING:
    from problems.pogox.planning.pipeline import PlanningResult


def plot_trajectories(path: Path, result: PlanningResult) -> None:
    """Save both plans and their open-loop replays: z, u and F over one hop (PNG)."""
    plt = pyplot()
    figure, axes = plt.subplots(3, 1, figsize=(10, 8.5), sharex=True)
    variants = (
        ("DAMP (data-augmented)", result.damp, "tab:red"),
        ("spring-damper", result.spring_damper, "tab:green"),
    )
    for label, variant, color in variants:
        plan, replay = variant.plan, variant.replay
        fine = np.linspace(0.0, plan.period, 600)
        reference = plan.reference_at(fine)
        fine[-1] = plan.period
        n2 = plan.n_ground
        axes[0].plot(fine, reference.z, color=color, lw=1.8, label=f"{label} plan, N2 = {n2}")
        axes[0].plot(
            replay.time,
            replay.z,
            ":",
            color=color,
            lw=1.5,
            label=f"{label} open loop: apex error {replay.apex_error:+.3f} m",
        )
        axes[1].plot(fine, reference.u, color=color, lw=1.5, label=f"{label} plan")
        axes[1].step(replay.time, replay.thrust, ":", where="post", color=color, lw=1)
        axes[2].plot(plan.t[plan.ground], plan.F[plan.ground], "o-", color=color, ms=3, lw=1.2)
        axes[2].plot(replay.time, replay.force, ":", color=color, lw=1.2)
        for axis in axes:
            axis.axvspan(plan.touchdown_time, plan.liftoff_time, color=color, alpha=0.07)
    axes[0].axhline(result.apex, color="k", lw=0.6)
    axes[0].set_ylabel("z (m)")
    axes[0].legend(fontsize=8, loc="upper center")
    axes[1].set_ylabel("thrust u (N)")
    axes[1].legend(fontsize=8)
    axes[2].set_ylabel("leg force F (N)")
    axes[2].set_xlabel("time since the apex (s)")
    axes[2].set_xlim(0, max(result.damp.plan.period, result.spring_damper.plan.period) * 1.05)
    axes[0].set_title(
        f"{result.terrain}: planned hops to {result.apex} m (solid), their thrust replayed open "
        "loop in MuJoCo (dotted)\nshading: planned ground phases",
        fontsize=10,
    )
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def plot_costs(path: Path, result: PlanningResult) -> None:
    """Save ``J(N2)`` at the evaluated points of both searches (PNG, log scale)."""
    plt = pyplot()
    figure, axis = plt.subplots(figsize=(9, 5))
    if result.damp.exhaustive is not None:
        points = [e for e in result.damp.exhaustive.evaluations if e.feasible]
        axis.plot(
            [e.n2 for e in points],
            [e.cost for e in points],
            "-",
            color="tab:red",
            lw=0.8,
            alpha=0.5,
            label="DAMP, every N2",
        )
    for label, variant, color in (
        ("DAMP BO", result.damp, "tab:red"),
        ("spring-damper BO", result.spring_damper, "tab:green"),
    ):
        evaluations = variant.search.evaluations
        feasible = [e for e in evaluations if e.feasible]
        axis.plot(
            [e.n2 for e in feasible],
            [e.cost for e in feasible],
            "o",
            color=color,
            label=f"{label}: best N2 = {variant.plan.n_ground}",
        )
        for order, e in enumerate(evaluations, start=1):
            if e.feasible:
                axis.annotate(str(order), (e.n2, e.cost), fontsize=7, color=color)
        infeasible = [e.n2 for e in evaluations if not e.feasible]
        if infeasible:
            top = max((e.cost for e in feasible), default=1.0)
            axis.plot(infeasible, [top] * len(infeasible), "x", color=color, label="infeasible")
    axis.set_yscale("log")
    axis.set_xlabel("N2 (ground samples)")
    axis.set_ylabel("J(N2) = sum u^2 (N^2)")
    low, high = result.n2_range
    axis.set_title(
        f"{result.terrain}, apex {result.apex} m: J(N2) over {low}:{high}\n(data support: "
        f"{result.n2_support} samples; numbers give the BO order)",
        fontsize=10,
    )
    axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
