"""Argument helpers shared by subcommands."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from protocol.scenario import Scenario
from protocol.scenario_load import load_scenario

__all__ = [
    "FAILSAFE_ACTIONS",
    "FENCE_TYPES",
    "add_scenario_argument",
    "add_vehicle_safety_arguments",
    "scenario_from_args",
    "write_json",
]

#: as :data:`uas_sim.geofence.FENCE_TYPES` and :data:`uas_sim.failsafe.FAILSAFE_ACTIONS` (kept
#: here so the CLI does not import the vehicle at start-up; tests/test_failsafe.py checks they agree)
FENCE_TYPES = ("nfz", "all", "off")
FAILSAFE_ACTIONS = ("hold", "land", "rtl")


def add_scenario_argument(parser: argparse.ArgumentParser, *, positional: bool = True) -> None:
    """Add the scenario file argument (the packaged paper scenario when omitted)."""
    help_text = "scenario YAML file (default: the paper's Section VI scenario)"
    if positional:
        parser.add_argument("scenario", nargs="?", default=None, metavar="FILE", help=help_text)
    else:
        parser.add_argument("--scenario", default=None, metavar="FILE", help=help_text)


def add_vehicle_safety_arguments(parser: argparse.ArgumentParser) -> None:
    """``--fence`` and ``--failsafe-action``, passed to every vehicle (``python -m uas_sim``)."""
    parser.add_argument(
        "--fence",
        choices=FENCE_TYPES,
        default="nfz",
        help="what the vehicles' geofence keeps: the NFZs (default), the NFZs and the airspace edge (all), nothing",
    )
    parser.add_argument(
        "--failsafe-action",
        choices=FAILSAFE_ACTIONS,
        default="hold",
        help="what a vehicle cut off from the GCS does: loiter clear of the zones (hold, default), "
        "land where clear (land), return to its start and land (rtl)",
    )


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Load the scenario named by the parsed arguments."""
    return load_scenario(getattr(args, "scenario", None))


def write_json(path: str | Path, payload: Any) -> None:
    """Write ``payload`` as indented JSON, creating parent folders."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(payload, indent=2) + "\n", "utf-8")
