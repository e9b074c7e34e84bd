"""``lawn-swipt campaign run|status|collect``: many jobs from one spec, on Dask, resumable.

``run SPEC.yaml --out DIR`` runs every job of the spec not yet done under DIR (a LocalCluster
with one worker per core; ``--workers N``; ``--workers 0`` in this process; ``--scheduler
tcp://HOST:8786`` on an existing cluster); ``status DIR`` counts done / failed / pending jobs;
``collect DIR`` writes the table (:mod:`lawn_swipt.campaign.results`). Exit status of ``run``:
0 all jobs done, 3 some failed (their errors: ``campaign status DIR``), 2 a bad spec or option.

Further ``campaign`` subcommands live in the modules of :data:`EXTRA_MODULES` (each exposing
``register(subparsers)``), registered when present.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["EXTRA_MODULES", "register"]

#: Optional ``campaign`` subcommand modules (e.g. ``plot``), registered if they exist.
EXTRA_MODULES: tuple[str, ...] = ("lawn_swipt.cli.campaign_plot_cmd",)
#: ``run``'s exit status when some jobs failed.
FAILED_JOBS_STATUS = 3


def register(subparsers: argparse._SubParsersAction) -> None:
    import importlib
    import importlib.util

    parser = subparsers.add_parser(
        "campaign",
        help="run many jobs (seeds x scenarios x schemes x parameters) on Dask, resumable; status; collect",
        description="Campaigns: one spec YAML names the job kind, scenarios, seeds, schemes, controllers and "
        "parameter grids; every job's result is a file under --out, so a re-run resumes.",
    )
    sub = parser.add_subparsers(dest="campaign_command", metavar="ACTION", required=True)
    run = sub.add_parser("run", help="run the spec's jobs not yet done under --out")
    run.add_argument("spec", metavar="SPEC.yaml", help="the campaign spec")
    run.add_argument("--out", required=True, metavar="DIR", help="the campaign folder (created; reused to resume)")
    run.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="LocalCluster worker processes (default: one per core; 0: run the jobs in this process)",
    )
    run.add_argument(
        "--scheduler", default=None, metavar="tcp://HOST:8786", help="run on this existing Dask scheduler instead"
    )
    run.add_argument(
        "--retries", type=int, default=2, metavar="N", help="times a job is re-run after its worker died (default 2)"
    )
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.set_defaults(func=_run)
    status = sub.add_parser("status", help="count the done, failed and pending jobs of a campaign folder")
    status.add_argument("dir", metavar="DIR")
    status.set_defaults(func=_status)
    collect = sub.add_parser("collect", help="write the campaign's table (Parquet, or CSV without pyarrow)")
    collect.add_argument("dir", metavar="DIR")
    collect.add_argument("--out", default=None, metavar="FILE", help="table file (default DIR/table.parquet|csv)")
    collect.add_argument("--format", choices=("auto", "parquet", "csv"), default="auto", help="default auto")
    collect.set_defaults(func=_collect)
    for name in EXTRA_MODULES:
        if importlib.util.find_spec(name) is not None:
            importlib.import_module(name).register(sub)


def _run(args: argparse.Namespace) -> int:
    from lawn_swipt.campaign.engine import EngineOptions, run_campaign
    from lawn_swipt.campaign.spec import load_spec
    from lawn_swipt.errors import UsageError

    if args.retries < 0:
        raise UsageError(f"--retries must be >= 0, got {args.retries}")
    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers must be >= 0 (0: in this process), got {args.workers}")
    if args.scheduler is not None and args.workers is not None:
        raise UsageError("--workers sizes a LocalCluster: not with --scheduler (the cluster has its own workers)")
    spec = load_spec(args.spec)
    text = Path(args.spec).read_text("utf-8")
    options = EngineOptions(
        workers=args.workers, scheduler=args.scheduler, retries=args.retries, progress=not args.no_progress
    )
    out = run_campaign(spec, str(Path(args.spec).resolve()), text, Path(args.out), options)
    print(
        f"campaign {args.out}: {out.total} jobs, {out.skipped} done before, {out.done} done now, {out.failed} failed"
        + (f" (see lawn-swipt campaign status {args.out})" if out.failed else "")
    )
    return FAILED_JOBS_STATUS if out.failed else 0


def _status(args: argparse.Namespace) -> int:
    from lawn_swipt.campaign.results import campaign_status, failed_records

    counts = campaign_status(Path(args.dir))
    print(
        f"{args.dir}: {counts['total']} jobs: {counts['done']} done, {counts['failed']} failed, "
        f"{counts['pending']} pending"
    )
    for record in failed_records(Path(args.dir), limit=10):
        print(f"  failed {record['key']}: {record.get('error', '')}")
    return 0


def _collect(args: argparse.Namespace) -> int:
    import importlib.util

    from lawn_swipt.campaign.results import write_table

    fmt = args.format
    if fmt == "parquet" and importlib.util.find_spec("pyarrow") is None:
        from lawn_swipt.errors import UsageError

        raise UsageError("--format parquet needs pyarrow, which is not installed (use --format csv)")
    path = write_table(Path(args.dir), Path(args.out) if args.out else None, fmt)
    note = "" if path.suffix == ".parquet" or fmt == "csv" else " (CSV: pyarrow is not installed)"
    print(f"wrote {path}{note}", file=sys.stdout)
    return 0
