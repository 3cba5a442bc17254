"""The log of a closed-loop run: one :class:`LogRow` per step, written to CSV as the run goes.

The CSV has one column per :class:`LogRow` field (:data:`LOG_FIELDS`, in that
order), a header line first, and is flushed line by line, so a run that stops
early (a fall, a lost link, an interrupt) leaves every step it made. The
recorder keeps no row in memory (a run's memory does not grow with its
length); :func:`read_log` reads the columns back after the run.
"""

from __future__ import annotations

import csv
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Self

import numpy as np


@dataclass(frozen=True)
class LogRow:
    """One step of a closed-loop run.

    Attributes
    ----------
    time : float
        Time of the measurement the step acted on (s, 0 at the first step).
    cycle_time : float
        Plan time of the hop clock (s).
    z, zdot : float
        True height (m) and velocity (m/s), from the run's truth source.
    z_ref, zdot_ref : float
        The reference at this step (m, m/s).
    thrust : float
        Thrust commanded (N).
    contact : int
        Measured foot contact (0/1).
    force_true : float
        True leg force on the body (N; NaN where unknown).
    force_estimate : float
        The estimator's leg force (N).
    force_predicted : float
        The controller's prediction of this step's leg force, made
        :data:`~problems.pogox.control.metrics.FORCE_LOOKAHEAD` steps earlier (N; NaN if none).
    sequence : str
        Contact-sequence type of the horizon (``""`` for controllers without one).
    status : str
        Solver status.
    fallback : int
        1 when the thrust came from the fallback.
    step_ms : float
        Controller step time (ms).
    """

    time: float
    cycle_time: float
    z: float
    zdot: float
    z_ref: float
    zdot_ref: float
    thrust: float
    contact: int
    force_true: float
    force_estimate: float
    force_predicted: float
    sequence: str
    status: str
    fallback: int
    step_ms: float


#: The log's columns, in order.
LOG_FIELDS = tuple(field.name for field in dataclasses.fields(LogRow))


#: The type of each column of the log.
LOG_TYPES: dict[str, type] = {
    field.name: {"float": float, "int": int, "str": str}[str(field.type)]
    for field in dataclasses.fields(LogRow)
}


def read_log(path: Path) -> dict[str, np.ndarray]:
    """The columns of a log written by :class:`RunRecorder`, one array of shape ``(steps,)`` each.

    Floats and integers come back as ``float64`` and ``int64`` arrays, the
    text columns as string arrays. The numbers are parsed by ``numpy.loadtxt``
    straight into arrays (a long run's log costs its arrays, not a Python
    object per cell).
    """
    with path.open(newline="") as handle:
        header = next(csv.reader(handle))
        texts = [i for i, name in enumerate(header) if LOG_TYPES[name] is str]
        text_columns: list[list[str]] = [[] for _ in texts]
        steps = 0
        for row in csv.reader(handle):
            steps += 1
            for column, i in zip(text_columns, texts, strict=True):
                column.append(row[i])
    numbers = [i for i in range(len(header)) if i not in texts]
    table = (
        np.loadtxt(path, delimiter=",", skiprows=1, usecols=numbers, ndmin=2)
        if steps
        else np.empty((0, len(numbers)))
    )
    columns = {header[i]: table[:, j] for j, i in enumerate(numbers)}
    columns |= {header[i]: np.array(c, dtype=str) for i, c in zip(texts, text_columns, strict=True)}
    return {
        name: columns[name].astype(LOG_TYPES[name]) if LOG_TYPES[name] is not str else columns[name]
        for name in header
    }


class RunRecorder:
    """Writes the rows of a run to a CSV file, one line as each step ends.

    Use as a context manager: the file is open inside the ``with`` block.

    Parameters
    ----------
    path : pathlib.Path
        The CSV log (its folder is created).
    """

    def __init__(self, path: Path) -> None:
        self.path = path

    def __enter__(self) -> Self:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._handle = self.path.open("w", newline="", buffering=1)
        self._writer = csv.writer(self._handle)
        self._writer.writerow(LOG_FIELDS)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self._handle.close()

    def add(self, row: LogRow) -> None:
        """Write ``row``."""
        self._writer.writerow(dataclasses.astuple(row))
