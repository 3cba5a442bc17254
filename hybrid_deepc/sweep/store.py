"""The results folder of a sweep: one committed row per cell, and the table of them.

Layout of ``--out``:

* ``sweep.json``: the sweep (command, axes, repeats);
* ``rows/<cell>.json``: the row of each finished cell, written atomically
  (:func:`~hybrid_deepc.io.atomic_write`) the moment the cell ends, so a
  killed sweep loses no finished row;
* ``results.parquet`` and ``results.csv``: the table of the sweep's rows in
  cell order, rewritten (atomically) after every row;
* ``cells/<cell>/``: each cell's own output folder.

A row is flat: nested metrics (``solve_ms: {p50: ...}``) become dotted
columns (``solve_ms.p50``).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from hybrid_deepc.errors import SweepError
from hybrid_deepc.extras import requires_extra
from hybrid_deepc.io import atomic_write
from hybrid_deepc.sweep.grid import Cell, SweepSpec

Row = dict[str, Any]

#: Columns leading every row, in this order (the axes follow, then the metrics).
LEADING = ("cell", "status", "error", "wall_s", "host", "repeat")


def flatten(metrics: Mapping[str, Any], prefix: str = "") -> Row:
    """Nested mappings to dotted keys: ``{"a": {"b": 1}}`` -> ``{"a.b": 1}``; lists to JSON text."""
    flat: Row = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat |= flatten(value, f"{name}.")
        elif isinstance(value, list | tuple):
            flat[name] = json.dumps(value)
        else:
            flat[name] = value
    return flat


def make_row(
    cell: Cell, metrics: Mapping[str, Any] | None, error: str, wall_s: float, host: str
) -> Row:
    """A cell's row: its key and status, its axis values, then the command's metrics.

    ``metrics`` is ``None`` for a failed cell (status ``"error"`` with the error text).
    """
    row: Row = {
        "cell": cell.key,
        "status": "ok" if metrics is not None else "error",
        "error": error,
        "wall_s": wall_s,
        "host": host,
        "repeat": cell.repeat,
    }
    row |= cell.axes
    # the axis value as given wins over a metric of the same name (e.g. `controller`)
    row |= {key: value for key, value in flatten(metrics or {}).items() if key not in row}
    return row


class ResultStore:
    """The results folder ``out`` of a sweep (see the module docstring)."""

    def __init__(self, out: str | Path) -> None:
        self.out = Path(out)
        self.rows_folder = self.out / "rows"

    def cell_folder(self, cell: Cell) -> Path:
        """The output folder of one cell."""
        return self.out / "cells" / cell.key

    def write_spec(self, spec: SweepSpec) -> None:
        """Record the sweep in ``sweep.json``."""
        atomic_write(self.out / "sweep.json", json.dumps(spec.describe(), indent=2))

    def read_spec(self) -> dict[str, Any]:
        """The ``sweep.json`` of the folder.

        Raises
        ------
        SweepError
            If the folder holds no sweep.
        """
        path = self.out / "sweep.json"
        try:
            spec: dict[str, Any] = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as error:
            raise SweepError(f"{self.out} holds no sweep results ({path}: {error})") from error
        return spec

    def commit(self, row: Row) -> None:
        """Write one finished cell's row (atomically)."""
        atomic_write(self.rows_folder / f"{row['cell']}.json", json.dumps(row))

    def rows(self) -> dict[str, Row]:
        """Every committed row, by cell key (a file that does not parse is skipped: not a row)."""
        rows = {}
        for path in sorted(self.rows_folder.glob("*.json")):
            try:
                row = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError):
                continue
            rows[row["cell"]] = row
        return rows

    def finished(self) -> set[str]:
        """The keys of the cells whose row says ``ok`` (an error row is run again)."""
        return {key for key, row in self.rows().items() if row.get("status") == "ok"}

    def write_table(self, cells: Iterable[Cell]) -> list[Row]:
        """Rewrite ``results.parquet`` and ``results.csv`` with the rows of ``cells`` that exist."""
        committed = self.rows()
        rows = [committed[cell.key] for cell in cells if cell.key in committed]
        columns = column_order(rows)
        atomic_write(self.out / "results.csv", csv_text(rows, columns))
        atomic_write(self.out / "results.parquet", parquet_bytes(rows, columns))
        return rows


def column_order(rows: list[Row]) -> list[str]:
    """:data:`LEADING`, then every other column in the order the rows first give it."""
    columns = list(LEADING)
    for row in rows:
        columns += [key for key in row if key not in columns]
    return columns


def csv_text(rows: list[Row], columns: list[str]) -> str:
    """The rows as CSV (an absent value is an empty field)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, restval="", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def _column_values(rows: list[Row], name: str) -> list[Any]:
    """One column; text when its values mix numbers and text (``"n/a"`` beside floats)."""
    values = [row.get(name) for row in rows]
    kinds = {type(value) for value in values if value is not None}
    if kinds <= {int, float, bool} or len(kinds) == 1:
        if kinds == {int, float}:
            return [None if value is None else float(value) for value in values]
        return values
    return [None if value is None else str(value) for value in values]


def parquet_bytes(rows: list[Row], columns: list[str]) -> bytes:
    """The rows as one Parquet file (missing values are nulls)."""
    with requires_extra("sweep", "the sweep's Parquet table"):
        import pyarrow as pa
        import pyarrow.parquet as pq

    table = pa.table({name: _column_values(rows, name) for name in columns})
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return bytes(sink.getvalue().to_pybytes())


def read_table(out: str | Path) -> list[Row]:
    """The rows of ``results.parquet`` in ``out`` (NaN kept as NaN).

    Raises
    ------
    SweepError
        If there is no table.
    """
    path = Path(out) / "results.parquet"
    if not path.is_file():
        raise SweepError(f"{out} holds no sweep results ({path} is missing)")
    with requires_extra("sweep", "the sweep's Parquet table"):
        import pyarrow.parquet as pq

    rows: list[Row] = pq.read_table(path).to_pylist()
    return rows


def is_number(value: object) -> bool:
    """Whether ``value`` is a finite int or float (not a bool)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
