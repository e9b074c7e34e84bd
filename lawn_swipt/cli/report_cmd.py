"""``lawn-swipt report RUN_DIR [-o DIR]``: figures, CSV and one self-contained HTML page of a run."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "report",
        help="PNG figures, CSV and an HTML page of one recorded run",
        description="Plot a run: flown vs reference paths with the NFZs and the BS (Fig. 3), the normalised "
        "objective over time (Fig. 6), per-UAS harvested power, SINR and decode outcomes, tracking "
        "error and battery; write the per-slot CSV, the summary CSV and report.html (images embedded).",
    )
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("-o", "--out", type=Path, default=None, metavar="DIR", help="output folder (default RUN_DIR/report)")
    p.set_defaults(func=_report)


def _report(args: argparse.Namespace) -> int:
    from lawn_swipt.cli.common import writing
    from logs.report import build_report

    out = args.out if args.out is not None else Path(args.run_dir) / "report"
    with writing("-o" if args.out is not None else "report folder", out):
        res = build_report(args.run_dir, args.out)
    for note in res.notes:
        print(f"note: {note}")
    print(f"{res.html} ({len(res.figures)} figures, {res.rows} CSV rows in {res.out_dir})")
    return 0
