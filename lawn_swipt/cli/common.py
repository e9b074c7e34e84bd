"""Argument helpers shared by subcommands."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from protocol.scenario import Scenario
from protocol.scenario_load import load_scenario

__all__ = [
    "FAILSAFE_ACTIONS",
    "FENCE_TYPES",
    "add_mavlink_out_arguments",
    "add_operator_port_argument",
    "add_scenario_argument",
    "add_vehicle_safety_arguments",
    "bind_addresses",
    "check_mavlink_out",
    "check_output_file",
    "check_scheme",
    "check_speedup",
    "fleet_from_args",
    "positive_seconds",
    "scenario_from_args",
    "write_json",
    "writing",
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


def add_mavlink_out_arguments(parser: argparse.ArgumentParser) -> None:
    """``--mavlink-out`` (repeatable) and ``--mavlink-out-dialect common|lawn``."""
    parser.add_argument(
        "--mavlink-out",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="also send every vehicle's telemetry to udpout:HOST:PORT (or udp:), to the last sender to "
        "udpin:HOST:PORT, or to each TCP client of tcpin:HOST:PORT (repeatable; as MAVProxy's --out), e.g. "
        "for MAVProxy or QGC; each output numbers its frames itself",
    )
    parser.add_argument(
        "--mavlink-out-dialect",
        choices=("common", "lawn"),
        default="common",
        help="what --mavlink-out carries: common-dialect messages only (default: every tool decodes every "
        "frame), or the LAWN_* messages too (`lawn-swipt mavlink xml` names the dialect file)",
    )


def check_mavlink_out(args: argparse.Namespace) -> None:
    """Refuse a malformed ``--mavlink-out`` endpoint before anything starts (one line, exit 2)."""
    from lawn_swipt.mavlink_router import parse_out_endpoint

    for endpoint in args.mavlink_out:
        parse_out_endpoint(endpoint)


def bind_addresses(text: str) -> tuple[str, str]:
    """``run --bind HOST[:PORT]``: the GCS's ``HOST:PORT`` (port 0 unless given) and the vehicles' host."""
    from lawn_swipt.errors import UsageError

    host, sep, port = text.rpartition(":") if text.count(":") == 1 or text.startswith("[") else ("", "", "")
    if not sep:
        host, port = text, "0"
    host = host.strip("[]")
    if not host or not port.isdigit() or int(port) > 65535:
        raise UsageError(f"--bind {text!r}: expected HOST or HOST:PORT (e.g. 0.0.0.0 or 127.0.0.1:14600)")
    bracketed = f"[{host}]" if ":" in host else host
    return f"{bracketed}:{int(port)}", host


def check_output_file(option: str, path: str | Path | None) -> None:
    """A one-line UsageError, before any work, for an output file that is a directory (``--json DIR``)."""
    from lawn_swipt.errors import UsageError

    if path is not None and Path(path).is_dir():
        raise UsageError(f"{option} {path}: is a directory, expected a file name")


@contextlib.contextmanager
def writing(option: str, path: str | Path) -> Iterator[None]:
    """Turn an OSError of writing ``path`` (``--plot /proc/x.png``: no such file, permission,
    a full disk) into one line naming the option (UsageError, exit 2)."""
    from lawn_swipt.errors import UsageError

    try:
        yield
    except OSError as exc:
        raise UsageError(f"{option} {path}: cannot write: {exc.strerror or exc}") from None


def check_scheme(scheme: str) -> None:
    """A one-line UsageError for a beamforming scheme the GCS does not have (before anything starts)."""
    from gcs_bs.beamforming.decision import SCHEMES
    from lawn_swipt.errors import UsageError

    if scheme not in SCHEMES:
        raise UsageError(f"--scheme {scheme!r}: expected one of {', '.join(SCHEMES)}")


def check_speedup(speedup: float | None, lockstep: bool) -> None:
    """``--speedup X``: X >= 1 (1 is real time), and only with lockstep (one line otherwise)."""
    import math

    from lawn_swipt.errors import UsageError

    if speedup is None:
        return
    if not (math.isfinite(speedup) and speedup >= 1.0):
        raise UsageError(f"--speedup must be >= 1 (1: real time), got {speedup:g}")
    if not lockstep:
        raise UsageError("--speedup paces a lockstep run: not with --realtime")


def positive_seconds(option: str, value: float | None) -> float | None:
    """``value`` if it is None or finite and > 0, else a one-line UsageError (``--duration -5`` and ``0``)."""
    import math

    from lawn_swipt.errors import UsageError

    if value is not None and not (math.isfinite(value) and value > 0):
        raise UsageError(f"{option} must be > 0 s, got {value:g}")
    return value


def _operator_port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 1 <= port <= 65535 - 64:
        raise argparse.ArgumentTypeError(f"expected a UDP port 1..65471 (PORT+i for each UAS), got {text!r}")
    return port


def add_operator_port_argument(parser: argparse.ArgumentParser) -> None:
    """``--operator-port PORT``: the i-th UAS accepts unsigned commands on PORT+i (``run``, ``fleet``)."""
    parser.add_argument(
        "--operator-port",
        type=_operator_port,
        default=None,
        metavar="PORT",
        help="an operator link for tools that cannot sign (MAVSDK, MAVProxy): the i-th UAS (0-based) accepts "
        "unsigned commands on UDP PORT+i of the vehicles' bind host, never on its BS link (default: none)",
    )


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


def _point(option: str, text: str) -> tuple[float, float]:
    from lawn_swipt.errors import UsageError

    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 2 or not all(map(math.isfinite, values)):
        raise UsageError(f"{option} {text!r}: expected two finite numbers X,Y (metres)")
    return values[0], values[1]


def fleet_from_args(scenario: Scenario, args: argparse.Namespace) -> Scenario:
    """``scenario`` with ``-n K``, ``--start X,Y`` and ``--goal X,Y`` applied (:mod:`protocol.scenario_fleet`)."""
    from protocol.scenario_fleet import resize_fleet

    starts = [_point("--start", t) for t in args.start]
    goals = [_point("--goal", t) for t in args.goal]
    if args.n_uas is None and not starts and not goals:
        return scenario
    return resize_fleet(scenario, args.n_uas, starts, goals, seed=args.seed)


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Load the scenario named by the parsed arguments."""
    return load_scenario(getattr(args, "scenario", None))


def write_json(path: str | Path, payload: Any) -> None:
    """Write ``payload`` as indented JSON, creating parent folders."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(payload, indent=2) + "\n", "utf-8")
