"""MCAP log_time on a real date: the fixed epoch plus simulation time, recorded in the metadata;
every reader hands out simulation time, also for files written before the epoch existed."""

from __future__ import annotations

import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import Writer

from logs import McapLog, open_run, read_mcap_file
from logs.recorder import DEFAULT_LOG_EPOCH_NS, DEFAULT_LOG_EPOCH_UTC, LOG_EPOCH_KEY
from protocol import load_scenario

_ROOT = Path(__file__).resolve().parents[1]


def test_the_default_epoch_is_the_documented_date() -> None:
    when = datetime.fromisoformat(DEFAULT_LOG_EPOCH_UTC.replace("Z", "+00:00"))
    assert when == datetime(2026, 1, 1, tzinfo=UTC) and int(when.timestamp()) * 10**9 == DEFAULT_LOG_EPOCH_NS


def test_log_time_is_epoch_plus_sim_time_and_readers_give_sim_time(tmp_path: Path) -> None:
    with McapLog(tmp_path, "gcs", scenario=load_scenario()) as log:
        for k in range(3):
            log.write_json("/gcs/note", {"t_s": k * 0.1}, k * 100_000_000)
    with open(tmp_path / "gcs.mcap", "rb") as fh:
        reader = make_reader(fh)
        raw = [m.log_time for _, _, m in reader.iter_messages()]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert raw == [DEFAULT_LOG_EPOCH_NS + k * 100_000_000 for k in range(3)]  # Foxglove: 2026-01-01 00:00:00.0, .1, .2
    assert meta["run"][LOG_EPOCH_KEY] == str(DEFAULT_LOG_EPOCH_NS)
    _, records = read_mcap_file(tmp_path / "gcs.mcap")
    assert [r.log_time_ns for r in records] == [0, 100_000_000, 200_000_000]
    assert [r.t_s for r in open_run(tmp_path).messages(["/gcs/note"])] == [r.value["t_s"] for r in records]


def test_same_log_times_for_any_write_wall_clock(tmp_path: Path) -> None:
    times = []
    for n, wall in enumerate((1, 10**18)):
        with McapLog(tmp_path / str(n), "gcs", wall_clock_ns=lambda w=wall: w) as log:
            log.write_json("/gcs/note", {}, 5)
        with open(tmp_path / str(n) / "gcs.mcap", "rb") as fh:
            times.append([m.log_time for _, _, m in make_reader(fh).iter_messages()])
    assert times[0] == times[1] == [DEFAULT_LOG_EPOCH_NS + 5]


def test_a_file_without_the_epoch_reads_as_before(tmp_path: Path) -> None:
    with open(tmp_path / "gcs.mcap", "wb") as fh:  # an earlier release's file: log_time was sim time itself
        w = Writer(fh)
        w.start(profile="lawn-swipt")
        w.add_metadata("run", {"process": "gcs"})
        sid = w.register_schema("s", "jsonschema", b"{}")
        cid = w.register_channel("/gcs/note", "json", sid)
        w.add_message(cid, 700, b"{}", 1)
        w.finish()
    _, records = read_mcap_file(tmp_path / "gcs.mcap")
    assert [r.log_time_ns for r in records] == [700]


def test_compare_runs_takes_each_files_epoch_off(tmp_path: Path) -> None:
    """scripts/compare_runs.py between an old run (epoch 0) and a new one names sim times."""
    for name, epoch in (("old", 0), ("new", DEFAULT_LOG_EPOCH_NS)):
        with McapLog(tmp_path / name, "uas1", log_epoch_ns=epoch) as log:
            for k in range(3):
                log.write_json("/uas1/truth", {"slot": k, "x_m": 1.0 if (name, k) == ("new", 2) else 0.0}, k * 10**9)
    res = subprocess.run(
        [sys.executable, str(_ROOT / "scripts" / "compare_runs.py"), str(tmp_path / "old"), str(tmp_path / "new")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 1, res.stdout + res.stderr
    assert res.stdout.splitlines() == ["/uas1/truth[2] t=2.0s .x_m: 0.0 vs 1.0"]
