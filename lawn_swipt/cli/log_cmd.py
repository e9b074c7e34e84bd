"""``lawn-swipt log info|cat RUN_DIR``: summarise a run directory, or print its merged records."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from logs.reader import LogRecord

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "log", help="inspect MCAP run logs", description="Inspect the MCAP files of a run directory."
    )
    sub = parser.add_subparsers(dest="log_command", metavar="ACTION", required=True)
    info = sub.add_parser(
        "info",
        help="files, finished or not, messages and topics of a run",
        description="Summarise a run: per file whether it was closed cleanly, how much was read, topics.",
    )
    info.add_argument("run_dir", metavar="RUN_DIR")
    info.add_argument("--json", action="store_true", help="print JSON")
    info.set_defaults(func=_info)
    cat = sub.add_parser(
        "cat",
        help="print the merged records as JSON lines",
        description="Print every record of the run in time order, one JSON object a line.",
    )
    cat.add_argument("run_dir", metavar="RUN_DIR")
    cat.add_argument("--topic", action="append", default=None, help="only this topic (repeatable)")
    cat.add_argument("--limit", type=int, default=None, help="stop after N records")
    cat.set_defaults(func=_cat)


def _info(args: argparse.Namespace) -> int:
    from logs import open_run

    log = open_run(args.run_dir)
    if log.scenario is None:  # MCAP files, but none of ours (e.g. a folder of other recordings)
        from logs.errors import LogUserError

        raise LogUserError(f"{args.run_dir}: no scenario metadata in any MCAP file: not a lawn-swipt run")
    files: list[dict[str, Any]] = [
        {
            "file": f.path.name,
            "process": f.process,
            "finished": f.finished,
            "messages": f.messages_read,
            "bytes_read": f.bytes_read,
            "file_bytes": f.file_size_bytes,
            "stopped_by": f.error,
            "topics": sorted(f.topics),
            "fbl_formula": f.metadata.get("run", {}).get("fbl_formula"),
            "mavlink_rejected": f.mavlink_stats.rejected,
            "dialect_mismatch": f.dialect_mismatch,
        }
        for f in log.files
    ]
    scenario = log.scenario or {}
    summary = {
        "run_dir": str(log.run_dir),
        "finished": log.finished,
        "messages": log.message_count,
        "scenario": scenario.get("name"),
        "seed": scenario.get("seed"),
        "files": files,
    }
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(
        f"{summary['run_dir']}: {log.message_count} messages, scenario {summary['scenario']} seed {summary['seed']}, "
        f"{'finished' if log.finished else 'NOT finished'}"
    )
    for f in files:
        state = (
            "finished"
            if f["finished"]
            else f"partial, read {f['bytes_read']}/{f['file_bytes']} bytes ({f['stopped_by']})"
        )
        print(f"  {f['file']}: {f['messages']} messages, {state}; fbl {f['fbl_formula']}")
        for topic in f["topics"]:
            print(f"    {topic}")
    return 0


def _record_json(rec: LogRecord) -> dict[str, Any]:
    from protocol.mavlink import message_to_dict

    if rec.message_encoding == "mavlink2":
        value: Any = [message_to_dict(m) for m in rec.value]
    elif isinstance(rec.value, (bytes, bytearray)):
        value = bytes(rec.value).hex()
    else:
        value = rec.value
    return {"t_s": rec.t_s, "topic": rec.topic, "publish_time_ns": rec.publish_time_ns, "value": value}


def _cat(args: argparse.Namespace) -> int:
    from logs import open_run

    log = open_run(args.run_dir)
    for n, rec in enumerate(log.messages(args.topic)):
        if args.limit is not None and n >= args.limit:
            break
        print(json.dumps(_record_json(rec), sort_keys=True))
    return 0
