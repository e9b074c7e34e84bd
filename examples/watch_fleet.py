#!/usr/bin/env python3
"""Watch every vehicle of a lawn-swipt SITL with plain pymavlink, as any MAVLink tool would.

    # in one shell: a run whose vehicles also stream to 127.0.0.1:14550
    lawn-swipt run --mavlink-out udpout:127.0.0.1:14550
    # in another:
    python examples/watch_fleet.py --connect udpin:127.0.0.1:14550 --expect 1,2,3

    # or let the script start the SITL itself through the Python API:
    python examples/watch_fleet.py --launch --expect 1,2,3

It listens with ``mavutil.mavlink_connection`` (MAVLink 2, the ``common`` dialect: the
project's own LAWN_* messages, sent only with ``--mavlink-out-dialect lawn``, would show up as
UNKNOWN_<id> and are only counted), follows each
system's HEARTBEAT, GLOBAL_POSITION_INT and LOCAL_POSITION_NED, and prints one JSON report
when every expected system has sent ``--positions`` positions (exit 0) or at ``--timeout``
(exit 1).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # pymavlink's switch to MAVLink 2 framing, read at import
from pymavlink import mavutil


def watch(connect: str, expect: set[int], positions: int, timeout_s: float) -> dict[str, Any]:
    """Listen on ``connect`` until every system in ``expect`` sent ``positions`` positions."""
    conn = mavutil.mavlink_connection(connect, dialect="common", source_system=250, source_component=191)
    seen: dict[int, dict[str, Any]] = {}
    unknown = 0
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            msg = conn.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "BAD_DATA":
                continue
            if kind.startswith("UNKNOWN_"):  # not in common.xml (pymavlink leaves its header empty)
                unknown += 1
                continue
            s = seen.setdefault(msg.get_srcSystem(), {"heartbeats": 0, "positions": 0, "types": set()})
            s["types"].add(kind)
            if kind == "HEARTBEAT":
                s["heartbeats"] += 1
                s["mav_type"] = msg.type
                s["custom_mode"] = msg.custom_mode
            elif kind == "GLOBAL_POSITION_INT":
                s["positions"] += 1
                s["lat_deg"], s["lon_deg"] = msg.lat * 1e-7, msg.lon * 1e-7
                s["relative_alt_m"] = msg.relative_alt * 1e-3
            elif kind == "LOCAL_POSITION_NED":
                s["local_ned"] = {"time_boot_ms": msg.time_boot_ms, "x": msg.x, "y": msg.y, "z": msg.z}
            if expect and all(seen.get(k, {}).get("positions", 0) >= positions for k in expect):
                break
    finally:
        conn.close()
    for s in seen.values():
        s["types"] = sorted(s["types"])
    complete = bool(expect) and all(seen.get(k, {}).get("positions", 0) >= positions for k in expect)
    return {"complete": complete, "unknown_frames": unknown, "systems": {str(k): v for k, v in sorted(seen.items())}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--connect", default=None, help="pymavlink connection string, e.g. udpin:127.0.0.1:14550")
    p.add_argument("--launch", action="store_true", help="start a SITL (lawn-swipt's Python API) streaming to us")
    p.add_argument("--expect", default="1,2,3", help="system ids to wait for (comma-separated)")
    p.add_argument("--positions", type=int, default=20, help="GLOBAL_POSITION_INT per system to wait for")
    p.add_argument("--timeout", type=float, default=60.0, help="give up after this many seconds")
    args = p.parse_args(argv)
    expect = {int(v) for v in args.expect.split(",") if v}
    if args.launch:
        from lawn_swipt.kit import launch_sitl
        from lawn_swipt.ports import reserve_udp_port

        with reserve_udp_port() as port, launch_sitl(vehicles=max(expect), mavlink_out=[port.endpoint("udpout")]):
            report = watch(port.endpoint("udpin"), expect, args.positions, args.timeout)
    elif args.connect:
        report = watch(args.connect, expect, args.positions, args.timeout)
    else:
        p.error("give --connect CONNECTION or --launch")
    json.dump(report, sys.stdout, indent=2)
    print()
    return 0 if report["complete"] else 1


if __name__ == "__main__":
    sys.exit(main())
