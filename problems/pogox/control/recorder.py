"""The log of a closed-loop run: one :class:`LogRow` per step, written to CSV as the run goes.

The CSV has one column per :class:`LogRow` field (:data:`LOG_FIELDS`, in that
order), a header line first, and is flushed line by line, so a run that stops
early (a fall, a lost link, an interrupt) leaves every step it made.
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


class RunRecorder:
    """Writes the rows of a run to a CSV file and keeps them for scoring.

    Use as a context manager: the file is open inside the ``with`` block.

    Parameters
    ----------
    path : pathlib.Path
        The CSV log (its folder is created).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows: list[LogRow] = []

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
        """Write ``row`` and keep it."""
        self._writer.writerow(dataclasses.astuple(row))
        self.rows.append(row)

    def samples(self) -> dict[str, np.ndarray]:
        """The rows as columns, one array of shape ``(steps,)`` per field of :class:`LogRow`."""
        return {name: np.array([getattr(row, name) for row in self.rows]) for name in LOG_FIELDS}
