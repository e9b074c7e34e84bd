"""A campaign's folder: its spec and code version, one result file per job, and the collected table.

Layout of ``DIR``::

    DIR/spec.yaml        the spec as given
    DIR/campaign.json    {"spec", "source", "kind", "axes", "grid_keys", "jobs": [keys in order],
                          "job_axes": [each job's axis values], "code_version", "git", "created_utc"}
    DIR/jobs/<key>.json  one result record per job (:func:`lawn_swipt.campaign.jobs.run_job`),
                         written atomically (a temporary file renamed), so a file is whole or absent
    DIR/table.parquet    ``campaign collect``: with pyarrow importable, else DIR/table.csv

A job whose file says ``done`` is skipped by a re-run (resume); ``failed`` ones are run again.

**The table** (:func:`collect_rows`): one row per job x result row (per UAS for ``track``,
``sitl`` and ``stress`` (x link), per slot for ``slot-sweep``; a job with no rows, or a failed or
pending job, is one row with only its axes, ``status`` and ``error``). Columns, in this order:

- ``key`` (the job key), ``status`` (done | failed | pending), ``kind``;
- the axes: ``scenario`` (``default``, the file as the spec names it, or ``random:<seed>``),
  ``seed``, ``scheme`` (empty where the kind has none), ``controller`` (ditto), then one column per
  grid key path, named by the path (``base_station.pmax_dbm``), holding the job's value;
- ``error`` (failed jobs: one line; the traceback stays in the job file);
- the job's summary scalars, then the row's columns (both by kind, see :mod:`.jobs`), in order of
  first appearance over the campaign.

Missing values (and infinite or NaN floats) are empty in CSV and null in Parquet; list-valued
columns (``harvest_uas_w``, ``history_w``) hold JSON text. Columns ending in ``wall_s`` are
timings and differ between runs; every other column is a function of the job's description.
"""

from __future__ import annotations

import contextlib
import csv
import datetime
import importlib
import json
import os
import subprocess
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lawn_swipt.errors import UsageError

if TYPE_CHECKING:
    from lawn_swipt.campaign.spec import CampaignSpec

__all__ = [
    "AXIS_COLUMNS",
    "HEAD_COLUMNS",
    "campaign_header",
    "campaign_status",
    "code_version",
    "collect_rows",
    "failed_records",
    "open_campaign",
    "read_record",
    "write_campaign",
    "write_record",
    "write_table",
]

#: The first columns of every table, then the grid keys, then ``error``.
HEAD_COLUMNS: tuple[str, ...] = ("key", "status", "kind")
AXIS_COLUMNS: tuple[str, ...] = ("scenario", "seed", "scheme", "controller")


def code_version() -> dict[str, str]:
    """``lawn_swipt.__version__`` and ``git describe --always --dirty`` of the source tree ("" if none)."""
    import lawn_swipt

    git = ""
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"],
            cwd=Path(lawn_swipt.__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
        )
        if out.returncode == 0:
            git = out.stdout.strip()
    return {"code_version": lawn_swipt.__version__, "git": git}


def _atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path`` and rename it over (whole or absent)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_campaign(out_dir: Path, spec_text: str, header: dict[str, Any]) -> None:
    """Record the spec and header (``campaign.json``); refuse a folder holding another campaign."""
    manifest = out_dir / "campaign.json"
    if manifest.exists():
        old = open_campaign(out_dir)
        if old["jobs"] != header["jobs"]:
            raise UsageError(f"{out_dir}: holds another campaign (its jobs differ from this spec's); use another --out")
    elif out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"--out {out_dir}: not a directory")
    out_dir.mkdir(parents=True, exist_ok=True)
    _atomic_write(out_dir / "spec.yaml", spec_text)
    _atomic_write(manifest, json.dumps(header, indent=1) + "\n")


def open_campaign(out_dir: Path) -> dict[str, Any]:
    """The ``campaign.json`` of ``out_dir`` (a UsageError if it is not a campaign folder)."""
    try:
        data = json.loads((out_dir / "campaign.json").read_text("utf-8"))
    except FileNotFoundError:
        raise UsageError(f"{out_dir}: not a campaign folder (no campaign.json)") from None
    except (OSError, ValueError) as exc:
        raise UsageError(f"{out_dir}/campaign.json: cannot read: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("jobs"), list):
        raise UsageError(f"{out_dir}/campaign.json: not a campaign manifest")
    return data


def write_record(out_dir: Path, record: dict[str, Any]) -> None:
    """Write one job's result record atomically to ``jobs/<key>.json``."""
    _atomic_write(out_dir / "jobs" / f"{record['key']}.json", json.dumps(record, allow_nan=False) + "\n")


def read_record(out_dir: Path, key: str) -> dict[str, Any] | None:
    """A job's result record, or None if it has none (or an unreadable one: it is then run again)."""
    try:
        data = json.loads((out_dir / "jobs" / f"{key}.json").read_text("utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("key") == key else None


def campaign_status(out_dir: Path) -> dict[str, int]:
    """How many of the campaign's jobs are done, failed or pending."""
    header = open_campaign(out_dir)
    counts = {"done": 0, "failed": 0, "pending": 0}
    for key in header["jobs"]:
        record = read_record(out_dir, key)
        counts[record["status"] if record else "pending"] += 1
    counts["total"] = len(header["jobs"])
    return counts


def failed_records(out_dir: Path, limit: int | None = None) -> list[dict[str, Any]]:
    """The records of failed jobs, in job order (at most ``limit``)."""
    out: list[dict[str, Any]] = []
    for key in open_campaign(out_dir)["jobs"]:
        if limit is not None and len(out) >= limit:
            break
        record = read_record(out_dir, key)
        if record is not None and record["status"] == "failed":
            out.append(record)
    return out


def collect_rows(out_dir: Path) -> tuple[list[str], list[dict[str, Any]]]:
    """The campaign's table (see the module doc): its columns and rows, in job order."""
    header = open_campaign(out_dir)
    grid_keys = list(header["grid_keys"])
    fixed = [*HEAD_COLUMNS, *AXIS_COLUMNS, *grid_keys, "error"]
    extra: dict[str, None] = {}
    rows: list[dict[str, Any]] = []
    for key, job in zip(header["jobs"], header["job_axes"], strict=True):
        record = read_record(out_dir, key)
        base = {"key": key, "status": record["status"] if record else "pending", "kind": header["kind"], **job}
        base["error"] = record.get("error", "") if record else ""
        body = (record.get("rows") or [{}]) if record and record["status"] == "done" else [{}]
        summary = record.get("summary", {}) if record else {}
        for row in body:
            full = {**base, **summary, **row}
            for col in full:
                if col not in fixed:
                    extra.setdefault(col, None)
            rows.append(full)
    return fixed + list(extra), rows


def write_table(out_dir: Path, path: Path | None = None, fmt: str = "auto") -> Path:
    """Collect the table and write it as Parquet (pyarrow importable) or CSV; the path written.

    ``fmt``: ``auto`` (Parquet if pyarrow is importable, else CSV), ``parquet`` or ``csv``;
    ``path`` defaults to ``DIR/table.parquet`` / ``DIR/table.csv``."""
    columns, rows = collect_rows(out_dir)
    if fmt == "auto":
        try:
            importlib.import_module("pyarrow.parquet")
        except ImportError:
            fmt = "csv"
        else:
            fmt = "parquet"
    target = path or out_dir / f"table.{fmt}"
    if fmt == "parquet":
        pa = importlib.import_module("pyarrow")
        pq = importlib.import_module("pyarrow.parquet")

        table = pa.Table.from_pylist([{c: r.get(c) for c in columns} for r in rows])
        target.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, target)
        return target
    _atomic_write(target, _csv_text(columns, rows))
    return target


def _csv_text(columns: Sequence[str], rows: Iterable[dict[str, Any]]) -> str:
    import io

    buf = io.StringIO()
    out = csv.writer(buf, lineterminator="\n")
    out.writerow(columns)
    for row in rows:
        out.writerow(["" if row.get(c) is None else _cell(row[c]) for c in columns])
    return buf.getvalue()


def _cell(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)  # shortest round-trip text: equal floats give equal cells
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return str(value)


def campaign_header(spec: CampaignSpec, source: str, jobs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """What ``campaign.json`` records: the spec, its jobs' keys and axis values, the code version."""
    from lawn_swipt.campaign.jobs import job_key

    axes = [{**{a: job[a] for a in AXIS_COLUMNS}, **{k: job["grid"][k] for k in spec.grid_keys}} for job in jobs]
    return {
        "spec": dict(spec.data),
        "source": source,
        "kind": spec.kind,
        "axes": [*AXIS_COLUMNS, *spec.grid_keys],
        "grid_keys": list(spec.grid_keys),
        "jobs": [job_key(job) for job in jobs],
        "job_axes": axes,
        **code_version(),
        "created_utc": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
