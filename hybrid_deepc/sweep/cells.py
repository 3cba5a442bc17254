"""How a ``hybrid-deepc`` command takes part in sweeps: :class:`CellCommand` and its registry.

A command that can be swept names a :class:`CellCommand` in the entry point
group ``hybrid_deepc.sweep_cells``; the entry point's name is the command's
words joined by dots (``pogox.run``, ``lti-demo``). The cell function runs one
cell in the calling process through the command's Python API (never a
subprocess) and returns its JSON metrics; the shared-work function lists what
the cell needs produced before it (see :mod:`hybrid_deepc.sweep.shared`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib.metadata import entry_points

from hybrid_deepc.errors import SweepError
from hybrid_deepc.extras import requires_extra
from hybrid_deepc.sweep.shared import SharedWork

CELL_GROUP = "hybrid_deepc.sweep_cells"

#: Runs one cell: the command's options (the words after the command's own) to its JSON metrics.
CellFunction = Callable[[Sequence[str]], dict[str, object]]
#: The shared work one cell needs, from the same options.
SharedFunction = Callable[[Sequence[str]], list[SharedWork]]


def no_shared_work(options: Sequence[str]) -> list[SharedWork]:
    """The shared work of a command whose cells need none."""
    return []


@dataclass(frozen=True)
class CellCommand:
    """A command as a sweep runs it.

    Attributes
    ----------
    module : str
        Module holding the functions (imported in the process that runs the cell).
    run : str
        Name in ``module`` of the :data:`CellFunction`.
    shared : str or None
        Name in ``module`` of the :data:`SharedFunction` (``None``: no shared work).
    extra : str or None
        The extra the command needs (a missing one is one line naming the ``pip install``).
    whole_node : bool
        The cell reserves every CPU of the node it runs on (benchmarks, whose
        timings other cells would disturb); otherwise one CPU.
    out_option : str or None
        The command's output-folder option: the engine points it at a folder
        of the cell's own (``None``: the command writes no files of its own).
    """

    module: str
    run: str
    shared: str | None = None
    extra: str | None = None
    whole_node: bool = False
    out_option: str | None = "--out"

    def _attribute(self, name: str, feature: str) -> Callable[..., object]:
        import importlib

        if self.extra is None:
            module = importlib.import_module(self.module)
        else:
            with requires_extra(self.extra, feature):
                module = importlib.import_module(self.module)
        function: Callable[..., object] = getattr(module, name)
        return function

    def cell_function(self, feature: str) -> CellFunction:
        """The function running one cell (its module imported under the command's extra)."""
        function = self._attribute(self.run, feature)
        return function  # type: ignore[return-value]

    def shared_function(self, feature: str) -> SharedFunction:
        """The function listing a cell's shared work."""
        if self.shared is None:
            return no_shared_work
        function = self._attribute(self.shared, feature)
        return function  # type: ignore[return-value]


@dataclass(frozen=True)
class ResolvedCommand:
    """A cell's command words split into the registered command and its options.

    Attributes
    ----------
    name : str
        The entry point's name (``pogox.run``).
    words : tuple of str
        The command's own words (``("pogox", "run")``).
    options : tuple of str
        The rest.
    command : CellCommand
    """

    name: str
    words: tuple[str, ...]
    options: tuple[str, ...]
    command: CellCommand

    @property
    def feature(self) -> str:
        """How messages name the command: ``hybrid-deepc pogox run``."""
        return "hybrid-deepc " + " ".join(self.words)


def registered() -> dict[str, CellCommand]:
    """Every command that can be swept, by entry point name."""
    return {entry.name: entry.load() for entry in entry_points(group=CELL_GROUP)}


def resolve(
    words: Sequence[str], commands: dict[str, CellCommand] | None = None
) -> ResolvedCommand:
    """The registered command that the longest leading words of ``words`` name.

    Raises
    ------
    SweepError
        If no leading words name a registered command (the message lists them).
    """
    commands = registered() if commands is None else commands
    for length in range(len(words), 0, -1):
        name = ".".join(words[:length])
        if name in commands:
            return ResolvedCommand(
                name, tuple(words[:length]), tuple(words[length:]), commands[name]
            )
    known = ", ".join(sorted(name.replace(".", " ") for name in commands)) or "none"
    raise SweepError(f"'{' '.join(words[:2])}' is not a command that can be swept (known: {known})")
