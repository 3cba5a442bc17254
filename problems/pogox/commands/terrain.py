"""``hybrid-deepc pogox terrain``: a terrain's energy loss per contact and its ringing.

Drops the robot without thrust and measures the first contact
(:mod:`problems.pogox.robot.response`); ``--terrain all`` measures every terrain.
"""

from __future__ import annotations

import argparse
import json

from problems.pogox.commands.options import terrain_from_args
from problems.pogox.robot.response import terrain_response
from problems.pogox.robot.terrains import TERRAINS, make_terrain


def run(args: argparse.Namespace) -> int:
    """Handler of ``pogox terrain``."""
    if args.terrain == "all":
        terrains = [make_terrain(name) for name in TERRAINS]
    else:
        terrains = [terrain_from_args(args)]
    responses = [terrain_response(terrain, apex=args.apex) for terrain in terrains]
    if args.json:
        print(json.dumps([response.report() for response in responses]))
        return 0
    print("| terrain | energy lost per contact | ringing (Hz) | damping ratio | next apex (m) |")
    print("|---|---|---|---|---|")
    for r in responses:
        ring = "none" if r.ringing_hz is None else f"{r.ringing_hz:.1f}"
        zeta = "-" if r.damping_ratio is None else f"{r.damping_ratio:.3f}"
        print(f"| {r.terrain} | {r.energy_loss:.3f} | {ring} | {zeta} | {r.apexes[1]:.3f} |")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``pogox terrain`` subcommand."""
    parser = subparsers.add_parser(
        "terrain", help="a terrain's energy lost per contact and its ringing after liftoff"
    )
    parser.add_argument(
        "--terrain", default="all", choices=["all", *sorted(TERRAINS)], help="default: all"
    )
    parser.add_argument(
        "--terrain-param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a terrain parameter (repeatable)",
    )
    parser.add_argument("--apex", type=float, default=1.3, help="drop height (m)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.set_defaults(handler=run)
