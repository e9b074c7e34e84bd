"""What every lawn-swipt process does the same way at start: address arguments, the
scenario with a seed override, and the ready file that tells a launcher where it listens."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from protocol.scenario import Scenario
from protocol.scenario_load import load_scenario, with_overrides

__all__ = ["host_port", "load_run_scenario", "write_ready_file"]


def host_port(text: str) -> tuple[str, int]:
    """An argparse type for ``HOST:PORT`` (port 0 asks for an ephemeral one)."""
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or int(port) > 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host.strip("[]"), int(port)


def load_run_scenario(path: str | Path | None, seed: int | None) -> Scenario:
    """The scenario of a run, with ``seed`` replacing the file's seed when given."""
    scenario = load_scenario(path)
    return scenario if seed is None else with_overrides(scenario, {"seed": seed})


def write_ready_file(path: Path, address: tuple[str, int]) -> None:
    """Atomically write ``{"host": ..., "port": ...}`` once the process listens."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps({"host": address[0], "port": address[1]}))
    tmp.replace(path)
