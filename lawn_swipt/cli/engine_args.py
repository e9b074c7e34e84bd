"""Options of the commands whose jobs run on the campaign engine (``track --seeds``, ``sweep``)."""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["add_engine_arguments", "engine_options"]


def add_engine_arguments(parser: argparse.ArgumentParser, what: str) -> None:
    """``--workers``, ``--scheduler`` and ``--campaign`` of a command whose jobs run on the campaign engine."""
    parser.add_argument(
        "--workers",
        type=int,
        default=2,
        metavar="N",
        help=f"Dask LocalCluster worker processes for {what} (default 2; 0: in this process)",
    )
    parser.add_argument(
        "--scheduler", default=None, metavar="tcp://HOST:8786", help="run the jobs on this Dask scheduler instead"
    )
    parser.add_argument(
        "--campaign",
        default=None,
        metavar="DIR",
        help="keep every job's result file under DIR (a re-run resumes; `lawn-swipt campaign collect DIR`)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def engine_options(args: argparse.Namespace) -> Any:
    """The :class:`lawn_swipt.campaign.engine.EngineOptions` of :func:`add_engine_arguments`'s options."""
    from lawn_swipt.campaign.engine import EngineOptions
    from lawn_swipt.errors import UsageError

    if args.workers < 0:
        raise UsageError(f"--workers must be >= 0 (0: in this process), got {args.workers}")
    return EngineOptions(workers=args.workers, scheduler=args.scheduler, progress=not args.no_progress)
