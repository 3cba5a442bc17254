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
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from functools import partial
from importlib.metadata import entry_points

from hybrid_deepc import __version__
from hybrid_deepc.errors import HybridDeepcError, MissingExtraError
from hybrid_deepc.extras import requires_extra

COMMAND_GROUP = "hybrid_deepc.commands"

Register = Callable[["argparse._SubParsersAction[argparse.ArgumentParser]"], None]


@dataclass(frozen=True)
class Command:
    """What an entry point of ``hybrid_deepc.commands`` names: a module and its extra.

    Attributes
    ----------
    module : str
        Module with the ``register(subparsers)`` function, imported only when
        the command line is built.
    extra : str or None
        The extra the command needs beyond the core (``None``: the core only).
    """

    module: str
    extra: str | None = None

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


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="hybrid-deepc",
        description="Hybrid data-driven predictive control: predictors, contact-aware MPC, "
        "PogoX problems and solver benchmarks.",
    )
    parser.add_argument("--version", action="version", version=f"hybrid-deepc {__version__}")
    subparsers = parser.add_subparsers(title="commands", metavar="COMMAND")
    for entry in sorted(entry_points(group=COMMAND_GROUP), key=lambda e: e.name):
        command: Command = entry.load()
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


def add_unavailable(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
    name: str,
    missing: MissingExtraError,
) -> None:
    """Add command ``name`` whose module needs an extra that is not installed.

    It takes any arguments and fails with ``missing`` (one line, exit status 2).
    """
    parser = subparsers.add_parser(
        name,
        help=f"(not installed) {missing}",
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
    parser = build_parser()
    args = parser.parse_args(argv)
    handler = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 0
    try:
        with getattr(args, "extra_guard", nullcontext)():
            return int(handler(args))
    except HybridDeepcError as error:
        print(f"hybrid-deepc: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
