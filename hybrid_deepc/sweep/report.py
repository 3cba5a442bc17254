"""``hybrid-deepc sweep report DIR``: grouped medians and ratios of a sweep's table.

For each metric, the ``ok`` rows are grouped by the values of one axis
(``--by``, default the sweep's first axis) pooled over the other axes; a group
gives its row count, its median and the ratio of its median to the baseline
group's (``--baseline``, default the axis's first value). With a second axis
(``--against``, default the next axis) the medians of every (by, against)
pair are a heatmap. Plots are drawn by :mod:`hybrid_deepc.sweep.plots`.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from hybrid_deepc.errors import SweepError
from hybrid_deepc.sweep.store import LEADING, ResultStore, Row, is_number, read_table


@dataclass(frozen=True)
class Group:
    """One value of the grouping axis and the metric's values in its rows."""

    value: object
    values: tuple[float, ...]

    @property
    def median(self) -> float:
        """Median of the finite values (NaN when there are none)."""
        return statistics.median(self.values) if self.values else math.nan


def metric_values(rows: Sequence[Row], metric: str) -> list[float]:
    """The finite numbers of column ``metric`` (NaN, nulls and text left out)."""
    return [float(row[metric]) for row in rows if is_number(row.get(metric))]


def groups(rows: Sequence[Row], axis: str, metric: str) -> list[Group]:
    """The rows grouped by ``axis`` (in order of first appearance), values of ``metric``."""
    values: list[object] = []
    for row in rows:
        if row.get(axis) not in values:
            values.append(row.get(axis))
    return [
        Group(value, tuple(metric_values([r for r in rows if r.get(axis) == value], metric)))
        for value in values
    ]


def ratio(median: float, baseline: float) -> float:
    """``median / baseline`` (NaN when the baseline is 0 or not finite)."""
    if not math.isfinite(baseline) or baseline == 0.0:
        return math.nan
    return median / baseline


def default_metrics(rows: Sequence[Row], axes: Sequence[str]) -> list[str]:
    """The columns worth a report: ``wall_s`` and every top-level numeric metric that varies."""
    metrics = ["wall_s"]
    for row in rows:
        for key, value in row.items():
            if key in metrics or key in LEADING or key in axes or "." in key:
                continue
            if is_number(value) and len(set(metric_values(rows, key))) > 1:
                metrics.append(key)
    return metrics


def _format(value: float) -> str:
    return "n/a" if not math.isfinite(value) else f"{value:.4g}"


def metric_table(rows: Sequence[Row], axis: str, metric: str, baseline: object) -> str:
    """Markdown table of one metric grouped by ``axis``: n, median, ratio to ``baseline``."""
    found = groups(rows, axis, metric)
    reference = next((g.median for g in found if g.value == baseline), math.nan)
    lines = [
        f"{metric} by {axis} (median; ratio to {axis}={baseline})",
        f"| {axis} | n | median | ratio |",
        "|---|---|---|---|",
    ]
    for group in found:
        median = group.median
        lines.append(
            f"| {group.value} | {len(group.values)} | {_format(median)} "
            f"| {_format(ratio(median, reference))} |"
        )
    return "\n".join(lines)


@dataclass(frozen=True)
class Report:
    """What :func:`make_report` wrote: the text and the plot files."""

    text: str
    plots: list[Path]


def make_report(
    out: str | Path,
    metrics: Sequence[str] = (),
    by: str | None = None,
    against: str | None = None,
    baseline: str | None = None,
    plots: bool = True,
) -> Report:
    """The report of the results folder ``out``; ``report.md`` and the PNGs go to ``out/report``.

    Raises
    ------
    SweepError
        If ``out`` holds no results, no row is ok, or an axis or metric is unknown.
    """
    out = Path(out)
    spec = ResultStore(out).read_spec()
    axes = list(spec["axes"])
    table = read_table(out)
    rows = [row for row in table if row.get("status") == "ok"]
    if not rows:
        raise SweepError(f"{out}: no finished cell to report ({len(table)} error rows)")
    if not axes:
        raise SweepError(f"{out}: the sweep has no axes to group by")
    by = by or axes[0]
    if by not in axes:
        raise SweepError(f"--by {by!r} is not an axis of the sweep (axes: {', '.join(axes)})")
    others = [axis for axis in axes if axis != by]
    against = against if against is not None else (others[0] if others else None)
    if against is not None and against not in others:
        raise SweepError(f"--against {against!r} is not another axis (axes: {', '.join(axes)})")
    chosen = list(metrics) or default_metrics(rows, axes)
    unknown = [m for m in chosen if not metric_values(rows, m)]
    if unknown:
        raise SweepError(f"no numbers in column(s) {', '.join(unknown)} of {out}")
    base = baseline if baseline is not None else rows[0][by]
    base = next((row[by] for row in rows if str(row[by]) == str(base)), base)
    header = (
        f"sweep {' '.join(spec['command'])}: {len(table)} rows, {len(rows)} ok, "
        f"{len(table) - len(rows)} errors"
    )
    text = "\n\n".join([header, *(metric_table(rows, by, m, base) for m in chosen)])
    folder = out / "report"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "report.md").write_text(text + "\n")
    written: list[Path] = []
    if plots:
        from hybrid_deepc.sweep.plots import box_plot, heatmap

        for metric in chosen:
            written.append(box_plot(rows, by, metric, folder / f"{metric}_box.png"))
            if against is not None:
                written.append(heatmap(rows, by, against, metric, folder / f"{metric}_heatmap.png"))
    return Report(text, written)
