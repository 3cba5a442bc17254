"""One planned periodic hop: the :class:`HopPlan` arrays, interpolation and storage.

A plan is a trajectory on ``K + 1 = N1 + N2 + N3 + 1`` knots (thesis
section 3.2): knots ``0..N1`` are the descent (step ``dt1``; knot ``N1`` is
touchdown, ``z = L_max``), knots ``N1+1..N1+N2`` are the ``N2`` ground
samples (step ``dt2``, the data sampling period; the last is liftoff) and
knots ``N1+N2+1..K`` the ascent (step ``dt3``). The period is
``T = N1 dt1 + N2 dt2 + N3 dt3``. The ``phase`` of a knot says which model
holds *at* that knot: the touchdown knot is the last flight sample (the
force there is zero and the data-augmented dynamics see it as history),
the liftoff knot the last ground sample. Between knots, the interval
``(t_i, t_{i+1}]`` has the phase of knot ``i + 1``.

A plan folder holds ``plan.csv`` (columns ``t, phase, z, zdot, u, F``, one
row per knot, phase names, floats with 17 significant digits) and
``plan.json`` (everything else: phase sizes and steps, masses, cost, the
ground model and how the plan was made), committed together with a
``manifest.json`` (schema version, SHA-256 of each file; :mod:`hybrid_deepc.io`)
so that a cut, emptied or altered file is detected when it is loaded.
"""

from __future__ import annotations

import enum
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_deepc.io import MANIFEST_NAME, commit_files, open_commit
from problems.pogox.types import PogoXError

CSV_NAME = "plan.csv"
META_NAME = "plan.json"
#: Version of the plan folder layout, recorded in its manifest.
SCHEMA_VERSION = 1
COLUMNS = ("t", "phase", "z", "zdot", "u", "F")


class HopPhase(enum.IntEnum):
    """Phase of a planned knot (the same codes as the dataset's ``phase`` field)."""

    DESCENT = 0
    GROUND = 1
    ASCENT = 2

    @property
    def label(self) -> str:
        """Lower-case name used in CSV files."""
        return self.name.lower()


def knot_phases(n_descent: int, n_ground: int, n_ascent: int) -> np.ndarray:
    """Phase codes of the ``N1 + N2 + N3 + 1`` knots, shape ``(K + 1,)`` (int)."""
    return np.repeat(
        [HopPhase.DESCENT, HopPhase.GROUND, HopPhase.ASCENT],
        [n_descent + 1, n_ground, n_ascent],
    ).astype(int)


@dataclass(frozen=True)
class HopReference:
    """The plan at one time (or at an array of times) in the cycle.

    Attributes
    ----------
    z, zdot, u, F : float or numpy.ndarray
        Height (m), velocity (m/s), thrust (N) and leg force on the body (N).
    phase : int or numpy.ndarray of int
        :class:`HopPhase` code.
    """

    z: float | np.ndarray
    zdot: float | np.ndarray
    u: float | np.ndarray
    F: float | np.ndarray
    phase: int | np.ndarray


@dataclass(frozen=True)
class HopPlan:
    """A planned periodic hop from the apex, through one ground phase, back to the apex.

    Attributes
    ----------
    t : numpy.ndarray, shape (K + 1,)
        Knot times from the apex (s), ``t[0] = 0``, ``t[-1]`` the period.
    phase : numpy.ndarray of int, shape (K + 1,)
        :class:`HopPhase` code of each knot.
    z, zdot : numpy.ndarray, shape (K + 1,)
        Body height above the nominal ground (m) and vertical velocity (m/s).
    u : numpy.ndarray, shape (K + 1,)
        Thrust (N), piecewise linear between knots.
    F : numpy.ndarray, shape (K + 1,)
        Leg force on the body (N); zero at flight knots.
    apex : float
        Desired apex height (m).
    z_nominal : float
        ``L_max``, the touchdown height (m).
    n_descent, n_ground, n_ascent : int
        ``N1``, ``N2``, ``N3``: intervals of the descent, ground samples, ascent intervals.
    dt_descent, dt_ground, dt_ascent : float
        ``dt1``, ``dt2``, ``dt3`` (s).
    flight_mass, ground_mass : float
        Mass in the flight equation ``m z'' = u - m g`` (body and foot, kg)
        and in the ground equation ``m z'' = F + u - m g`` (body, kg).
    gravity : float
        Gravitational acceleration (m/s^2).
    cost : float
        ``sum u_k^2`` over all knots (N^2), the NLP's objective; knots of
        different phases span different times, so compare plans by
        :attr:`effort`.
    info : dict
        JSON-ready provenance: ground model, solver status, timings.
    """

    t: np.ndarray
    phase: np.ndarray
    z: np.ndarray
    zdot: np.ndarray
    u: np.ndarray
    F: np.ndarray
    apex: float
    z_nominal: float
    n_descent: int
    n_ground: int
    n_ascent: int
    dt_descent: float
    dt_ground: float
    dt_ascent: float
    flight_mass: float
    ground_mass: float
    gravity: float
    cost: float
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        knots = self.n_descent + self.n_ground + self.n_ascent + 1
        for name in COLUMNS:
            values = np.asarray(getattr(self, name), dtype=int if name == "phase" else float)
            if values.shape != (knots,):
                raise PogoXError(
                    f"plan column '{name}' has shape {values.shape}, expected ({knots},) for "
                    f"N1 + N2 + N3 + 1 = {self.n_descent} + {self.n_ground} + {self.n_ascent} + 1"
                )
            if not np.all(np.isfinite(values)):
                raise PogoXError(f"plan column '{name}' has a non-finite value")
            object.__setattr__(self, name, values)
        if np.any(np.diff(self.t) <= 0):
            raise PogoXError("plan times must increase strictly")

    @property
    def period(self) -> float:
        """``T`` (s)."""
        return float(self.t[-1])

    @property
    def effort(self) -> float:
        """``integral u(t)^2 dt`` over the period (N^2 s), exact for the piecewise linear thrust."""
        a, b, h = self.u[:-1], self.u[1:], np.diff(self.t)
        return float(np.sum(h / 3 * (a * a + a * b + b * b)))

    @property
    def touchdown_index(self) -> int:
        """Knot of touchdown (``N1``)."""
        return self.n_descent

    @property
    def liftoff_index(self) -> int:
        """Knot of liftoff, the last ground sample (``N1 + N2``)."""
        return self.n_descent + self.n_ground

    @property
    def touchdown_time(self) -> float:
        """Time of touchdown (s)."""
        return float(self.t[self.touchdown_index])

    @property
    def liftoff_time(self) -> float:
        """Time of liftoff (s)."""
        return float(self.t[self.liftoff_index])

    @property
    def durations(self) -> tuple[float, float, float]:
        """Descent, ground and ascent durations (s)."""
        return (
            self.n_descent * self.dt_descent,
            self.n_ground * self.dt_ground,
            self.n_ascent * self.dt_ascent,
        )

    @property
    def ground(self) -> slice:
        """Knots of the ground samples, ``N1 + 1 .. N1 + N2``."""
        return slice(self.touchdown_index + 1, self.liftoff_index + 1)

    def reference_at(self, time: float | np.ndarray) -> HopReference:
        """The plan at ``time`` (s), wrapped into the cycle ``[0, T)``.

        ``zdot``, ``u`` and ``F`` are interpolated linearly between knots and
        ``z`` is the integral of the linear ``zdot`` (quadratic, exact under
        the trapezoidal collocation, through every knot). The phase is the
        phase of the interval ``(t_i, t_{i+1}]`` that contains the time.

        Parameters
        ----------
        time : float or numpy.ndarray
            Time(s) since an apex (s); any real value (the plan repeats).

        Returns
        -------
        HopReference
            Floats for a float ``time``, arrays shaped like ``time`` otherwise.
        """
        tau = np.mod(np.asarray(time, dtype=float), self.period)
        i, s, w = self._locate(tau)

        def linear(values: np.ndarray) -> np.ndarray:
            return values[i] + (values[i + 1] - values[i]) * w

        zdot = linear(self.zdot)
        z = self.z[i] + self.zdot[i] * s + (self.zdot[i + 1] - self.zdot[i]) * s * w / 2
        phase = self.phase[i + 1]
        if np.ndim(time) == 0:
            return HopReference(
                float(z), float(zdot), float(linear(self.u)), float(linear(self.F)), int(phase)
            )
        return HopReference(z, zdot, linear(self.u), linear(self.F), phase)

    def _locate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Interval ``i`` with ``t_i < tau <= t_{i+1}``, offset ``tau - t_i``, fraction of it."""
        i = np.clip(np.searchsorted(self.t, tau, side="left") - 1, 0, self.t.size - 2)
        s = tau - self.t[i]
        return i, s, s / (self.t[i + 1] - self.t[i])

    def thrust_schedule(self, dt: float, duration: float | None = None) -> np.ndarray:
        """Zero-order-hold thrust commands at the control period ``dt`` (s).

        Command ``k`` is the mean of the piecewise-linear thrust over
        ``[k dt, (k + 1) dt)`` (the same impulse as the plan), the plan
        repeated periodically.

        Parameters
        ----------
        dt : float
            Control period (s).
        duration : float, optional
            Length of the schedule (s); default one period.

        Returns
        -------
        numpy.ndarray, shape (ceil(duration / dt),)
            Thrust (N).
        """
        duration = self.period if duration is None else duration
        steps = int(np.ceil(duration / dt - 1e-9))
        impulse = np.r_[0.0, np.cumsum(np.diff(self.t) * (self.u[1:] + self.u[:-1]) / 2)]
        cycles, tau = np.divmod(np.arange(steps + 1) * dt, self.period)
        i, s, w = self._locate(tau)
        within = impulse[i] + self.u[i] * s + (self.u[i + 1] - self.u[i]) * s * w / 2
        return np.diff(cycles * impulse[-1] + within) / dt

    def meta(self) -> dict[str, Any]:
        """Everything but the arrays, JSON-ready (the content of ``plan.json``)."""
        return {
            "apex": self.apex,
            "z_nominal": self.z_nominal,
            "n_descent": self.n_descent,
            "n_ground": self.n_ground,
            "n_ascent": self.n_ascent,
            "dt_descent": self.dt_descent,
            "dt_ground": self.dt_ground,
            "dt_ascent": self.dt_ascent,
            "flight_mass": self.flight_mass,
            "ground_mass": self.ground_mass,
            "gravity": self.gravity,
            "cost": self.cost,
            "effort": self.effort,
            "period": self.period,
            "touchdown_time": self.touchdown_time,
            "liftoff_time": self.liftoff_time,
            "info": self.info,
            "columns": {
                "t": "s; time since the apex",
                "phase": "-; descent, ground or ascent (model at the knot)",
                "z": "m; body centre-of-mass height above the nominal ground",
                "zdot": "m/s; body vertical velocity",
                "u": "N; thrust",
                "F": "N; leg force on the body (0 in flight)",
            },
        }


_META_FIELDS = (
    "apex",
    "z_nominal",
    "n_descent",
    "n_ground",
    "n_ascent",
    "dt_descent",
    "dt_ground",
    "dt_ascent",
    "flight_mass",
    "ground_mass",
    "gravity",
    "cost",
    "info",
)


def save_plan(plan: HopPlan, folder: str | Path) -> Path:
    """Commit ``plan.csv`` and ``plan.json`` into ``folder`` (created); returns the folder.

    The two files and their manifest (schema :data:`SCHEMA_VERSION`, a
    SHA-256 per file) are written together by :func:`hybrid_deepc.io.commit_files`.
    """
    folder = Path(folder)
    lines = [",".join(COLUMNS)]
    for k in range(plan.t.size):
        values = [plan.t[k], plan.z[k], plan.zdot[k], plan.u[k], plan.F[k]]
        number = [f"{v:.17g}" for v in values]
        lines.append(",".join([number[0], HopPhase(plan.phase[k]).label, *number[1:]]))
    contents = {
        CSV_NAME: ("\n".join(lines) + "\n").encode(),
        META_NAME: json.dumps(plan.meta(), indent=2).encode(),
    }
    commit_files(folder, contents, SCHEMA_VERSION, {"knots": int(plan.t.size)})
    return folder


def load_plan(folder: str | Path) -> HopPlan:
    """Read a plan folder written by :func:`save_plan`.

    Raises
    ------
    PogoXError
        If there is no plan in ``folder``, the CSV header or a phase name is
        wrong, or the arrays do not fit the phase sizes.
    CacheError
        If the manifest is missing, unreadable or of another schema, or a file
        is missing or fails its checksum (:func:`hybrid_deepc.io.open_commit`).
    """
    folder = Path(folder)
    csv, meta_path = folder / CSV_NAME, folder / META_NAME
    if not (folder / MANIFEST_NAME).is_file() and not csv.is_file():
        raise PogoXError(
            f"no hop plan in {folder} (need {CSV_NAME}, {META_NAME} and {MANIFEST_NAME}); "
            f"make one with: hybrid-deepc pogox plan --out {folder}"
        )
    open_commit(folder, SCHEMA_VERSION)
    rows = csv.read_text().split()
    if not rows or rows[0].split(",") != list(COLUMNS):
        raise PogoXError(f"{csv} does not have the plan columns {','.join(COLUMNS)}")
    codes = {p.label: int(p) for p in HopPhase}
    table: dict[str, list[float]] = {name: [] for name in COLUMNS}
    for number, row in enumerate(rows[1:], start=2):
        cells = row.split(",")
        if len(cells) != len(COLUMNS) or cells[1] not in codes:
            raise PogoXError(f"{csv} line {number} is not a plan row: {row!r}")
        for name, cell in zip(COLUMNS, cells, strict=True):
            table[name].append(codes[cell] if name == "phase" else float(cell))
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as error:
        raise PogoXError(f"{meta_path} is not JSON ({error})") from error
    missing = [name for name in _META_FIELDS if name not in meta]
    if missing:
        raise PogoXError(f"{meta_path} lacks {', '.join(missing)}")
    # arrays from the CSV and scalars from the JSON, each checked by HopPlan itself
    fields: dict[str, Any] = {name: np.asarray(values) for name, values in table.items()}
    return HopPlan(**fields, **{name: meta[name] for name in _META_FIELDS})
