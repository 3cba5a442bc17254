"""The ``hybrid-deepc`` command.

Subcommands are plug-ins: each is a function ``register(subparsers)`` named by
an entry point of the group ``hybrid_deepc.commands`` (see ``pyproject.toml``).
``register`` adds one sub-parser and sets its ``handler`` default to a function
``handler(args) -> int`` that returns the exit status. The library layers never
import the problem or benchmark packages; the command discovers them.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from importlib.metadata import entry_points

from hybrid_deepc import __version__
from hybrid_deepc.errors import HybridDeepcError

COMMAND_GROUP = "hybrid_deepc.commands"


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
        entry.load()(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    Library errors (:class:`HybridDeepcError`) are printed as one line on
    stderr with exit status 2 instead of a traceback.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    handler = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 0
    try:
        return int(handler(args))
    except HybridDeepcError as error:
        print(f"hybrid-deepc: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
