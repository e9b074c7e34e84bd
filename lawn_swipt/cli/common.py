"""Argument helpers shared by subcommands."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from protocol.scenario import Scenario
from protocol.scenario_load import load_scenario

__all__ = ["add_scenario_argument", "scenario_from_args", "write_json"]


def add_scenario_argument(parser: argparse.ArgumentParser, *, positional: bool = True) -> None:
    """Add the scenario file argument (the packaged paper scenario when omitted)."""
    help_text = "scenario YAML file (default: the paper's Section VI scenario)"
    if positional:
        parser.add_argument("scenario", nargs="?", default=None, metavar="FILE", help=help_text)
    else:
        parser.add_argument("--scenario", default=None, metavar="FILE", help=help_text)


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Load the scenario named by the parsed arguments."""
    return load_scenario(getattr(args, "scenario", None))


def write_json(path: str | Path, payload: Any) -> None:
    """Write ``payload`` as indented JSON, creating parent folders."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(payload, indent=2) + "\n", "utf-8")
