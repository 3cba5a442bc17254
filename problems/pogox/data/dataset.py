"""PogoX hop datasets: per-sample signals in ``.npz`` and CSV, metadata in JSON.

A dataset folder holds

* ``samples.npz``: one 1-D array per field of :data:`FIELDS` (all the same length);
* ``samples.csv``: the same table, readable, header row of field names,
  floats written with 17 significant digits (exact round trip);
* ``meta.json``: how the data was made (terrain and robot parameters, ``dt``,
  heights, seed, noise, versions), field units, per-cycle summaries,
  ``cycles_completed`` and ``complete``.

Samples are at the control period ``dt``; sample ``k`` holds the state at
``time[k]`` and the thrust held over ``[time[k], time[k] + dt)``. A cycle runs
from one detected apex to the next. :class:`DatasetWriter` persists every
finished cycle at once (``samples.npz`` and ``meta.json`` are replaced
atomically, the CSV is appended), so an interrupted collection keeps all the
cycles it finished. Loading reads ``samples.npz``.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np

from problems.pogox.types import PogoXError

NPZ_NAME = "samples.npz"
CSV_NAME = "samples.csv"
META_NAME = "meta.json"

#: Per-sample fields, in column order, with unit and meaning.
FIELDS: dict[str, str] = {
    "time": "s; time of the sample",
    "cycle": "-; hop cycle index (apex to apex)",
    "level": "m; desired-height level of the cycle",
    "target": "m; apex height the cycle aims at (level + jitter)",
    "phase": "-; controller phase: 0 descent, 1 stance, 2 ascent",
    "thrust": "N; thrust command held until the next sample",
    "z_ref": "m; reference height of the PD controller",
    "zdot_ref": "m/s; reference velocity of the PD controller",
    "z": "m; true body centre-of-mass height above the nominal ground",
    "zdot": "m/s; true body vertical velocity",
    "force": "N; true vertical force the leg exerts on the body (F, > 0 up)",
    "contact_force": "N; true vertical force of the terrain on the foot (mj_contactForce)",
    "terrain_deflection": "m; true drop of the terrain surface below its rest height",
    "contact": "-; foot contact switch (measured, 0/1)",
    "z_meas": "m; measured height (with position noise)",
    "zdot_meas": "m/s; measured velocity (with velocity noise)",
    "accel_meas": "m/s^2; accelerometer specific force along z (with acceleration noise)",
    "leg_compression": "m; measured leg spring compression",
}
INTEGER_FIELDS = frozenset({"cycle", "phase", "contact"})


def _dtype(name: str) -> type:
    return np.int64 if name in INTEGER_FIELDS else np.float64


def check_samples(samples: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Validate a table of samples: every field of :data:`FIELDS`, equal lengths, finite.

    Returns
    -------
    dict of str to numpy.ndarray, each shape (N,)
        The fields in :data:`FIELDS` order, with their dtypes.

    Raises
    ------
    PogoXError
        Naming a missing field, a length mismatch or the first non-finite value.
    """
    missing = [name for name in FIELDS if name not in samples]
    if missing:
        raise PogoXError(f"dataset samples lack the field(s) {', '.join(missing)}")
    table = {name: np.asarray(samples[name]).astype(_dtype(name)).ravel() for name in FIELDS}
    length = table["time"].size
    for name, values in table.items():
        if values.size != length:
            raise PogoXError(f"field '{name}' has {values.size} samples, 'time' has {length}")
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise PogoXError(f"field '{name}' has a non-finite value at sample {bad[0]}")
    return table


@dataclass(frozen=True)
class PogoXDataset:
    """A loaded (or freshly collected) PogoX dataset.

    Attributes
    ----------
    samples : dict of str to numpy.ndarray, each shape (N,)
        The fields of :data:`FIELDS`.
    meta : dict
        The metadata (see the module docstring).
    """

    samples: dict[str, np.ndarray]
    meta: dict[str, Any]

    def __post_init__(self) -> None:
        object.__setattr__(self, "samples", check_samples(self.samples))

    def __len__(self) -> int:
        return int(self.samples["time"].size)

    @property
    def dt(self) -> float:
        """Sampling period (s)."""
        return float(self.meta["dt"])

    @property
    def z_nominal(self) -> float:
        """Body height at touchdown on the undeformed terrain, spring uncompressed (m)."""
        return float(self.meta["z_nominal"])

    @property
    def terrain(self) -> str:
        """Name of the terrain the data was collected on."""
        return str(self.meta["terrain"]["name"])

    @property
    def cycle_levels(self) -> dict[int, float]:
        """Desired-height level (m) of each cycle present, by cycle index."""
        cycles, first = np.unique(self.samples["cycle"], return_index=True)
        return {int(c): float(self.samples["level"][i]) for c, i in zip(cycles, first, strict=True)}

    def segments(self, cycles: set[int] | None = None) -> list[dict[str, np.ndarray]]:
        """Contiguous stretches of the selected cycles, each a table of samples.

        Consecutive cycles are contiguous in time, so selecting cycles 3, 4, 5
        and 9 gives two segments: cycles 3-5 and cycle 9.

        Parameters
        ----------
        cycles : set of int, optional
            Cycle indices to keep (default: all).

        Returns
        -------
        list of dict of str to numpy.ndarray
        """
        cycle = self.samples["cycle"]
        keep = np.ones(cycle.size, bool) if cycles is None else np.isin(cycle, sorted(cycles))
        edges = np.flatnonzero(np.diff(np.r_[0, keep.astype(int), 0]))
        return [
            {name: values[start:stop] for name, values in self.samples.items()}
            for start, stop in zip(edges[::2], edges[1::2], strict=True)
        ]


def write_csv_header(path: Path) -> None:
    """Start a CSV file with the header row of :data:`FIELDS`."""
    path.write_text(",".join(FIELDS) + "\n")


def append_csv(path: Path, samples: dict[str, np.ndarray]) -> None:
    """Append samples as CSV rows (integers as integers, floats with 17 digits)."""
    table = check_samples(samples)
    formats = ["%d" if name in INTEGER_FIELDS else "%.17g" for name in FIELDS]
    with path.open("a") as handle:
        np.savetxt(handle, np.column_stack(list(table.values())), fmt=formats, delimiter=",")


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read a samples CSV written by :class:`DatasetWriter`.

    Returns
    -------
    dict of str to numpy.ndarray, each shape (N,)
    """
    path = Path(path)
    with path.open() as handle:
        header = handle.readline().strip().split(",")
    if header != list(FIELDS):
        raise PogoXError(f"{path} does not have the PogoX sample columns (header {header})")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return check_samples({name: data[:, i] for i, name in enumerate(header)})


def _replace_atomically(path: Path, write: Any) -> None:
    temporary = path.with_name(path.name + ".tmp")
    with temporary.open("wb") as handle:
        write(handle)
    os.replace(temporary, path)


def write_meta(path: Path, meta: dict[str, Any]) -> None:
    """Write the metadata JSON atomically."""
    _replace_atomically(path, lambda handle: handle.write(json.dumps(meta, indent=2).encode()))


def write_npz(path: Path, samples: dict[str, np.ndarray]) -> None:
    """Write the samples ``.npz`` atomically."""
    table = check_samples(samples)
    _replace_atomically(path, lambda handle: np.savez(handle, **table))


class DatasetWriter:
    """Write a dataset folder one finished cycle at a time.

    Parameters
    ----------
    folder : str or pathlib.Path
        Output folder (created; an existing dataset in it is replaced).
    meta : dict
        Metadata; the writer adds ``fields``, ``cycles``, ``cycles_completed``
        and ``complete``.

    Use as a context manager: on a clean exit the metadata is marked
    ``complete``; on an exception (including ``KeyboardInterrupt``) the cycles
    written so far stay valid and ``complete`` stays false.
    """

    def __init__(self, folder: str | Path, meta: dict[str, Any]) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.meta = {**meta, "fields": FIELDS, "cycles": [], "cycles_completed": 0}
        self.meta["complete"] = False
        self._parts: list[dict[str, np.ndarray]] = []
        write_npz(self.folder / NPZ_NAME, {name: np.empty(0) for name in FIELDS})
        write_csv_header(self.folder / CSV_NAME)
        write_meta(self.folder / META_NAME, self.meta)

    def append(self, samples: dict[str, np.ndarray], summary: dict[str, Any]) -> None:
        """Persist one finished cycle.

        Parameters
        ----------
        samples : dict of str to numpy.ndarray
            The cycle's samples (all fields of :data:`FIELDS`).
        summary : dict
            JSON-ready per-cycle summary (index, level, target, apex, ...).
        """
        table = check_samples(samples)
        self._parts.append(table)
        write_npz(self.folder / NPZ_NAME, self.samples())
        append_csv(self.folder / CSV_NAME, table)
        self.meta["cycles"].append(summary)
        self.meta["cycles_completed"] = len(self._parts)
        write_meta(self.folder / META_NAME, self.meta)

    def samples(self) -> dict[str, np.ndarray]:
        """All samples written so far."""
        return {
            name: np.concatenate([part[name] for part in self._parts]).astype(_dtype(name))
            if self._parts
            else np.empty(0, _dtype(name))
            for name in FIELDS
        }

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.meta["complete"] = True
            write_meta(self.folder / META_NAME, self.meta)


def dataset_fingerprint(folder: str | Path) -> str:
    """SHA-256 (hex) of the samples file in ``folder``: which data a plan was made from.

    Raises
    ------
    PogoXError
        If the folder has no samples file.
    """
    npz = Path(folder) / NPZ_NAME
    if not npz.is_file():
        raise PogoXError(f"no PogoX dataset in {folder} (need {NPZ_NAME})")
    return hashlib.sha256(npz.read_bytes()).hexdigest()


def load_dataset(folder: str | Path) -> PogoXDataset:
    """Load a dataset folder written by :class:`DatasetWriter`.

    The samples come from ``samples.npz``; an interrupted collection loads
    with the cycles it finished.

    Raises
    ------
    PogoXError
        If the folder has no dataset, or the data is malformed or empty.
    """
    folder = Path(folder)
    npz, meta_path = folder / NPZ_NAME, folder / META_NAME
    if not npz.is_file() or not meta_path.is_file():
        raise PogoXError(
            f"no PogoX dataset in {folder} (need {NPZ_NAME} and {META_NAME}); "
            f"create one with: hybrid-deepc pogox collect --out {folder}"
        )
    with np.load(npz) as archive:
        samples = {name: archive[name] for name in archive.files}
    dataset = PogoXDataset(samples, json.loads(meta_path.read_text()))
    if len(dataset) == 0:
        raise PogoXError(f"the dataset in {folder} has no finished cycle")
    return dataset
