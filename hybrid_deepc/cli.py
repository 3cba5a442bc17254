"""The ``hybrid-deepc`` command.

Subcommands are plug-ins: each is a :class:`Command` named by an entry point of
the group ``hybrid_deepc.commands`` (see ``pyproject.toml``). A command's
module has a function ``register(subparsers)`` that adds one sub-parser and
sets its ``handler`` default to a function ``handler(args) -> int`` that
returns the exit status. The library layers never import the problem or
benchmark packages; the command discovers them.

A command's module is imported, and its handler run, under
:func:`~hybrid_deepc.extras.requires_extra` for the command's extra: without
that extra installed the command stays listed and fails with
:class:`~hybrid_deepc.errors.MissingExtraError`, one line naming the
``pip install`` that provides it.

Only the module of the command being run is imported: the others are listed
(``hybrid-deepc --help``) with the one-line help their :class:`Command`
declares, and a missing extra is found without importing anything
(:func:`~hybrid_deepc.extras.missing_module`). A command declared without a
help line has its module imported on every call.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Collection, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from functools import partial
from importlib.metadata import entry_points

from hybrid_deepc import __version__
from hybrid_deepc.errors import HybridDeepcError, MissingExtraError
from hybrid_deepc.extras import missing_module, requires_extra
from hybrid_deepc.threads import single_blas_thread

COMMAND_GROUP = "hybrid_deepc.commands"

Register = Callable[["argparse._SubParsersAction[argparse.ArgumentParser]"], None]


@dataclass(frozen=True)
class Command:
    """What an entry point of ``hybrid_deepc.commands`` names: a module and its extra.

    Attributes
    ----------
    module : str
        Module with the ``register(subparsers)`` function, imported only when
        the command is run (or when ``help`` is None).
    extra : str or None
        The extra the command needs beyond the core (``None``: the core only).
    help : str or None
        The command's one-line help for ``hybrid-deepc --help``, the same as
        its sub-parser's; None imports the module on every call to read it.
    """

    module: str
    extra: str | None = None
    help: str | None = None

    def guard(self, name: str) -> AbstractContextManager[None]:
        """A context in which a missing package of the extra raises MissingExtraError."""
        if self.extra is None:
            return nullcontext()
        return requires_extra(self.extra, f"hybrid-deepc {name}")

    def load(self, name: str) -> Register:
        """The module's ``register`` function (``name``: the command, for the message)."""
        with self.guard(name):
            module = importlib.import_module(self.module)
        register: Register = module.register
        return register

    def missing(self, name: str) -> MissingExtraError | None:
        """The error running command ``name`` would raise for a missing extra (None: installed).

        Found without importing the module (see :func:`~hybrid_deepc.extras.missing_module`).
        """
        if self.extra is None or (module := missing_module(self.extra)) is None:
            return None
        return MissingExtraError(self.extra, module, f"hybrid-deepc {name}")


def build_parser(commands: Collection[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser with every registered subcommand.

    Parameters
    ----------
    commands : collection of str, optional
        The commands whose modules are imported and registered in full (the
        one about to run); the others get a placeholder with their declared
        help. None: every command in full (the whole command line, e.g. to
        document it).
    """
    parser = argparse.ArgumentParser(
        prog="hybrid-deepc",
        description="Hybrid data-driven predictive control: predictors, contact-aware MPC, "
        "PogoX problems and solver benchmarks.",
    )
    parser.add_argument("--version", action="version", version=f"hybrid-deepc {__version__}")
    subparsers = parser.add_subparsers(title="commands", metavar="COMMAND")
    for entry in sorted(entry_points(group=COMMAND_GROUP), key=lambda e: e.name):
        command: Command = entry.load()
        if commands is not None and entry.name not in commands and command.help is not None:
            add_listed(subparsers, entry.name, command.help, command.missing(entry.name))
            continue
        try:
            register = command.load(entry.name)
        except MissingExtraError as missing:
            add_unavailable(subparsers, entry.name, missing)
            continue
        known = set(subparsers.choices)
        register(subparsers)
        for added in set(subparsers.choices) - known:
            subparsers.choices[added].set_defaults(extra_guard=partial(command.guard, added))
    return parser


def add_listed(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
    name: str,
    help: str,
    missing: MissingExtraError | None,
) -> None:
    """List command ``name``, not run this time, with its ``help`` (and its missing extra)."""
    if missing is not None:
        add_unavailable(subparsers, name, missing, help)
    else:
        subparsers.add_parser(name, help=help, add_help=False)


def add_unavailable(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
    name: str,
    missing: MissingExtraError,
    help: str | None = None,
) -> None:
    """Add command ``name`` whose module needs an extra that is not installed.

    It is listed with its ``help`` line, when declared, and the missing extra; it
    takes any arguments and fails with ``missing`` (one line, exit status 2).
    """
    parser = subparsers.add_parser(
        name,
        help=f"(not installed) {missing}" if help is None else f"{help} (not installed: {missing})",
        add_help=False,
        prefix_chars="\0",  # no options: every argument, "--help" included, is taken as is
    )
    parser.add_argument("arguments", nargs="*", help=argparse.SUPPRESS)

    def fail(args: argparse.Namespace) -> int:
        raise missing

    parser.set_defaults(handler=fail)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    Library errors (:class:`HybridDeepcError`, a missing extra among them) are
    printed as one line on stderr with exit status 2 instead of a traceback.
    """
    arguments = sys.argv[1:] if argv is None else list(argv)
    command = next((argument for argument in arguments if not argument.startswith("-")), None)
    parser = build_parser([] if command is None else [command])
    args = parser.parse_args(arguments)
    handler = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 0
    try:
        # small dense algebra: one BLAS thread, and results independent of the machine's count
        with single_blas_thread(), getattr(args, "extra_guard", nullcontext)():
            return int(handler(args))
    except HybridDeepcError as error:
        print(f"hybrid-deepc: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
