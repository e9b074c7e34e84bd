"""Compare two run directories record by record on the decision, truth and link channels.

    python scripts/compare_runs.py RUN_A RUN_B [--rtol 1e-12] [--rename old=new ...]

Reads the MCAP files with the ``mcap`` library alone (not through ``logs``), so it compares
runs of different builds even when their record code differs. Every JSON record of the
compared topics is flattened to ``path -> value``; numbers are equal when
``|a - b| <= rtol * max(|a|, |b|)`` (or both are NaN), everything else exactly. ``--rename``
maps a field name of RUN_A's records to RUN_B's (a quantity renamed between builds).
Exit 0 when every record matches, 1 otherwise, with the first differences listed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader

TOPIC_SUFFIXES = ("/gcs/decision", "/truth", "/link")


def _records(run_dir: Path) -> dict[str, list[tuple[int, Any]]]:
    out: dict[str, list[tuple[int, Any]]] = {}
    for path in sorted(run_dir.glob("*.mcap")):
        channels: dict[int, Channel] = {}
        epoch = 0  # log_time = the file's epoch (run metadata log_time_epoch_ns; 0 before it existed) + sim time
        with path.open("rb") as f:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Metadata) and record.name == "run":
                    epoch = int(record.metadata.get("log_time_epoch_ns", "0"))
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    ch = channels[record.channel_id]
                    if ch.message_encoding == "json" and ch.topic.endswith(TOPIC_SUFFIXES):
                        out.setdefault(ch.topic, []).append((record.log_time - epoch, json.loads(record.data)))
    return out


def _flatten(value: Any, prefix: str, rename: dict[str, str], out: dict[str, Any]) -> None:
    if isinstance(value, dict):
        for key, item in value.items():
            _flatten(item, f"{prefix}.{rename.get(key, key)}", rename, out)
    elif isinstance(value, list):
        for i, item in enumerate(value):
            _flatten(item, f"{prefix}[{i}]", rename, out)
    else:
        out[prefix] = value


def _equal(a: Any, b: Any, rtol: float) -> bool:
    if isinstance(a, bool) or isinstance(b, bool) or not isinstance(a, (int, float)) or not isinstance(b, (int, float)):
        return a == b
    if math.isnan(a) and math.isnan(b):
        return True
    return abs(a - b) <= rtol * max(abs(a), abs(b))


def compare(run_a: Path, run_b: Path, rtol: float, rename: dict[str, str], ignore: set[str]) -> list[str]:
    """Differences between the two runs' compared channels, as readable lines."""
    a, b = _records(run_a), _records(run_b)
    problems: list[str] = []
    for topic in sorted(set(a) | set(b)):
        ra, rb = a.get(topic, []), b.get(topic, [])
        if len(ra) != len(rb):
            problems.append(f"{topic}: {len(ra)} records vs {len(rb)}")
        for n, ((ta, va), (_tb, vb)) in enumerate(zip(ra, rb, strict=False)):  # a length mismatch is reported above
            fa: dict[str, Any] = {}
            fb: dict[str, Any] = {}
            _flatten(va, "", rename, fa)
            _flatten(vb, "", {}, fb)
            for key in sorted(set(fa) | set(fb)):
                if any(part in ignore for part in key.replace("[", ".").split(".")):
                    continue
                if key not in fa or key not in fb:
                    problems.append(f"{topic}[{n}] {key}: only in {'B' if key in fb else 'A'}")
                elif not _equal(fa[key], fb[key], rtol):
                    problems.append(f"{topic}[{n}] t={ta * 1e-9:.1f}s {key}: {fa[key]!r} vs {fb[key]!r}")
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_a", type=Path)
    parser.add_argument("run_b", type=Path)
    parser.add_argument("--rtol", type=float, default=1e-12)
    parser.add_argument("--rename", action="append", default=[], metavar="OLD=NEW")
    parser.add_argument("--ignore", action="append", default=[], metavar="FIELD", help="a field name not compared")
    parser.add_argument("--show", type=int, default=20)
    args = parser.parse_args(argv)
    rename = dict(item.split("=", 1) for item in args.rename)
    problems = compare(args.run_a, args.run_b, args.rtol, rename, set(args.ignore))
    for line in problems[: args.show]:
        print(line)
    print(f"{len(problems)} differences" if problems else "identical within rtol", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
