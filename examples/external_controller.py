#!/usr/bin/env python3
"""Fly one vehicle of a lawn-swipt SITL from outside with SET_POSITION_TARGET_LOCAL_NED
acceleration setpoints, while the base station keeps flying the others.

    lawn-swipt run --mavlink-out udpout:127.0.0.1:14551 --out runs/ext &
    python examples/external_controller.py --connect 127.0.0.1:14551 --uas 2 \\
        --goal 250,300 --key-file runs/ext/signing.key

    # or start the SITL here through the Python API:
    python examples/external_controller.py --launch --uas 2 --goal 250,300

The script listens where the vehicles stream their telemetry, takes UAS ``--uas``'s
LOCAL_POSITION_NED (north, east, down) and answers each one with an acceleration setpoint
(type_mask: position, velocity and yaw ignored) sent back to the address that vehicle
streams from. The law is velocity tracking: the desired velocity points at the goal at
``--speed`` (slowing within ``--slow-radius``), and the acceleration is ``--gain`` times the
velocity error, clipped to ``--max-accel``. The vehicle obeys a setpoint for 0.5 s of
simulation time and overrides the BS's command meanwhile (its HEARTBEAT says OFFBOARD).
Setpoints are protected messages under the run's signing policy: give the run's key file
(``<run>/signing.key``), and the script signs them as MAVLink 2 requires.

It stops after ``--seconds`` of the vehicle's simulation time from the first position it
saw (or at ``--timeout`` of wall time) and prints a JSON report: setpoints sent, first and last position, distance to
the goal.
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import sys
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

# SET_POSITION_TARGET_LOCAL_NED.type_mask: ignore position (1|2|4), velocity (8|16|32),
# yaw (1024) and yaw rate (2048): only the acceleration (bits 6-8 clear) is used.
ACCEL_ONLY = 1 | 2 | 4 | 8 | 16 | 32 | 1024 | 2048
MAVLINK_EPOCH_S = 1420070400  # 2015-01-01, the origin of MAVLink 2 signing timestamps


def read_key(path: str | Path) -> bytes:
    """A lawn-swipt key file: 64 hex digits on one line (``lawn-swipt keygen``) or 32 raw bytes."""
    raw = Path(path).read_bytes()
    key = raw if len(raw) == 32 else bytes.fromhex(raw.decode("ascii").strip())
    if len(key) != 32:
        raise SystemExit(f"{path}: a signing key is 32 bytes")
    return key


def accel_command(
    pos_ne: tuple[float, float],
    vel_ne: tuple[float, float],
    goal_ne: tuple[float, float],
    speed_mps: float,
    slow_radius_m: float,
    gain_per_s: float,
    max_accel_mps2: float,
) -> tuple[float, float]:
    """North/east acceleration (m/s^2) that steers the velocity toward the goal."""
    dn, de = goal_ne[0] - pos_ne[0], goal_ne[1] - pos_ne[1]
    dist = math.hypot(dn, de)
    want = speed_mps * min(1.0, dist / slow_radius_m) if dist > 1e-9 else 0.0
    vn_des, ve_des = (want * dn / dist, want * de / dist) if dist > 1e-9 else (0.0, 0.0)
    an, ae = gain_per_s * (vn_des - vel_ne[0]), gain_per_s * (ve_des - vel_ne[1])
    norm = math.hypot(an, ae)
    if norm > max_accel_mps2:
        an, ae = an * max_accel_mps2 / norm, ae * max_accel_mps2 / norm
    return an, ae


def fly(
    listen: tuple[str, int],
    uas: int,
    goal_xy: tuple[float, float],
    key: bytes | None,
    seconds: float,
    timeout_s: float,
    speed_mps: float = 10.0,
    slow_radius_m: float = 30.0,
    gain_per_s: float = 1.0,
    max_accel_mps2: float = 3.0,
) -> dict[str, Any]:
    """Control UAS ``uas`` toward ``goal_xy`` (paper plane: x east, y north) for ``seconds`` of sim time
    from the first position seen."""
    goal_ne = (goal_xy[1], goal_xy[0])  # paper (x east, y north) -> NED (north, east)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(listen)
    sock.settimeout(0.2)
    rx = mavlink2.MAVLink(None)
    rx.robust_parsing = True
    tx = mavlink2.MAVLink(None, srcSystem=254, srcComponent=191)  # an offboard computer, not the GCS (255)
    if key is not None:
        tx.signing.secret_key = key
        tx.signing.link_id = 2
        tx.signing.sign_outgoing = True
        tx.signing.timestamp = int((time.time() - MAVLINK_EPOCH_S) * 1e5)
    sent: list[dict[str, Any]] = []
    first = last = None
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            try:
                data, addr = sock.recvfrom(65535)
            except TimeoutError:
                continue
            for msg in rx.parse_buffer(data) or []:
                if msg.get_type() != "LOCAL_POSITION_NED" or msg.get_srcSystem() != uas:
                    continue
                t_s = msg.time_boot_ms / 1000.0
                pos = (float(msg.x), float(msg.y))
                first = first or {"t_s": t_s, "north_m": pos[0], "east_m": pos[1]}
                last = {"t_s": t_s, "north_m": pos[0], "east_m": pos[1]}
                if t_s - first["t_s"] >= seconds:
                    return _report(uas, goal_xy, sent, first, last, True)
                an, ae = accel_command(
                    pos, (float(msg.vx), float(msg.vy)), goal_ne, speed_mps, slow_radius_m, gain_per_s, max_accel_mps2
                )
                sp = tx.set_position_target_local_ned_encode(
                    msg.time_boot_ms,
                    uas,
                    1,
                    mavlink2.MAV_FRAME_LOCAL_NED,
                    ACCEL_ONLY,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                    an,
                    ae,
                    0,
                    0,
                    0,
                )
                sock.sendto(sp.pack(tx), addr)  # back to the address this vehicle streams from
                sent.append({"time_boot_ms": msg.time_boot_ms, "afx": an, "afy": ae})
    finally:
        sock.close()
    return _report(uas, goal_xy, sent, first, last, False)


def _report(
    uas: int, goal_xy: tuple[float, float], sent: list[dict[str, Any]], first: Any, last: Any, complete: bool
) -> dict[str, Any]:
    def dist(p: Any) -> float:
        return math.hypot(p["east_m"] - goal_xy[0], p["north_m"] - goal_xy[1]) if p else math.nan

    return {
        "complete": complete,
        "uas": uas,
        "goal_xy_m": list(goal_xy),
        "setpoints": sent,
        "first": first,
        "last": last,
        "first_distance_m": dist(first),
        "last_distance_m": dist(last),
    }


def _host_port(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    return host or "127.0.0.1", int(port)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--connect", default=None, metavar="HOST:PORT", help="where the vehicles stream (we bind it)")
    p.add_argument("--launch", action="store_true", help="start a SITL (lawn-swipt's Python API) streaming to us")
    p.add_argument("--uas", type=int, default=2, help="system id of the vehicle to fly")
    p.add_argument("--goal", default="250,300", metavar="X,Y", help="goal in the paper plane (m, x east, y north)")
    p.add_argument("--key-file", default=None, help="the run's signing key file (needed when signing is on)")
    p.add_argument("--seconds", type=float, default=12.0, help="simulation seconds to fly")
    p.add_argument("--timeout", type=float, default=90.0, help="wall seconds at most")
    p.add_argument("--speed", type=float, default=10.0, help="speed toward the goal (m/s)")
    p.add_argument("--max-accel", type=float, default=3.0, help="acceleration bound (m/s^2)")
    p.add_argument("--setpoints", action="store_true", help="list every setpoint in the report")
    args = p.parse_args(argv)
    gx, gy = (float(v) for v in args.goal.split(","))
    if args.launch:
        from lawn_swipt.kit import launch_sitl
        from lawn_swipt.ports import reserve_udp_port

        with (
            reserve_udp_port() as port,
            launch_sitl(duration_s=args.seconds + 2.0, mavlink_out=[port.endpoint("udpout")]) as sitl,
        ):
            key = read_key(sitl.key_file) if sitl.key_file is not None else None
            report = fly(
                ("127.0.0.1", port.port),
                args.uas,
                (gx, gy),
                key,
                args.seconds,
                args.timeout,
                args.speed,
                max_accel_mps2=args.max_accel,
            )
        report["run_dir"] = str(sitl.run_dir)
    elif args.connect:
        key = read_key(args.key_file) if args.key_file else None
        report = fly(
            _host_port(args.connect),
            args.uas,
            (gx, gy),
            key,
            args.seconds,
            args.timeout,
            args.speed,
            max_accel_mps2=args.max_accel,
        )
    else:
        p.error("give --connect HOST:PORT or --launch")
    if not args.setpoints:
        report["setpoints"] = len(report["setpoints"])
    json.dump(report, sys.stdout, indent=2)
    print()
    return 0 if report["complete"] else 1


if __name__ == "__main__":
    sys.exit(main())
