"""``lawn-swipt export-tlog RUN_DIR -o run.tlog``: the run's MAVLink as a telemetry log for MAVLink tools."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "export-tlog",
        help="write a run's MAVLink frames as a .tlog (mavlogdump, MAVExplorer)",
        description="Write the MAVLink frames of a run as a telemetry log: an 8-byte big-endian microsecond "
        "timestamp (run start + simulation time) before each raw frame. Holds what the vehicles sent "
        "and, unless --vehicles-only, what the GCS sent to them.",
    )
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="FILE.tlog")
    p.add_argument("--vehicle", type=int, default=None, metavar="ID", help="only this UAS's link")
    p.add_argument("--vehicles-only", action="store_true", help="leave out the GCS's frames")
    p.add_argument("--start", type=float, default=None, metavar="S", help="from this sim time (s)")
    p.add_argument("--end", type=float, default=None, metavar="S", help="up to this sim time (s)")
    p.set_defaults(func=_export)


def _export(args: argparse.Namespace) -> int:
    from logs import open_run
    from logs.tlog import write_tlog

    run = open_run(args.run_dir)
    for f in run.files:
        if f.error:
            print(
                f"lawn-swipt export-tlog: warning: {f.path.name} read partially ({f.messages_read} messages, "
                f"{f.bytes_read}/{f.file_size_bytes} bytes): {f.error}",
                file=sys.stderr,
            )
    res = write_tlog(run, args.output, args.vehicle, args.vehicles_only, args.start, args.end)
    span = (res.last_usec - res.first_usec) * 1e-6
    print(
        f"{res.path}: {res.frames} frames, {res.bytes_written} bytes, {span:.1f} s"
        + (f"; {res.skipped_bytes} bytes of broken frames skipped" if res.skipped_bytes else "")
    )
    return 0
