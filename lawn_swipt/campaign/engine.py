"""Run a campaign's jobs: in process, on a Dask LocalCluster sized to the machine, or on a scheduler.

Every job is :func:`lawn_swipt.campaign.jobs.run_job` of its description; its record is written
on the client (this process) as each future completes, atomically, so a campaign interrupted at
any point resumes where it stopped: a re-run skips every job whose file says ``done``.

Failure model: a job that raises is a ``failed`` record with its key, error and traceback (the
campaign goes on); a worker that dies takes its running jobs with it and the scheduler runs them
again elsewhere (up to ``retries`` times: ``distributed.scheduler.allowed-failures`` on a
LocalCluster, the scheduler's own setting on an existing one); a job that killed ``retries + 1``
workers is a ``failed`` record (``KilledWorker``). No job is ever lost: it is done, failed, or
still pending for the next run.

Work several jobs share (a ``track`` plan, the same for every controller: :func:`.jobs.shared_key`)
is one Dask task whose result the jobs take as an argument (in process: computed once), so a
job's result is the same as if it had planned itself, and a lost plan is recomputed by Dask.

Workers: a LocalCluster has ``workers`` processes of one thread each, with OpenMP/OpenBLAS/MKL
pinned to one thread (one solver per core; more threads only fight over the same cores).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lawn_swipt.campaign.jobs import expand_jobs, job_key, prepare, run_job, shared_key
from lawn_swipt.campaign.results import campaign_header, read_record, write_campaign, write_record
from lawn_swipt.campaign.spec import CampaignSpec
from lawn_swipt.errors import UsageError
from protocol.process import THREAD_ENV

__all__ = [
    "CampaignOutcome",
    "EngineOptions",
    "machine_workers",
    "run_campaign",
    "run_jobs",
    "run_records",
]


@dataclass(frozen=True)
class EngineOptions:
    """How to run: ``workers`` None is one per core, 0 runs in this process (serial);
    ``scheduler`` an existing cluster's address (``tcp://HOST:8786``), then ``workers`` is unused."""

    workers: int | None = None
    scheduler: str | None = None
    retries: int = 2
    progress: bool = True
    connect_timeout_s: float = 5.0
    #: at most this many jobs queued at the scheduler at once (0: 16 per worker thread, at least 64)
    window: int = 0


@dataclass(frozen=True)
class CampaignOutcome:
    """What a run did: the campaign's jobs, those already done before it, and the run's own."""

    total: int
    skipped: int
    done: int
    failed: int
    dashboard: str = ""


def machine_workers() -> int:
    """One worker per core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def run_campaign(
    spec: CampaignSpec,
    source: str,
    spec_text: str,
    out_dir: Path,
    options: EngineOptions,
    on_record: Callable[[dict[str, Any]], None] | None = None,
) -> CampaignOutcome:
    """Record the campaign under ``out_dir``, then run every job not yet done (see the module doc)."""
    jobs = list(expand_jobs(spec))
    write_campaign(out_dir, spec_text, campaign_header(spec, source, jobs))
    pending = []
    for job in jobs:
        record = read_record(out_dir, job_key(job))
        if record is None or record.get("status") != "done":
            pending.append(job)
    skipped = len(jobs) - len(pending)

    def write(record: dict[str, Any]) -> None:
        write_record(out_dir, record)
        if on_record is not None:
            on_record(record)

    done, failed, dashboard = run_jobs(pending, options, write)
    return CampaignOutcome(len(jobs), skipped, done, failed, dashboard)


def run_records(
    data: dict[str, Any], options: EngineOptions, out_dir: Path | None = None, base_dir: Path | None = None
) -> list[dict[str, Any]]:
    """Run the spec ``data`` (as a command builds it) under ``out_dir`` (a temporary folder if None) and
    return every job's record in job order; a failed job is a UsageError naming it (the thin fronts:
    ``track --seeds``, ``sweep``)."""
    import tempfile

    import yaml

    from lawn_swipt.campaign.spec import parse_spec

    spec = parse_spec(data, "<command line>", base_dir or Path.cwd())
    text = yaml.safe_dump(data, sort_keys=False)
    with contextlib.ExitStack() as stack:
        folder = out_dir or Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="lawn-campaign-")))
        run_campaign(spec, "<command line>", text, folder, options)
        records = []
        for job in expand_jobs(spec):
            record = read_record(folder, job_key(job))
            if record is None or record["status"] != "done":
                where = f" (traceback in {folder}/jobs/{job_key(job)}.json)" if out_dir else ""
                error = record.get("error", "no result") if record else "no result"
                raise UsageError(f"job {job_key(job)} ({job['scenario']}, seed {job['seed']}) failed: {error}{where}")
            records.append(record)
    return records


def run_jobs(
    jobs: Sequence[dict[str, Any]], options: EngineOptions, write: Callable[[dict[str, Any]], None]
) -> tuple[int, int, str]:
    """Run ``jobs``, calling ``write`` with each record as it completes: (done, failed, dashboard link)."""
    from tqdm import tqdm

    counts = {"done": 0, "failed": 0}

    def finish(bar: Any, record: dict[str, Any], running: int) -> None:
        counts["done" if record["status"] == "done" else "failed"] += 1
        write(record)
        bar.set_postfix(done=counts["done"], failed=counts["failed"], running=running, refresh=False)
        bar.update(1)

    def progress_bar() -> Any:
        return tqdm(total=len(jobs), desc="campaign", unit="job", disable=not options.progress, file=sys.stderr)

    if not jobs:
        return 0, 0, ""
    if options.scheduler is None and options.workers == 0:
        with progress_bar() as bar:
            _run_serial(jobs, lambda record: finish(bar, record, 1))
        return counts["done"], counts["failed"], ""
    with _client(options) as client:
        dashboard = _dashboard(client)
        if options.progress:
            print(f"campaign: {len(jobs)} jobs on {_describe(client)}; dashboard {dashboard}", file=sys.stderr)
        with progress_bar() as bar:
            _run_on(client, jobs, options, lambda record, running: finish(bar, record, running))
    return counts["done"], counts["failed"], dashboard


def _run_serial(jobs: Sequence[dict[str, Any]], finish: Callable[[dict[str, Any]], None]) -> None:
    """Run the jobs in this process, each shared preparation once (kept while a job still needs it)."""
    needs = Counter(k for k in map(shared_key, jobs) if k is not None)
    shared: dict[str, Any] = {}
    for job in jobs:
        key = shared_key(job)
        if key is not None and key not in shared:
            try:
                shared[key] = prepare(job)
            except Exception:  # noqa: BLE001 - the job itself prepares again and records the failure
                shared[key] = None
        finish(run_job(job, shared.get(key) if key is not None else None))
        if key is not None:
            needs[key] -= 1
            if not needs[key]:
                del shared[key]


def _run_on(
    client: Any, jobs: Sequence[dict[str, Any]], options: EngineOptions, finish: Callable[[dict[str, Any], int], None]
) -> None:
    """Submit the jobs in a sliding window and handle each future as it completes."""
    from distributed import as_completed

    threads = max(1, sum(client.nthreads().values()))
    window = options.window or max(64, 16 * threads)
    queue = iter(jobs)
    futures: dict[Any, dict[str, Any]] = {}
    needs = Counter(k for k in map(shared_key, jobs) if k is not None)
    shared: dict[str, Any] = {}  # shared key -> the future of its preparation, while a job needs it

    def submit() -> Any | None:
        job = next(queue, None)
        if job is None:
            return None
        key, sk = job_key(job), shared_key(job)
        if sk is not None and sk not in shared:
            shared[sk] = client.submit(prepare, job, key=f"lawn-prep-{sk}", retries=options.retries, pure=False)
        arg = shared[sk] if sk is not None else None
        fut = client.submit(run_job, job, arg, key=f"lawn-job-{key}", retries=options.retries, pure=False)
        futures[fut] = job
        return fut

    def done_with(job: dict[str, Any]) -> None:
        sk = shared_key(job)
        if sk is not None:
            needs[sk] -= 1
            if not needs[sk]:
                shared.pop(sk).release()

    started = [f for f in (submit() for _ in range(window)) if f is not None]
    pool = as_completed(started, loop=client.loop)
    for fut in pool:
        job = futures.pop(fut)
        record = _record_of(fut, job)
        fut.release()
        done_with(job)
        nxt = submit()
        if nxt is not None:
            pool.add(nxt)
        finish(record, min(len(futures), threads))


def _record_of(fut: Any, job: dict[str, Any]) -> dict[str, Any]:
    """The future's record; a failed one (worker deaths beyond the retries, a lost result) if it has none."""
    import traceback

    if fut.status == "finished":
        result: dict[str, Any] = fut.result()
        return result
    try:
        exc = fut.exception()
        tb = "".join(traceback.format_exception(type(exc), exc, fut.traceback()))
    except Exception as other:  # noqa: BLE001 - e.g. the future was cancelled: still a record
        exc, tb = other, traceback.format_exc()
    return {
        "key": job_key(job),
        "job": job,
        "status": "failed",
        "error": f"{type(exc).__name__}: {exc}".splitlines()[0],
        "traceback": tb,
        "wall_s": None,
        "worker": "",
    }


@contextlib.contextmanager
def _client(options: EngineOptions) -> Iterator[Any]:
    """A Client on the given scheduler (one line, exit 2, if it cannot be reached) or on a new LocalCluster."""
    import logging

    import dask
    from distributed import Client, LocalCluster

    if options.scheduler is not None:
        try:
            client = Client(options.scheduler, timeout=f"{options.connect_timeout_s}s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise UsageError(
                f"--scheduler {options.scheduler}: cannot reach it in {options.connect_timeout_s:g} s ({exc})"
            ) from None
        with client:
            yield client
        return
    workers = machine_workers() if options.workers is None else options.workers
    if workers < 0:
        raise UsageError(f"--workers must be >= 0 (0: run in this process), got {workers}")
    with dask.config.set({"distributed.scheduler.allowed-failures": options.retries}):
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=":0",
            silence_logs=logging.ERROR,
            env=THREAD_ENV,
        )
        with cluster, Client(cluster, set_as_default=False) as client:
            yield client


def _dashboard(client: Any) -> str:
    """The dashboard's address, or why there is none (it needs bokeh)."""
    import importlib.util

    if importlib.util.find_spec("bokeh") is None:
        return "off (the dashboard needs bokeh, not installed)"
    return str(client.dashboard_link)


def _describe(client: Any) -> str:
    nthreads = client.nthreads()
    return f"{len(nthreads)} workers ({sum(nthreads.values())} threads) at {client.scheduler.address}"
