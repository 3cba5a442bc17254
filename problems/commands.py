"""Entry points of the problems' commands (group ``hybrid_deepc.commands``).

Each names the module whose ``register(subparsers)`` adds the command, the
extra it needs beyond the core and its help line (the sub-parser's; see
:class:`hybrid_deepc.cli.Command`).
"""

from hybrid_deepc.cli import Command

LTI_DEMO = Command(
    "problems.lti.demo",
    extra="plot",
    help="fit the data-driven predictors on a random LTI system and plot them",
)
POGOX = Command(
    "problems.pogox.commands",
    extra="pogox",
    help="PogoX in MuJoCo: data, prediction check, DAMP planning, MHE, DAPC closed loops",
)
