"""Crash safety: truncated files read up to their last complete chunk; a SIGKILLed writer loses < 1 s."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from logs import McapLog, open_run, read_mcap_file
from logs.recorder import DEFAULT_LOG_EPOCH_NS
from protocol.mavlink import MavCodec, SlotCommand


def _write(path_dir: Path, n: int) -> Path:
    codec = MavCodec(255, 190)
    # tiny chunks so one file has dozens of them; no time-based flush (monotonic clock frozen)
    with McapLog(path_dir, "gcs", chunk_size_bytes=2048, monotonic_s=lambda: 0.0, flush_interval_s=1e9) as log:
        for i in range(n):
            if i % 2:
                log.write_json("/gcs/x", {"i": i, "pad": "x" * (i % 50)}, i)
            else:
                log.write_mavlink(
                    "tx", "uas1", codec.encode_slot_command(SlotCommand(1, i, i, 0.1, 0.2, 0.5, 1.7, 1e-3, 256)), i
                )
    return path_dir / "gcs.mcap"


def test_truncated_file_reads_up_to_the_last_complete_chunk(tmp_path: Path) -> None:
    full = _write(tmp_path / "full", 2000)
    with open(full, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) > 20
    size = full.stat().st_size
    rng = np.random.default_rng(42)
    offsets = sorted(set(rng.integers(0, size, 30).tolist()) | {0, 7, 8, size - 1})
    for n, cut in enumerate(offsets):
        run = tmp_path / f"cut{n}"
        run.mkdir()
        partial = run / "gcs.mcap.partial"
        partial.write_bytes(full.read_bytes()[:cut])
        # sim time = message index, so a chunk holds indices message_start_time .. message_end_time
        # (MCAP log times: the recorder's epoch + sim time)
        complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
        expected = (complete[-1].message_end_time - DEFAULT_LOG_EPOCH_NS + 1) if complete else 0
        summary, records = read_mcap_file(partial)
        assert not summary.finished and summary.error is not None
        assert summary.messages_read == expected, (cut, summary.error)
        assert [r.log_time_ns for r in records] == list(range(expected))
        assert summary.bytes_read <= cut
        log = open_run(run)  # and the run-level reader tolerates it too
        assert not log.finished and log.message_count == expected


_CHILD = textwrap.dedent(
    """
    import sys, time
    from logs import McapLog
    from protocol.mavlink import MavCodec, SlotCommand
    codec = MavCodec(255, 190)
    log = McapLog(sys.argv[1], "gcs", flush_interval_s=0.25)
    print("ready", flush=True)
    i = 0
    while True:  # a 100 Hz writer that never closes its file; reports each write and when it began
        t_ns = time.time_ns()
        log.write_mavlink("tx", "uas1", codec.encode_slot_command(SlotCommand(1, i, i, 0.0, 0.0, 0.5, 1.7, 1e-3, 256)), i)
        print(i, t_ns, flush=True)
        i += 1
        time.sleep(0.01)
    """
)


def test_sigkilled_writer_leaves_a_readable_partial_file(tmp_path: Path) -> None:
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    began_ns: dict[int, int] = {}  # message index -> the child's wall clock as it began writing it
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "ready"
        while len(began_ns) < 150:  # >= 1.5 s of writing (10 ms sleeps): flushed several times
            i, t_ns = map(int, child.stdout.readline().split())
            began_ns[i] = t_ns
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            os.kill(child.pid, signal.SIGKILL)
            child.wait(timeout=10)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gcs.mcap.partial"]
    log = open_run(tmp_path)
    summary = log.files[0]
    assert not summary.finished and summary.messages_read > 0
    records = list(log.messages())
    assert [r.log_time_ns for r in records] == list(range(len(records)))  # nothing missing in between
    # Flushed at a write once 0.25 s of wall time passed since the last flush F: the last
    # reported write c began before its flush check, so F >= began(c) - 0.25 s; the first lost
    # message m was written after F and before write m + 1 began: began(m + 1) > F. Orderings of
    # the child's own instants, whatever the load (+10 ms: its wall clock against its monotonic).
    m = len(records)
    if m + 1 in began_ns:
        assert began_ns[m + 1] > began_ns[max(began_ns)] - 260_000_000, (m, max(began_ns))
    shutil.rmtree(tmp_path)
