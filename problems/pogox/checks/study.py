"""The evidence table: the data-augmented pipeline against the conventional one, hop by hop.

One *cell* is a terrain, an apex and a sensor-noise seed. In a cell three
closed loops run (``pogox run`` with ``--noise --seed SEED`` and every other
option at its default, the MHE estimator): the data-augmented pipeline
(the DAMP plan tracked by dapc), the conventional pipeline (the
spring-damper plan tracked by sd-mpc) and sd-mpc on the DAMP plan, so that
dapc and sd-mpc are also compared on the same plan. :func:`study_cell` is a
plain function of the cell, for a sweep engine to call.

Each run is cut into hops at the wraps of its plan clock (the first hop,
from rest, is left out). Per hop: the squared height errors (stance and
flight), the squared errors of the leg force the MPC had predicted
``lookahead`` steps before a contact step (the log's ``force_predicted``),
the apex error, the touchdown timing error and the thrust effort
``sum u^2 dt`` (N^2 s). Ratios (dapc's side over the baseline's) of the RMS
errors pooled over hops, and of the mean effort, come with 95 % percentile
bootstrap intervals that resample the hops of each side independently.

Comparisons (:data:`COMPARISONS`): ``pipeline`` (DAMP + dapc over
spring-damper plan + sd-mpc) and ``same-plan`` (dapc over sd-mpc, both on the
DAMP plan).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: (comparison, the data-augmented run, the baseline run); runs are (plan, controller).
COMPARISONS = (
    ("pipeline", ("damp", "dapc"), ("spring-damper", "sd-mpc")),
    ("same-plan", ("damp", "dapc"), ("damp", "sd-mpc")),
)
#: The runs of a cell.
RUNS = (("damp", "dapc"), ("spring-damper", "sd-mpc"), ("damp", "sd-mpc"))
#: Metrics of a hop: RMS metrics pool squared errors, the others are means.
RMS_METRICS = ("height", "height_stance", "height_flight", "force_prediction")
MEAN_METRICS = ("apex_error", "touchdown_error", "thrust_effort")


@dataclass(frozen=True)
class Hops:
    """Per-hop sums of one run.

    Attributes
    ----------
    squares, counts : dict of str to numpy.ndarray, shape (H,)
        Per RMS metric: sum of squared errors and the number of samples in each hop.
    values : dict of str to numpy.ndarray, shape (H,)
        Per mean metric: the hop's value (m, s, N^2 s).
    """

    squares: dict[str, np.ndarray]
    counts: dict[str, np.ndarray]
    values: dict[str, np.ndarray]

    @property
    def size(self) -> int:
        """Hops."""
        return int(next(iter(self.values.values())).size)


def split_hops(
    samples: dict[str, np.ndarray], apex: float, touchdown_time: float, dt: float
) -> Hops:
    """Per-hop sums of a run's log columns (the first hop, from rest, left out)."""
    cycle_time = samples["cycle_time"].astype(float)
    hop = np.r_[0, np.cumsum(np.diff(cycle_time) < 0)]
    contact = samples["contact"].astype(bool)
    error = samples["z"].astype(float) - samples["z_ref"].astype(float)
    force_error = samples["force_predicted"].astype(float) - samples["force_true"].astype(float)
    force_ok = contact & np.isfinite(force_error)
    squares: dict[str, list[float]] = {name: [] for name in RMS_METRICS}
    counts: dict[str, list[float]] = {name: [] for name in RMS_METRICS}
    values: dict[str, list[float]] = {name: [] for name in MEAN_METRICS}
    for k in range(1, int(hop[-1]) + 1):
        mask = hop == k
        if not contact[mask].any():
            continue
        for name, selected, e in (
            ("height", mask, error),
            ("height_stance", mask & contact, error),
            ("height_flight", mask & ~contact, error),
            ("force_prediction", mask & force_ok, force_error),
        ):
            squares[name].append(float(np.sum(e[selected] ** 2)))
            counts[name].append(float(np.count_nonzero(selected)))
        indices = np.flatnonzero(mask)
        first_contact = indices[np.argmax(contact[indices])]
        last_contact = indices[np.flatnonzero(contact[indices])[-1]]
        rising = samples["z"][last_contact : indices[-1] + 1].astype(float)
        values["apex_error"].append(abs(float(rising.max()) - apex))
        values["touchdown_error"].append(abs(float(cycle_time[first_contact]) - touchdown_time))
        values["thrust_effort"].append(
            float(np.sum(samples["thrust"][mask].astype(float) ** 2) * dt)
        )
    return Hops(
        {n: np.array(v) for n, v in squares.items()},
        {n: np.array(v) for n, v in counts.items()},
        {n: np.array(v) for n, v in values.items()},
    )


def metric(hops: Hops, name: str, index: np.ndarray | None = None) -> float:
    """The run's metric over the hops ``index`` (all by default): pooled RMS or mean."""
    index = np.arange(hops.size) if index is None else index
    if name in RMS_METRICS:
        count = hops.counts[name][index].sum()
        return float(np.sqrt(hops.squares[name][index].sum() / count)) if count else float("nan")
    return float(np.mean(hops.values[name][index]))


def ratio_interval(
    numerator: Hops, denominator: Hops, name: str, rng: np.random.Generator, draws: int = 2000
) -> tuple[float, float, float]:
    """The ratio of ``name`` and its 95 % bootstrap interval over hops (each side resampled)."""
    point = metric(numerator, name) / metric(denominator, name)
    ratios = np.empty(draws)
    for b in range(draws):
        top = rng.integers(0, numerator.size, numerator.size)
        bottom = rng.integers(0, denominator.size, denominator.size)
        ratios[b] = metric(numerator, name, top) / metric(denominator, name, bottom)
    low, high = np.nanpercentile(ratios, [2.5, 97.5])
    return float(point), float(low), float(high)


def merge(runs: list[Hops]) -> Hops:
    """The hops of several runs as one run (for pooling seeds)."""
    return Hops(
        {n: np.concatenate([r.squares[n] for r in runs]) for n in RMS_METRICS},
        {n: np.concatenate([r.counts[n] for r in runs]) for n in RMS_METRICS},
        {n: np.concatenate([r.values[n] for r in runs]) for n in MEAN_METRICS},
    )


def comparison_rows(
    cell: dict[str, object], runs: dict[tuple[str, str], Hops], rng: np.random.Generator
) -> list[dict[str, object]]:
    """One row per comparison and metric of a cell (or of pooled cells)."""
    rows = []
    for comparison, top, bottom in COMPARISONS:
        for name in (*RMS_METRICS, *MEAN_METRICS):
            point, low, high = ratio_interval(runs[top], runs[bottom], name, rng)
            rows.append(
                cell
                | {
                    "comparison": comparison,
                    "metric": name,
                    "data_augmented": metric(runs[top], name),
                    "baseline": metric(runs[bottom], name),
                    "ratio": point,
                    "ratio_low": low,
                    "ratio_high": high,
                    "hops": f"{runs[top].size}/{runs[bottom].size}",
                }
            )
    return rows


def write_csv(rows: list[dict[str, object]], path: Path) -> None:
    """Rows as CSV (the keys of the first row as the header)."""
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
