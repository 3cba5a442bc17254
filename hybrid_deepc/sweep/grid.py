"""Sweep grids: a command, its axes and repeats, and the cells they expand to.

An *axis* is an option name of the command without its dashes (``seed``,
``controller``, ``mass-error``) and its values; a cell appends
``--<name> <value>`` for each axis to the command (the last occurrence of an
option wins, so an axis overrides the same option written in the command). A
*spec file* (TOML) holds the same for larger studies::

    command = "pogox run --cycles 3 --noise"   # or a list of words
    repeats = 1                                # runs of every combination
    [axes]
    controller = ["dapc", "sd-mpc"]
    seed = [0, 1, 2, 3]

Each cell has a fingerprint (:func:`~hybrid_deepc.io.fingerprint` of its
command words and repeat index): the key of its result row, by which a
rerun skips finished cells.
"""

from __future__ import annotations

import itertools
import json
import re
import shlex
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from hybrid_deepc.errors import SweepError
from hybrid_deepc.io import fingerprint

#: Axis names: option names without their leading dashes.
AXIS_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]*$")
#: Column names a cell's row reserves for itself (no axis may take them).
RESERVED = frozenset({"cell", "repeat", "status", "error", "wall_s", "host", "command"})


@dataclass(frozen=True)
class Cell:
    """One run of a sweep.

    Attributes
    ----------
    command : tuple of str
        The ``hybrid-deepc`` words of the run, axis options included (no
        output folder: the engine gives each cell its own).
    axes : dict
        Axis name to value, as typed in the grid (numbers parsed, see :func:`parse_value`).
    repeat : int
        Index of the repeat (0 when the sweep has one run per combination).
    """

    command: tuple[str, ...]
    axes: dict[str, object] = field(hash=False)
    repeat: int = 0

    @property
    def key(self) -> str:
        """Fingerprint: the first 16 hex digits of the SHA-256 of the words and repeat."""
        return fingerprint({"command": list(self.command), "repeat": self.repeat})

    def label(self) -> str:
        """The axis values, ``controller=dapc seed=0`` (and the repeat when there are several)."""
        words = [f"{name}={value}" for name, value in self.axes.items()]
        return " ".join([*words, f"repeat={self.repeat}"] if self.repeat else words)


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep runs.

    Attributes
    ----------
    command : tuple of str
        The ``hybrid-deepc`` subcommand and its fixed options.
    axes : dict of str to tuple of str
        Axis name to its values (the words given on the command line), in order.
    repeats : int
        Runs of every combination (for timing spreads; 1 by default).
    """

    command: tuple[str, ...]
    axes: dict[str, tuple[str, ...]] = field(default_factory=dict)
    repeats: int = 1

    def __post_init__(self) -> None:
        if not self.command:
            raise SweepError("a sweep needs a command: hybrid-deepc sweep ... -- COMMAND [ARGS]")
        if self.repeats < 1:
            raise SweepError(f"repeats must be at least 1, got {self.repeats}")
        for name, values in self.axes.items():
            if not AXIS_NAME.match(name):
                raise SweepError(f"axis {name!r} is not an option name (letters, digits, - and _)")
            if name in RESERVED:
                raise SweepError(f"axis {name!r} is a column of the result rows; rename it")
            if not values:
                raise SweepError(f"axis {name!r} has no values")
            if len(set(values)) != len(values):
                raise SweepError(f"axis {name!r} repeats a value: {list(values)}")

    def cells(self) -> list[Cell]:
        """Every combination of the axes (the first axis varies slowest), times the repeats."""
        names = list(self.axes)
        cells = []
        for values in itertools.product(*(self.axes[name] for name in names)):
            words = list(self.command)
            for name, value in zip(names, values, strict=True):
                words += [f"--{name}", value]
            axes = {name: parse_value(value) for name, value in zip(names, values, strict=True)}
            cells += [Cell(tuple(words), axes, repeat) for repeat in range(self.repeats)]
        return cells

    def describe(self) -> dict[str, object]:
        """JSON-ready form (the ``sweep.json`` of a results folder)."""
        return {"command": list(self.command), "axes": dict(self.axes), "repeats": self.repeats}


def parse_value(text: str) -> object:
    """An axis value as a row holds it: an int or float when it reads as one, else the text."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            continue
    return text


def parse_grid(items: Sequence[str]) -> dict[str, tuple[str, ...]]:
    """``KEY=V1,V2,...`` options (``--grid``) to axes.

    Raises
    ------
    SweepError
        For an item without ``=`` or values, or an axis given twice.
    """
    axes: dict[str, tuple[str, ...]] = {}
    for item in items:
        name, sep, values = item.partition("=")
        name = name.strip().lstrip("-")
        if not sep or not values.strip():
            raise SweepError(f"--grid expects KEY=V1,V2,..., got {item!r}")
        if name in axes:
            raise SweepError(f"--grid names axis {name!r} twice")
        axes[name] = tuple(value.strip() for value in values.split(","))
    return axes


def _words(value: object, where: str) -> tuple[str, ...]:
    if isinstance(value, str):
        return tuple(shlex.split(value))
    if isinstance(value, list) and all(isinstance(word, str) for word in value):
        return tuple(value)
    raise SweepError(f"{where}: 'command' must be a string or a list of strings")


def load_spec(path: str | Path) -> SweepSpec:
    """Read a spec file (TOML, see the module docstring).

    Raises
    ------
    SweepError
        If the file is missing, not TOML, or has unknown keys or values of the wrong type.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as error:
        raise SweepError(f"spec file {path}: {error.strerror or error}") from error
    except tomllib.TOMLDecodeError as error:
        raise SweepError(f"spec file {path} is not TOML: {error}") from error
    unknown = set(data) - {"command", "axes", "repeats"}
    if unknown:
        raise SweepError(f"spec file {path}: unknown keys {sorted(unknown)}")
    axes_table = data.get("axes", {})
    if not isinstance(axes_table, Mapping):
        raise SweepError(f"spec file {path}: [axes] must be a table")
    axes = {}
    for name, values in axes_table.items():
        if not isinstance(values, list) or not values:
            raise SweepError(f"spec file {path}: axis {name!r} must be a non-empty list")
        axes[name] = tuple(v if isinstance(v, str) else json.dumps(v) for v in values)
    repeats = data.get("repeats", 1)
    if not isinstance(repeats, int) or isinstance(repeats, bool):
        raise SweepError(f"spec file {path}: repeats must be an integer, got {repeats!r}")
    command = _words(data["command"], f"spec file {path}") if "command" in data else ()
    return SweepSpec(command, axes, repeats)


def build_spec(
    spec_file: str | Path | None, grid: Sequence[str], command: Sequence[str]
) -> SweepSpec:
    """The sweep of the command line: the spec file, then ``--grid`` axes and the command over it.

    A ``--grid`` axis replaces the spec file's axis of the same name; a command
    given after ``--`` replaces the spec file's.
    """
    base = load_spec(spec_file) if spec_file is not None else None
    axes = dict(base.axes) if base else {}
    axes |= parse_grid(grid)
    words = tuple(command) or (base.command if base else ())
    return SweepSpec(words, axes, base.repeats if base else 1)
