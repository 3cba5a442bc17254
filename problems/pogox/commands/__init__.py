"""The ``hybrid-deepc pogox`` command group.

Each feature module contributes one subcommand through a function
``register(pogox_subparsers)``; adding a feature (plan, estimate, run,
compare, ...) means adding its ``register`` to :data:`SUBCOMMANDS`.
"""

from __future__ import annotations

import argparse

from problems.commands import POGOX
from problems.pogox.commands import collect, estimate, plan, predict, run, study, terrain

SUBCOMMANDS = (
    collect.register,
    predict.register,
    plan.register,
    estimate.register,
    run.register_run,
    run.register_compare,
    terrain.register,
    study.register,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``pogox`` command and its subcommands (entry point of ``hybrid_deepc.commands``)."""
    parser = subparsers.add_parser("pogox", help=POGOX.help)
    pogox_subparsers = parser.add_subparsers(title="pogox commands", metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(pogox_subparsers)

    def show_help(args: argparse.Namespace) -> int:
        parser.print_help()
        return 0

    parser.set_defaults(handler=show_help)
