"""``lawn-swipt replay RUN_DIR --to udpout:HOST:PORT``: re-send the vehicles' recorded MAVLink with its timing."""

from __future__ import annotations

import argparse
import sys

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "replay",
        help="re-send a run's recorded vehicle MAVLink to a MAVLink tool (MAVProxy, QGC)",
        description="Re-send what the vehicles of a recorded run sent to the GCS, datagram by datagram, paced by "
        "SIMULATION time (the lockstep wall clock is compressed): at --speed 1 the flight plays at real "
        "speed. Point MAVProxy/QGC at the address (e.g. mavproxy.py --master udpin:127.0.0.1:14550). "
        "Ctrl-C stops cleanly.",
    )
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument(
        "--to",
        default="udpout:127.0.0.1:14550",
        metavar="udpout:HOST:PORT",
        help="where to send (default udpout:127.0.0.1:14550)",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="time scale: 2 plays twice as fast; inf sends as fast as possible (default 1)",
    )
    p.add_argument("--start", type=float, default=None, metavar="S", help="from this sim time (s)")
    p.add_argument("--end", type=float, default=None, metavar="S", help="up to this sim time (s)")
    p.add_argument("--vehicle", type=int, default=None, metavar="ID", help="only this UAS (MAVLink system id)")
    p.set_defaults(func=_replay)


def _replay(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from logs import open_run
    from logs.errors import LogUserError
    from logs.replay import replay, select_frames
    from protocol.mavlink import UdpTransport, parse_endpoint

    endpoint = parse_endpoint(args.to)
    if endpoint.mode != "udpout":
        raise LogUserError(f"--to {args.to}: replay sends, give udpout:HOST:PORT (the tool listens with udpin)")
    run = open_run(args.run_dir)
    for f in run.files:
        if f.error:
            print(
                f"lawn-swipt replay: warning: {f.path.name} read partially ({f.messages_read} messages, "
                f"{f.bytes_read}/{f.file_size_bytes} bytes): {f.error}",
                file=sys.stderr,
            )
    frames = select_frames(run, args.vehicle, args.start, args.end)
    if not frames:
        raise LogUserError(f"{args.run_dir}: no frames in the chosen window")
    with (
        UdpTransport.from_endpoint(endpoint) as transport,
        tqdm(total=len(frames), unit="dgram", desc="replaying", leave=False, disable=None) as bar,
    ):
        result = replay(frames, transport.sendto, args.speed, progress=lambda n: bar.update(n - bar.n))
    state = "interrupted" if result.interrupted else "done"
    print(
        f"replay {state}: {result.datagrams_sent}/{result.datagrams_total} datagrams, {result.frames_sent} frames "
        f"to {endpoint} in {result.wall_time_s:.1f} s (sim span {result.sim_span_s:.1f} s at x{args.speed:g}; "
        f"max lateness {result.max_late_s * 1e3:.1f} ms; {result.send_failures} refused)"
    )
    return 130 if result.interrupted else 0
