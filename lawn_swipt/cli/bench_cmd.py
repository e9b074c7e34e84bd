"""``lawn-swipt bench TARGET``: speed measurements, kept out of the unit tests.

A small registry of named targets: each is a module listed in :data:`BENCH_TARGETS`
exposing ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``; add a
target by adding its module here. Heavy imports happen inside ``run``.
"""

from __future__ import annotations

import argparse
import importlib

__all__ = ["BENCH_TARGETS", "register"]

#: Target modules, in the order ``lawn-swipt bench --help`` lists them.
BENCH_TARGETS: tuple[str, ...] = (
    "lawn_swipt.bench.mpc",
    "lawn_swipt.bench.slot",
    "lawn_swipt.bench.run",
    "lawn_swipt.bench.campaign",
)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "bench", help="speed benchmarks (MPC solve, ...)", description="Measure the speed targets of the project."
    )
    targets = parser.add_subparsers(dest="bench_target", metavar="TARGET", required=True)
    for name in BENCH_TARGETS:
        module = importlib.import_module(name)
        sub = targets.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(sub)
        sub.set_defaults(func=module.run)
