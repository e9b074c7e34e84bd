"""The ``lawn-swipt`` command: where planner, controllers, vehicles and logs are composed.

Each subcommand lives in its own module under ``gcs_bs.cli`` exposing
``register(subparsers)``; heavy imports happen inside the command, not at parser build.
This subpackage is the composition root: the only part of ``gcs_bs`` that imports ``uas_sim``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

from gcs_bs.errors import GcsError
from logs.errors import LogError
from protocol.errors import ProtocolError
from uas_sim.errors import UasSimError

__all__ = ["COMMAND_MODULES", "build_parser", "main"]

#: Subcommand modules, in the order ``--help`` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "gcs_bs.cli.scenario_cmd",
    "gcs_bs.cli.plan_cmd",
    "gcs_bs.cli.track_cmd",
    "gcs_bs.cli.slot_cmd",
    "gcs_bs.cli.sweep_cmd",
    "gcs_bs.cli.run_cmd",
    "gcs_bs.cli.fleet_cmd",
    "gcs_bs.cli.keygen_cmd",
    "gcs_bs.cli.summary_cmd",
    "gcs_bs.cli.log_cmd",
    "gcs_bs.cli.replay_cmd",
    "gcs_bs.cli.verify_cmd",
    "gcs_bs.cli.report_cmd",
    "gcs_bs.cli.export_tlog_cmd",
    "gcs_bs.cli.mavlink_cmd",
    "gcs_bs.cli.bench_cmd",
)

USER_ERRORS = (ProtocolError, GcsError, UasSimError, LogError)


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
