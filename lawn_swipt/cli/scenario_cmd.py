"""``lawn-swipt scenario show|default|random``: print the resolved scenario, the packaged default,
or a random scenario of the corpus (:mod:`protocol.scenario_random`)."""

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
    rand = sub.add_parser(
        "random",
        help="write a random scenario of the corpus's geometry classes (same seed, same file)",
        description="Write a valid, commented random scenario whose geometry covers, on purpose, the "
        "classes that are hard to plan and fly (see docs/corpus.md); unset options are drawn from the seed.",
    )
    rand.add_argument("--seed", type=int, required=True, help="the generator's seed (also the scenario's seed)")
    rand.add_argument("--uas", type=int, default=None, metavar="K", help="number of UAS (default: drawn)")
    rand.add_argument("--static", type=int, default=None, metavar="N", help="background static zones (default: drawn)")
    rand.add_argument("--moving", type=int, default=None, metavar="N", help="background moving zones (default: drawn)")
    rand.add_argument(
        "--airspace-m", type=float, default=None, metavar="L", help="square airspace side (default: drawn)"
    )
    rand.add_argument(
        "--class",
        dest="classes",
        action="extend",
        nargs="+",
        default=None,
        metavar="C",
        help="build these classes (default: drawn): " + ", ".join(_classes()),
    )
    rand.add_argument("-o", "--output", default=None, metavar="FILE", help="write here (default: stdout)")
    rand.set_defaults(func=_random)


def _show(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    if args.json:
        print(json.dumps(scenario_to_dict(scenario), indent=2))
    else:
        print(dump_scenario(scenario), end="")
    return 0


def _classes() -> tuple[str, ...]:
    from protocol.scenario_random import CLASSES

    return CLASSES


def _random(args: argparse.Namespace) -> int:
    from pathlib import Path

    from lawn_swipt.errors import UsageError
    from protocol.scenario_random import RandomScenarioOptions, random_scenario_yaml

    options = RandomScenarioOptions(
        seed=args.seed,
        n_uas=args.uas,
        n_static=args.static,
        n_moving=args.moving,
        airspace_m=args.airspace_m,
        classes=None if args.classes is None else tuple(args.classes),
    )
    text = random_scenario_yaml(options)
    if args.output is None:
        print(text, end="")
    else:
        try:
            Path(args.output).write_text(text, "utf-8")
        except OSError as exc:
            raise UsageError(f"cannot write {args.output}: {exc.strerror or exc}") from None
    return 0


def _default(args: argparse.Namespace) -> int:
    print(default_scenario_text(), end="")
    return 0
