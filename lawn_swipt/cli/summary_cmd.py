"""``lawn-swipt summary RUNDIR``: per-UAS outcome and GCS slot times of a recorded run."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "summary",
        help="summarise a recorded run",
        description="Per UAS: RMSE to reference, min NFZ clearance, arrival, commands sent and "
        "decoded, mean harvested power and energy; the GCS's slot-time percentiles.",
    )
    p.add_argument("run_dir", type=Path, metavar="RUNDIR")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_summary)


def _summary(args: argparse.Namespace) -> int:
    from logs.errors import LogUserError
    from logs.summary import format_summary, summarise_run

    if not args.run_dir.is_dir() and not args.run_dir.is_file():  # a file: open_run names its run directory
        raise LogUserError(f"{args.run_dir}: no such run directory")
    summary = summarise_run(args.run_dir)
    print(json.dumps(summary.as_dict(), indent=2, default=str) if args.json else format_summary(summary))
    return 0
