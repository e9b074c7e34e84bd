"""The ``lawn-swipt`` command: where planner, controllers, vehicles and logs are composed.

Each subcommand lives in its own module under ``lawn_swipt.cli`` exposing
``register(subparsers)``; heavy imports happen inside the command, not at parser build.

"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from gcs_bs.errors import GcsError
from lawn_swipt.errors import LawnSwiptError
from logs.errors import LogError
from protocol.errors import ProtocolError
from uas_sim.errors import UasSimError

__all__ = ["COMMAND_MODULES", "build_parser", "main"]

#: Subcommand modules, in the order ``--help`` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "lawn_swipt.cli.scenario_cmd",
    "lawn_swipt.cli.plan_cmd",
    "lawn_swipt.cli.track_cmd",
    "lawn_swipt.cli.slot_cmd",
    "lawn_swipt.cli.sweep_cmd",
    "lawn_swipt.cli.run_cmd",
    "lawn_swipt.cli.fleet_cmd",
    "lawn_swipt.cli.keygen_cmd",
    "lawn_swipt.cli.summary_cmd",
    "lawn_swipt.cli.log_cmd",
    "lawn_swipt.cli.replay_cmd",
    "lawn_swipt.cli.verify_cmd",
    "lawn_swipt.cli.report_cmd",
    "lawn_swipt.cli.export_tlog_cmd",
    "lawn_swipt.cli.mavlink_cmd",
    "lawn_swipt.cli.bench_cmd",
)

USER_ERRORS = (ProtocolError, GcsError, UasSimError, LogError, LawnSwiptError)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="lawn-swipt",
        description="MAVLink SITL bridge for 'LAWNs Meet SWIPT': plan, control, beamform, fly, log.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``lawn-swipt``; returns the exit status (2 for user errors, with one line on stderr)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except USER_ERRORS as exc:
        print(f"lawn-swipt {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lawn-swipt {args.command}: interrupted", file=sys.stderr)
        return 130
