"""``lawn-swipt scenario show|default``: print the resolved scenario or the packaged default."""

from __future__ import annotations

import argparse
import json

from lawn_swipt.cli.common import add_scenario_argument, scenario_from_args
from protocol.scenario_load import default_scenario_text, dump_scenario, scenario_to_dict

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("scenario", help="inspect scenarios", description="Inspect scenarios.")
    sub = parser.add_subparsers(dest="scenario_command", metavar="ACTION", required=True)
    show = sub.add_parser(
        "show",
        help="print the fully resolved scenario (checked)",
        description="Load, check and print the fully resolved scenario.",
    )
    add_scenario_argument(show)
    show.add_argument("--json", action="store_true", help="print JSON instead of YAML")
    show.set_defaults(func=_show)
    default = sub.add_parser(
        "default",
        help="print the packaged default scenario with its comments",
        description="Print the paper's Section VI scenario file, a starting point for your own.",
    )
    default.set_defaults(func=_default)


def _show(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    if args.json:
        print(json.dumps(scenario_to_dict(scenario), indent=2))
    else:
        print(dump_scenario(scenario), end="")
    return 0


def _default(args: argparse.Namespace) -> int:
    print(default_scenario_text(), end="")
    return 0
