"""Entry points of the problems' commands (group ``hybrid_deepc.commands``).

Each names the module whose ``register(subparsers)`` adds the command and the
extra it needs beyond the core (see :class:`hybrid_deepc.cli.Command`).
"""

from hybrid_deepc.cli import Command

LTI_DEMO = Command("problems.lti.demo", extra="plot")
POGOX = Command("problems.pogox.commands", extra="pogox")
