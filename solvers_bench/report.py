"""Summaries, the markdown report, the JSON entries and the plot of a benchmark run.

JSON: one entry per case and contender with the issue's keys ``case``,
``contender``, ``p50_us``, ``p95_us``, ``max_us``, ``solver_us``,
``success_rate``, ``objective_rel_error`` (the largest over the steps), plus
``family``, ``settings``, ``steps``, ``shgm_us`` (shifted geometric mean,
:func:`solvers_bench.metrics.shifted_geometric_mean`), ``iterations``
(median), the overheads below, ``ratio_to_fastest`` (p50 over the lowest p50
among the case's contenders with success rate 1, or among all when none
has), residuals, ``setup_ms`` and the case's ``scale`` (horizon or data
length).

Two overheads, each the median over the steps of the step time minus an
inner time, and that over the inner time's median:

* over the solver's reported time (``solver_us``: the median of what the
  solver reports for its solve, e.g. DAQP's ``solve_time``):
  ``overhead_us`` and ``overhead_ratio``. Everything that is not the
  solver's own algorithm: the framework's Python (parameter checks, the
  parameter-map product, result objects) *and* the solver library's update
  call and its Python interface;
* over the solver call (``solver_call_us``: the median wall time of the
  solver library's own update and solve calls, measured around them by the
  hybrid_deepc backend, e.g. ``daqp.Model.update`` + ``daqp.Model.solve``;
  NaN for the usual ways, which are not measured): ``call_overhead_us`` and
  ``call_overhead_ratio``. The framework's own cost alone: what a hand-written
  loop calling the same library directly would also pay is left out.

The anchors (``hand:daqp``, ``hand:osqp``, :mod:`solvers_bench.contenders.hand`)
add ``anchors`` (the contender they measure), ``anchor_ratio`` (its p50 over
the anchor's, same interleaved run), ``anchor_readout_diff`` and
``anchor_x_diff`` (the largest absolute difference of the read-out signal and
of the whole decision vector over the steps both solved).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_deepc.io import atomic_write
from hybrid_deepc.timing import percentiles
from solvers_bench.metrics import shifted_geometric_mean
from solvers_bench.runner import Case

#: Goals of the issue on the DAPC sequential case.
SPEEDUP_GOAL = 30.0
OBJECTIVE_GOAL = 1e-4
OVERHEAD_GOAL = 0.30


def summarise(rows: Sequence[dict[str, Any]], cases: Sequence[Case]) -> list[dict[str, Any]]:
    """JSON entries of result rows (see the module docstring)."""
    scale = {case.name: case.scale for case in cases}
    entries = []
    for row in rows:
        wall = row["wall_s"]
        solver_us, overhead_us = _overhead(wall, row["solver_s"])
        call_us, call_overhead_us = _overhead(wall, row["call_s"])
        latency = percentiles(np.asarray(wall) * 1e6)
        entries.append(
            {
                "case": row["case"],
                "contender": row["contender"],
                "p50_us": latency["p50"],
                "p95_us": latency["p95"],
                "max_us": latency["max"],
                "solver_us": solver_us,
                "success_rate": row["success_rate"],
                "objective_rel_error": row["objective_rel_error"],
                "objective_rel_error_p50": row["objective_rel_error_p50"],
                "primal_residual": row["primal_residual"],
                "dual_residual": row["dual_residual"],
                "duality_gap": row["duality_gap"],
                "shgm_us": shifted_geometric_mean(wall, row["success"]) * 1e6,
                "iterations": row["iterations"],
                "overhead_us": overhead_us,
                "overhead_ratio": overhead_us / solver_us if solver_us > 0 else math.nan,
                "solver_call_us": call_us,
                "call_overhead_us": call_overhead_us,
                "call_overhead_ratio": call_overhead_us / call_us if call_us > 0 else math.nan,
                "claimed_rate": row["claimed_rate"],
                "steps": row["steps"],
                "setup_ms": row["setup_ms"],
                "family": row["family"],
                "settings": row["settings"],
                "scale": scale.get(row["case"]),
                **{key: value for key, value in row.items() if key.startswith("anchor")},
            }
        )
    for case in cases:
        members = [entry for entry in entries if entry["case"] == case.name]
        good = [entry["p50_us"] for entry in members if entry["success_rate"] == 1.0]
        fastest = min(good or [entry["p50_us"] for entry in members], default=math.nan)
        for entry in members:
            entry["ratio_to_fastest"] = entry["p50_us"] / fastest
    return entries


def _overhead(wall: np.ndarray, inner: np.ndarray) -> tuple[float, float]:
    """Median inner time and median of step minus inner time (us), NaN where never measured."""
    measured = np.isfinite(inner)
    if not measured.any():
        return math.nan, math.nan
    return (
        float(np.median(inner[measured])) * 1e6,
        float(np.median((wall - inner)[measured])) * 1e6,
    )


def _percent(ratio: float) -> str:
    return "n/a" if not math.isfinite(ratio) else f"{100 * ratio:.0f}%"


def _number(value: float, digits: int = 0) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _error(value: float) -> str:
    return "n/a" if not math.isfinite(value) else f"{value:.1e}"


def case_table(case: Case, entries: Sequence[dict[str, Any]]) -> str:
    """Markdown table of one case."""
    facts = ", ".join(f"{key} {value}" for key, value in case.extra.items())
    lines = [
        f"### {case.name}",
        "",
        case.description,
        "",
        f"({facts})",
        "",
        "| contender | p50 (us) | p95 (us) | max (us) | shgm (us) | solver p50 (us) "
        "| overhead / solver | solver call p50 (us) | overhead / call | iters | success "
        "| objective error (max) | p50 / fastest | steps |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for entry in sorted(entries, key=lambda entry: entry["p50_us"]):
        lines.append(
            f"| {entry['contender']} | {_number(entry['p50_us'])} | {_number(entry['p95_us'])} "
            f"| {_number(entry['max_us'])} | {_number(entry['shgm_us'])} "
            f"| {_number(entry['solver_us'], 1)} | {_percent(entry['overhead_ratio'])} "
            f"| {_number(entry['solver_call_us'], 1)} | {_percent(entry['call_overhead_ratio'])} "
            f"| {_number(entry['iterations'])} | {entry['success_rate']:.3f} "
            f"| {_error(entry['objective_rel_error'])} | {entry['ratio_to_fastest']:.1f} "
            f"| {entry['steps']} |"
        )
    return "\n".join(lines)


def scaling_table(group: str, entries: Sequence[dict[str, Any]], cases: Sequence[Case]) -> str:
    """Markdown table of a scaling group: per-step p50 (us) per contender and scale."""
    members = [case for case in cases if case.group == group]
    scales = sorted({case.scale for case in members if case.scale is not None})
    names = list(
        dict.fromkeys(e["contender"] for e in entries if e["case"] in {c.name for c in members})
    )
    header = " | ".join(f"{scale:g}" for scale in scales)
    lines = [
        f"### {group} scaling: per-step p50 (us)",
        "",
        f"| contender | {header} | growth last / first (scale ratio {scales[-1] / scales[0]:g}) |",
        "|---" * (len(scales) + 2) + "|",
    ]
    for name in names:
        by_scale = {
            e["scale"]: e["p50_us"]
            for e in entries
            if e["contender"] == name and e["case"] in {c.name for c in members}
        }
        values = [by_scale.get(scale, math.nan) for scale in scales]
        growth = values[-1] / values[0]
        cells = " | ".join(_number(value) for value in values)
        lines.append(f"| {name} | {cells} | {_number(growth, 1)} |")
    extra = [case for case in members if case.extra.get("fit_s") is not None]
    if extra:
        fits = " | ".join(_number(case.extra["fit_s"] * 1e3, 1) for case in extra)
        lines.append(
            f"| DataTransitionMatrix.fit (ms) | {fits} | "
            f"{_number(extra[-1].extra['fit_s'] / extra[0].extra['fit_s'], 1)} |"
        )
    return "\n".join(lines)


def goals(entries: Sequence[dict[str, Any]]) -> list[str]:
    """The issue's goals on the ``dapc`` case and the horizon scaling, checked."""
    dapc = [entry for entry in entries if entry["case"] == "dapc"]
    if not dapc:
        return []
    accurate = [
        e
        for e in dapc
        if e["family"] == "hybrid_deepc"
        and e["success_rate"] == 1.0
        and e["objective_rel_error"] < OBJECTIVE_GOAL
    ]
    if not accurate:
        return ["- no hybrid_deepc contender reached success 1.0 and objective error < 1e-4"]
    best = min(accurate, key=lambda e: e["p50_us"])
    lines = [
        f"- best hybrid_deepc contender: {best['contender']}, p50 {best['p50_us']:.0f} us, "
        f"success {best['success_rate']:.3f}, objective error {best['objective_rel_error']:.1e}"
    ]
    for prefix, label in (("cvxpy:", "CVXPY"), ("casadi:", "CasADi + OSQP")):
        rivals = [e for e in dapc if e["contender"].startswith(prefix)]
        for rival in sorted(rivals, key=lambda e: e["p50_us"]):
            ratio = rival["p50_us"] / best["p50_us"]
            verdict = "met" if ratio >= SPEEDUP_GOAL else "NOT met"
            lines.append(
                f"- vs {label} ({rival['contender']}, success {rival['success_rate']:.3f}): "
                f"{ratio:.0f}x lower p50 (goal {SPEEDUP_GOAL:.0f}x: {verdict})"
            )
    for entry in sorted(
        (e for e in dapc if e["family"] == "hybrid_deepc"), key=lambda e: e["p50_us"]
    ):
        ratio = entry["overhead_ratio"]
        verdict = "met" if ratio <= OVERHEAD_GOAL else "NOT met"
        lines.append(
            f"- framework overhead of {entry['contender']}: {entry['overhead_us']:.0f} us over "
            f"{entry['solver_us']:.1f} us solver time = {100 * ratio:.0f}% (goal 30%: {verdict}); "
            f"{entry['call_overhead_us']:.0f} us over the {entry['solver_call_us']:.1f} us "
            f"solver call = {_percent(entry['call_overhead_ratio'])}"
        )
    horizon = [e for e in entries if e["case"].startswith("dapc-horizon-")]
    for name in dict.fromkeys(e["contender"] for e in horizon):
        points = sorted((e["scale"], e["p50_us"]) for e in horizon if e["contender"] == name)
        if len(points) >= 2:
            (n0, t0), (n1, t1) = points[0], points[-1]
            slope = math.log(t1 / t0) / math.log(n1 / n0)
            verdict = "met" if slope <= 1.0 else "NOT met"
            lines.append(
                f"- horizon {n0:g} -> {n1:g}, {name}: p50 x{t1 / t0:.1f} for x{n1 / n0:g} "
                f"(log-log slope {slope:.2f}; no worse than linear: {verdict})"
            )
    return lines


#: Largest p50 of a hybrid_deepc contender over its hand-written anchor's (same run).
ANCHOR_GOALS = {"hand:daqp": 1.5, "hand:osqp": 1.1}


def anchor_lines(entries: Sequence[dict[str, Any]]) -> list[str]:
    """Each anchor's ratio and answer differences, against its goal, in every case."""
    lines = []
    for entry in entries:
        if "anchor_ratio" not in entry:
            continue
        goal = ANCHOR_GOALS.get(entry["contender"], math.nan)
        verdict = "met" if entry["anchor_ratio"] <= goal else "NOT met"
        lines.append(
            f"- {entry['case']}: {entry['anchors']} p50 / {entry['contender']} p50 = "
            f"{entry['anchor_ratio']:.2f} (goal {goal:g}: {verdict}); answers: read-out "
            f"differs by at most {entry['anchor_readout_diff']:.1e}, x by "
            f"{entry['anchor_x_diff']:.1e} over {entry['anchor_compared']} steps"
        )
    return lines


def markdown(cases: Sequence[Case], entries: Sequence[dict[str, Any]], header: str) -> str:
    """The whole report: goals, one table per case, scaling tables."""
    parts = [header, "", "## Goals (PogoX DAPC sequential case)", "", *goals(entries), ""]
    anchors = anchor_lines(entries)
    if anchors:
        parts += ["## Against hand-written loops (interleaved in the same run)", "", *anchors, ""]
    groups = list(dict.fromkeys(case.group for case in cases if case.group))
    for group in groups:
        parts += [scaling_table(group, entries, cases), ""]
    for case in cases:
        parts += [case_table(case, [e for e in entries if e["case"] == case.name]), ""]
    return "\n".join(parts)


def plot(cases: Sequence[Case], rows: Sequence[dict[str, Any]], path: Path) -> None:
    """Latency distributions per contender (one panel per case) and the scaling curves."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    single = [case for case in cases if not case.group]
    groups = list(dict.fromkeys(case.group for case in cases if case.group))
    panels = len(single) + len(groups)
    columns = min(panels, 2)
    lines = math.ceil(panels / columns)
    figure, axes = plt.subplots(lines, columns, figsize=(7 * columns, 4.5 * lines), squeeze=False)
    flat = list(axes.ravel())
    for axis, case in zip(flat, single, strict=False):
        timed = sorted(
            (row for row in rows if row["case"] == case.name),
            key=lambda row: float(np.median(row["wall_s"])),
        )
        axis.boxplot(
            [row["wall_s"] * 1e6 for row in timed],
            whis=(5, 95),
            showfliers=True,
            flierprops={"markersize": 2},
        )
        axis.set_xticks(
            range(1, len(timed) + 1),
            [row["contender"] for row in timed],
            rotation=35,
            ha="right",
            fontsize=7,
        )
        axis.set_yscale("log")
        axis.set_ylabel("step time (us), whiskers p5-p95")
        axis.set_title(case.name)
    for axis, group in zip(flat[len(single) :], groups, strict=False):
        members = [case for case in cases if case.group == group]
        names = {case.name: case.scale for case in members if case.scale is not None}
        contenders = dict.fromkeys(row["contender"] for row in rows if row["case"] in names)
        for name in contenders:
            points = sorted(
                (names[row["case"]], float(np.median(row["wall_s"])) * 1e6)
                for row in rows
                if row["contender"] == name and row["case"] in names
            )
            axis.loglog(*zip(*points, strict=True), "o-", label=name)
        scales = np.array(sorted(names.values()))
        axis.set_xlabel(group)
        axis.set_ylabel("per-step p50 (us)")
        axis.set_title(f"{group} scaling")
        fits = [case.extra["fit_s"] for case in members if "fit_s" in case.extra]
        if fits:
            twin = axis.twinx()
            twin.loglog(scales, fits, "k--", label="fit time (s)")
            twin.set_ylabel("DataTransitionMatrix.fit (s)")
            twin.legend(loc="lower right", fontsize=7)
        axis.legend(fontsize=7)
    for axis in flat[panels:]:
        axis.set_visible(False)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def write_outputs(
    out: Path,
    cases: Sequence[Case],
    rows: Sequence[dict[str, Any]],
    header: str,
    extra_entries: Sequence[dict[str, Any]] = (),
    extra_markdown: Callable[[list[dict[str, Any]]], str] | None = None,
) -> tuple[list[dict[str, Any]], str]:
    """Save ``bench.json``, ``bench.md`` and ``bench.png`` in ``out``; the entries and text.

    ``extra_entries`` (measurements that are no contender case, such as
    ``adapt``) join the JSON entries and, through ``extra_markdown``, the report.
    """
    entries = summarise(rows, cases) if cases else []
    text = markdown(cases, entries, header) if cases else header
    if extra_entries and extra_markdown is not None:
        text += "\n\n" + extra_markdown(list(extra_entries))
    entries = [*entries, *extra_entries]
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "bench.json", json.dumps(entries, indent=2))
    atomic_write(out / "bench.md", text + "\n")
    if cases:
        plot(cases, rows, out / "bench.png")
    return entries, text
