"""``lawn-swipt bench campaign``: campaign throughput on 1 worker vs 2, and the overhead per job.

In one invocation, for each worker count (1, then 2; ``--repeats`` alternates them): a
LocalCluster is started, warmed with one job (every worker imports the solvers once), then a
campaign of ``--jobs`` real slot-sweep jobs (the default flight, ``--slots`` slots each, one
Pmax value per job) runs on it through the engine (``--scheduler`` path: cluster start-up
excluded). Then ``--noop-jobs`` jobs that do nothing run on one worker and in this process: the
difference per job is the scheduler's cost (submit, schedule, run, result back), the serial figure
the client's own (job key, atomic result file). Medians over the repeats.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["HELP", "NAME", "add_arguments", "run"]

NAME = "campaign"
HELP = "campaign jobs per second on 1 vs 2 Dask workers (same run) and the scheduler's overhead per job"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--jobs", type=int, default=8, metavar="N", help="slot-sweep jobs per campaign (default 8)")
    parser.add_argument("--slots", type=int, default=4, metavar="N", help="slots per job (default 4)")
    parser.add_argument("--noop-jobs", type=int, default=200, metavar="N", help="no-op jobs (default 200)")
    parser.add_argument("--repeats", type=int, default=1, metavar="N", help="alternate 1 and 2 workers N times")
    parser.add_argument("--json", default=None, metavar="OUT", help="write the numbers as JSON")


def _timed(data: dict[str, Any], scheduler: str | None, workers: int | None = None) -> float:
    """Wall seconds of one campaign of ``data`` in a fresh folder (on ``scheduler``, or ``workers``)."""
    from lawn_swipt.campaign.engine import EngineOptions, run_campaign
    from lawn_swipt.campaign.spec import parse_spec

    spec = parse_spec(data, "<bench>")
    options = EngineOptions(workers=workers, scheduler=scheduler, progress=False)
    with tempfile.TemporaryDirectory(prefix="lawn-bench-campaign-") as tmp:
        t0 = time.perf_counter()
        out = run_campaign(spec, "<bench>", "", Path(tmp), options)
        elapsed = time.perf_counter() - t0
    if out.failed:
        raise RuntimeError(f"bench campaign: {out.failed} jobs failed")  # a bug: the jobs are the default flight's
    return elapsed


def _sweep(n_jobs: int, slots: int, offset: float) -> dict[str, Any]:
    values = [20.0 + offset + 0.5 * i for i in range(n_jobs)]
    return {
        "kind": "slot-sweep",
        "schemes": ["exact"],
        "grid": {"base_station.pmax_dbm": values},
        "options": {"stride": 40, "max_slots": slots},
    }


def run(args: argparse.Namespace) -> int:
    import logging

    from distributed import LocalCluster

    from lawn_swipt.cli.common import write_json
    from lawn_swipt.errors import UsageError
    from protocol.process import THREAD_ENV

    if min(args.jobs, args.slots, args.noop_jobs, args.repeats) < 1:
        raise UsageError("--jobs, --slots, --noop-jobs and --repeats must be >= 1")
    rates: dict[int, list[float]] = {1: [], 2: []}
    noop_cluster: list[float] = []
    noop_serial: list[float] = []
    for rep in range(args.repeats):
        for workers in (1, 2):
            with LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                host="127.0.0.1",
                dashboard_address=":0",
                silence_logs=logging.ERROR,
                env=THREAD_ENV,
            ) as cluster:
                address = cluster.scheduler_address
                _timed(_sweep(workers, 1, 10.0 + rep), address)  # warm every worker: imports, first solve
                wall = _timed(_sweep(args.jobs, args.slots, float(rep)), address)
                rates[workers].append(args.jobs / wall)
                print(f"{workers} worker(s): {args.jobs} jobs in {wall:.2f} s: {args.jobs / wall:.2f} jobs/s")
                if workers == 1:
                    noop = {"kind": "noop", "seeds": {"start": 0, "count": args.noop_jobs}}
                    noop_cluster.append(_timed(noop, address) / args.noop_jobs)
        noop_serial.append(_timed({"kind": "noop", "seeds": {"count": args.noop_jobs}}, None, 0) / args.noop_jobs)
    one, two = statistics.median(rates[1]), statistics.median(rates[2])
    per_job = statistics.median(noop_cluster)
    serial = statistics.median(noop_serial)
    print(
        f"median jobs/s: 1 worker {one:.2f}, 2 workers {two:.2f} (x{two / one:.2f}); "
        f"no-op job: {per_job * 1e3:.1f} ms on the scheduler, {serial * 1e3:.1f} ms in process "
        f"(scheduler overhead {max(per_job - serial, 0.0) * 1e3:.1f} ms/job)"
    )
    if args.json:
        write_json(
            args.json,
            {
                "jobs": args.jobs,
                "slots_per_job": args.slots,
                "jobs_per_s": {"1": rates[1], "2": rates[2]},
                "noop_s_per_job_scheduler": noop_cluster,
                "noop_s_per_job_serial": noop_serial,
            },
        )
    return 0
