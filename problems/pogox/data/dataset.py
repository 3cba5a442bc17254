"""PogoX hop datasets: per-sample signals in ``.npz`` and CSV, metadata in JSON.

A dataset folder holds

* ``samples.npz``: one 1-D array per field of :data:`FIELDS` (all the same length);
* ``samples.csv``: the same table, readable, header row of field names,
  floats written with 17 significant digits (exact round trip);
* ``meta.json``: how the data was made (terrain and robot parameters, ``dt``,
  heights, seed, noise, versions), field units, per-cycle summaries,
  ``cycles_completed`` and ``complete``;
* ``manifest.json``: the commit point (:mod:`hybrid_deepc.io`): schema
  version (:data:`SCHEMA_VERSION`), number of cycles, sample count,
  ``complete``, and the SHA-256 and size of each of the three files.

Samples are at the control period ``dt``; sample ``k`` holds the state at
``time[k]`` and the thrust held over ``[time[k], time[k] + dt)``. A cycle runs
from one detected apex to the next. :class:`DatasetWriter` commits every
finished cycle (the three files under temporary names, fsynced, then the
manifest, then the renames), so a collection interrupted at any moment, by
SIGINT or SIGKILL, leaves a consistent dataset of the cycles it finished.
:func:`load_dataset` verifies the manifest and every checksum and raises
:class:`~hybrid_deepc.errors.CacheError` naming the file at fault, so a
damaged dataset is re-collected rather than half read.
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np

from hybrid_deepc.errors import CacheError
from hybrid_deepc.io import MANIFEST_NAME, commit_files, fingerprint, open_commit, sha256_file
from problems.pogox.types import PogoXError

NPZ_NAME = "samples.npz"
CSV_NAME = "samples.csv"
META_NAME = "meta.json"

#: Version of the dataset layout recorded in (and checked against) the manifest.
SCHEMA_VERSION = 2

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

#: The entries of ``meta.json`` that say how the data was made: every setting
#: that changes the samples (terrain and its parameters, collection schedule,
#: seed and noise, robot, simulation, controller gains). Versions are not among
#: them (a resumed collection checks that the cycles replay exactly instead).
SETTINGS = ("terrain", "dt", "z_nominal", "collection", "robot", "simulation", "controller")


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
    table: dict[str, np.ndarray] = {
        name: np.asarray(samples[name]).astype(_dtype(name)).ravel() for name in FIELDS
    }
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
    def settings_key(self) -> str:
        """Fingerprint of the settings the data was collected with (:func:`settings_key`)."""
        return settings_key(self.meta)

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


def csv_header() -> bytes:
    """The header row of :data:`FIELDS` (with its newline)."""
    return (",".join(FIELDS) + "\n").encode()


def csv_rows(samples: dict[str, np.ndarray]) -> bytes:
    """Samples as CSV rows (integers as integers, floats with 17 digits)."""
    table = check_samples(samples)
    formats = ["%d" if name in INTEGER_FIELDS else "%.17g" for name in FIELDS]
    buffer = io.BytesIO()
    np.savetxt(buffer, np.column_stack(list(table.values())), fmt=formats, delimiter=",")
    return buffer.getvalue()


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
    if data.size == 0:
        data = np.empty((0, len(FIELDS)))
    return check_samples({name: data[:, i] for i, name in enumerate(header)})


def npz_bytes(samples: dict[str, np.ndarray]) -> bytes:
    """The ``samples.npz`` content of a table of samples."""
    buffer = io.BytesIO()
    np.savez(buffer, allow_pickle=False, **check_samples(samples))
    return buffer.getvalue()


class DatasetWriter:
    """Write a dataset folder one finished cycle at a time, each cycle one commit.

    Parameters
    ----------
    folder : str or pathlib.Path
        Output folder (created).
    meta : dict
        Metadata; the writer adds ``fields``, ``cycles``, ``cycles_completed``
        and ``complete``.
    committed : PogoXDataset, optional
        The dataset already in ``folder`` to extend (a resumed collection);
        without it an existing dataset there is replaced by an empty one.

    Every :meth:`append` commits ``samples.npz``, ``samples.csv`` and
    ``meta.json`` together (:func:`hybrid_deepc.io.commit_files`), so an
    interruption at any moment, SIGKILL included, leaves the last finished
    cycle. Use as a context manager: on a clean exit the dataset is marked
    ``complete``; on an exception (including ``KeyboardInterrupt``) the cycles
    committed so far stay and ``complete`` stays false.
    """

    def __init__(
        self, folder: str | Path, meta: dict[str, Any], committed: PogoXDataset | None = None
    ) -> None:
        self.folder = Path(folder)
        if committed is None:
            self.meta = {**meta, "fields": FIELDS, "cycles": [], "cycles_completed": 0}
            self._parts: list[dict[str, np.ndarray]] = []
            self._csv = bytearray(csv_header())
        else:
            self.meta = {**committed.meta, "versions": meta["versions"]}
            self._parts = [committed.samples]
            self._csv = bytearray(csv_header() + csv_rows(committed.samples))
        self.meta["complete"] = False
        self._commit()

    def append(self, samples: dict[str, np.ndarray], summary: dict[str, Any]) -> None:
        """Commit one finished cycle.

        Parameters
        ----------
        samples : dict of str to numpy.ndarray
            The cycle's samples (all fields of :data:`FIELDS`).
        summary : dict
            JSON-ready per-cycle summary (index, level, target, apex, ...).
        """
        table = check_samples(samples)
        self._parts.append(table)
        self._csv += csv_rows(table)
        self.meta["cycles"].append(summary)
        self.meta["cycles_completed"] = len(self.meta["cycles"])
        self._commit()

    def _commit(self) -> None:
        samples = self.samples()
        commit_files(
            self.folder,
            {
                NPZ_NAME: npz_bytes(samples),
                CSV_NAME: bytes(self._csv),
                META_NAME: json.dumps(self.meta, indent=2).encode(),
            },
            SCHEMA_VERSION,
            {
                "cycles": self.meta["cycles_completed"],
                "samples": int(samples["time"].size),
                "complete": self.meta["complete"],
            },
        )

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
            self._commit()


def data_settings(meta: Mapping[str, Any]) -> dict[str, Any]:
    """The :data:`SETTINGS` entries of a dataset's metadata, as JSON reads them back."""
    return json.loads(json.dumps({key: meta.get(key) for key in SETTINGS}))


def settings_key(meta: Mapping[str, Any]) -> str:
    """Fingerprint of how the data was made, equal for equal settings.

    The :func:`~hybrid_deepc.io.fingerprint` of :func:`data_settings`: the
    name of a dataset's folder in the cache (``runs/pogox/<terrain>/<key>``).
    """
    return fingerprint(data_settings(meta))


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
    return sha256_file(npz)


def load_dataset(folder: str | Path, allow_empty: bool = False) -> PogoXDataset:
    """Load a dataset folder written by :class:`DatasetWriter`, verified against its manifest.

    The samples come from ``samples.npz``; an interrupted collection loads
    with the cycles it committed.

    Parameters
    ----------
    folder : str or pathlib.Path
    allow_empty : bool
        Accept a dataset without a finished cycle (to resume its collection).

    Raises
    ------
    PogoXError
        If the folder has no dataset at all, or (without ``allow_empty``) no finished cycle.
    CacheError
        If the manifest is missing, unreadable or of another schema, a file
        fails its checksum or cannot be read, or the files disagree with the
        manifest's counts (:func:`hybrid_deepc.io.open_commit`).
    """
    folder = Path(folder)
    npz, meta_path = folder / NPZ_NAME, folder / META_NAME
    if not (folder / MANIFEST_NAME).is_file() and not npz.is_file():
        raise PogoXError(
            f"no PogoX dataset in {folder} (need {MANIFEST_NAME}, {NPZ_NAME} and {META_NAME}); "
            f"create one with: hybrid-deepc pogox collect --out {folder}"
        )
    manifest = open_commit(folder, SCHEMA_VERSION)
    try:
        with np.load(npz) as archive:
            samples = {name: archive[name] for name in archive.files}
        meta = json.loads(meta_path.read_text())
        dataset = PogoXDataset(samples, meta)
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as error:
        raise CacheError(f"the dataset in {folder} cannot be read ({error})", npz) from error
    if len(dataset) != manifest.get("samples") or meta.get("cycles_completed") != manifest.get(
        "cycles"
    ):
        raise CacheError(
            f"the dataset in {folder} has {len(dataset)} samples and "
            f"{meta.get('cycles_completed')} cycles, its manifest says "
            f"{manifest.get('samples')} and {manifest.get('cycles')}",
            folder / MANIFEST_NAME,
        )
    if len(dataset) == 0 and not allow_empty:
        raise PogoXError(f"the dataset in {folder} has no finished cycle")
    return dataset
