"""The evidence table: the data-augmented pipeline against the conventional one, hop by hop.

One *cell* is a terrain, an apex and a sensor-noise seed. In a cell three
closed loops run (``pogox run`` with ``--noise --seed SEED`` and every other
option at its default, the MHE estimator): the data-augmented pipeline
(the DAMP plan tracked by dapc), the conventional pipeline (the
spring-damper plan tracked by sd-mpc) and sd-mpc on the DAMP plan, so that
dapc and sd-mpc are also compared on the same plan. The cell is a plain
function (:func:`~problems.pogox.commands.study.study_cell`), run on the sweep engine.

Each run is cut into hops at the wraps of its plan clock (the first hop,
from rest, is left out). Per hop: the squared height errors (stance and
flight), the squared errors of the leg force the MPC had predicted
``lookahead`` steps before a contact step (the log's ``force_predicted``),
the apex error, the touchdown timing error and the thrust effort
``sum u^2 dt`` (N^2 s). Ratios (dapc's side over the baseline's) of the RMS
errors pooled over hops, and of the mean effort, come with 95 % percentile
bootstrap intervals that resample the hops of each side independently.

A finished cell is saved in its folder (:func:`save_cell`: the hops of its
three runs and their own metrics) so that a later study can read it back
(:func:`load_cell`) instead of running it again; a run is deterministic (the
same seed gives the same metrics, to the bit), so a cell read back is the
cell that would be run.

Comparisons (:data:`COMPARISONS`): ``pipeline`` (DAMP + dapc over
spring-damper plan + sd-mpc), ``same-plan`` (dapc over sd-mpc, both on the
DAMP plan) and ``same-mpc`` (sd-mpc on the DAMP plan over sd-mpc on the
spring-damper plan: what the plan's ground model changes once the loop is closed).
"""

from __future__ import annotations

import csv
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybrid_deepc.io import atomic_write
from problems.pogox.types import Record

#: (comparison, the data-augmented run, the baseline run); runs are (plan, controller).
COMPARISONS = (
    ("pipeline", ("damp", "dapc"), ("spring-damper", "sd-mpc")),
    ("same-plan", ("damp", "dapc"), ("damp", "sd-mpc")),
    ("same-mpc", ("damp", "sd-mpc"), ("spring-damper", "sd-mpc")),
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
    cell: Record, runs: dict[tuple[str, str], Hops], rng: np.random.Generator
) -> list[Record]:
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


def write_csv(rows: list[Record], path: Path) -> None:
    """Rows as CSV (the keys of the first row as the header)."""
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


#: The files of a saved cell in its folder.
CELL_HOPS, CELL_RUNS = "hops.npz", "cell.json"


def save_cell(
    folder: Path,
    settings: dict[str, object],
    hops: dict[tuple[str, str], Hops],
    reports: list[Record],
) -> None:
    """Save a finished cell: its hops per run and the runs' own metrics.

    ``settings`` (the cell's terrain, apex, seed and cycles) is saved with it;
    :func:`load_cell` reads the cell back only for the same settings. The
    metrics file is written last, so a cell cut short while saving is not read back.
    """
    arrays = {}
    for (plan, controller), run in hops.items():
        for kind, table in (
            ("squares", run.squares),
            ("counts", run.counts),
            ("values", run.values),
        ):
            for name, values in table.items():
                arrays[f"{plan}/{controller}/{kind}/{name}"] = values
    atomic_write(folder / CELL_HOPS, lambda handle: np.savez(handle, allow_pickle=False, **arrays))
    atomic_write(folder / CELL_RUNS, json.dumps({"settings": settings, "runs": reports}))


def load_cell(
    folder: Path, settings: dict[str, object], runs: tuple[tuple[str, str], ...] = RUNS
) -> tuple[dict[tuple[str, str], Hops], list[Record]] | None:
    """The cell :func:`save_cell` saved in ``folder`` for these ``settings``, or None.

    None when no cell is saved there, the saved one is for other settings, or
    a file of it is cut or damaged.
    """
    try:
        saved = json.loads((folder / CELL_RUNS).read_text())
        if saved.get("settings") != settings:
            return None
        with np.load(folder / CELL_HOPS) as arrays:
            hops = {
                (plan, controller): Hops(
                    {n: arrays[f"{plan}/{controller}/squares/{n}"] for n in RMS_METRICS},
                    {n: arrays[f"{plan}/{controller}/counts/{n}"] for n in RMS_METRICS},
                    {n: arrays[f"{plan}/{controller}/values/{n}"] for n in MEAN_METRICS},
                )
                for plan, controller in runs
            }
    except (OSError, ValueError, KeyError, zipfile.BadZipFile):
        return None
    return hops, list(saved["runs"])
