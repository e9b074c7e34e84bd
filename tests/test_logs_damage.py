"""Damaged run logs x every command that reads one: one line and exit 2, never a traceback.

One short real SITL run (``lawn-swipt run --duration 2``), then copies of it damaged the ways
a disk, a copy or a hand edit damages a file: a bit flipped in a chunk (of a finished and of a
``.partial`` file), in the summary section, in the scenario metadata (a one-bit ``110.0 ->
111.0`` that still parses, and one that breaks the YAML), a file cut short. A cut is not
damage: the commands read what is there and say the file was read partially (the crash
safety of ``tests/test_logs_crash.py``).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from lawn_swipt.cli import main
from logs import open_run
from logs.errors import LogUserError
from protocol.scenario_load import default_scenario_text, load_scenario

CLI = [sys.executable, "-m", "lawn_swipt.cli"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("damage") / "run"
    res = subprocess.run(
        [*CLI, "run", "--duration", "2", "--out", str(out)], capture_output=True, text=True, timeout=240
    )
    assert res.returncode == 0, res.stderr
    return out


def _commands(tmp: Path) -> list[list[str]]:
    return [
        ["summary"],
        ["log", "info"],
        ["log", "cat", "--limit", "3"],
        ["report", "-o", str(tmp / "report")],
        ["verify"],
        ["replay", "--to", "udpout:127.0.0.1:9", "--speed", "inf"],
        ["export-tlog", "-o", str(tmp / "x.tlog")],
    ]


def _invoke(cmd: list[str], run: Path) -> list[str]:
    at = 2 if cmd[0] == "log" else 1
    return [*cmd[:at], str(run), *cmd[at:]]


def _flip(path: Path, offset: int, bit: int = 0) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 1 << bit
    path.write_bytes(bytes(data))


def _chunks(path: Path) -> list[tuple[int, int]]:
    with open(path, "rb") as f:
        return [(c.chunk_start_offset, c.chunk_length) for c in make_reader(f).get_summary().chunk_indexes]


def _scenario_offset(data: bytes, needle: bytes = b"110.0") -> int:
    """Offset of ``needle`` inside the scenario metadata record (stored uncompressed)."""
    return data.index(needle, data.index(b"\x08\x00\x00\x00scenario"))  # the record's name, length-prefixed


def _partial(run: Path, process: str = "gcs") -> Path:
    """Turn ``process``'s finished file into a killed writer's: cut after its last chunk, renamed."""
    final = run / f"{process}.mcap"
    start, length = _chunks(final)[-1]
    partial = run / f"{process}.mcap.partial"
    partial.write_bytes(final.read_bytes()[: start + length])
    final.unlink()
    return partial


def _damage_chunk(run: Path) -> None:
    start, length = _chunks(run / "gcs.mcap")[0]
    _flip(run / "gcs.mcap", start + length // 2, 3)


def _damage_summary(run: Path) -> None:
    path = run / "gcs.mcap"
    footer = path.stat().st_size - 8 - (1 + 8 + 8 + 8 + 4)  # the footer record before the closing magic
    _flip(path, footer - 3, 1)  # the last summary offset's group length: still parses, fails the summary CRC


def _metadata_one_bit(run: Path) -> None:  # 110.0 -> 111.0: parses, and used to pass silently
    path = run / "gcs.mcap"
    _flip(path, _scenario_offset(path.read_bytes()) + 2, 0)


def _metadata_one_bit_partial(run: Path) -> None:  # the same in a .partial file: no data-section CRC there
    path = _partial(run)
    _flip(path, _scenario_offset(path.read_bytes()) + 2, 0)


def _metadata_yaml(run: Path) -> None:  # ':' -> ';' in the recorded YAML of a .partial file
    path = _partial(run)
    _flip(path, _scenario_offset(path.read_bytes(), b"\nseed:") + 5, 0)


DAMAGE: dict[str, tuple[Callable[[Path], None], str]] = {
    "chunk bit flip": (_damage_chunk, "gcs.mcap: damaged at byte"),
    "summary bit flip": (_damage_summary, "gcs.mcap: damaged summary at byte"),
    "scenario 110.0 -> 111.0": (_metadata_one_bit, "gcs.mcap: damaged at byte"),
    "scenario 110.0 -> 111.0, partial": (_metadata_one_bit_partial, "gcs.mcap.partial: scenario metadata damaged"),
    "scenario YAML broken, partial": (_metadata_yaml, "gcs.mcap.partial: scenario metadata damaged"),
}


@pytest.mark.parametrize("name", list(DAMAGE))
def test_damaged_logs_give_one_line_and_exit_2(
    run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    damage, fragment = DAMAGE[name]
    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    damage(run)
    with pytest.raises(LogUserError, match=fragment.split(": ", 1)[1]):
        open_run(run).scenario_value  # noqa: B018 - reading is the test
    for cmd in _commands(tmp_path):
        assert main(_invoke(cmd, run)) == 2, (name, cmd)
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and fragment in err[0] and "Traceback" not in err[0], (name, cmd, err)


def test_a_chunk_flipped_in_a_partial_file_is_refused(run_dir: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    start, length = _chunks(run / "gcs.mcap")[1]
    _partial(run)
    _flip(run / "gcs.mcap.partial", start + length // 2, 6)
    with pytest.raises(LogUserError, match=r"gcs\.mcap\.partial: damaged at byte"):
        open_run(run)


def test_a_cut_file_still_reads_up_to_its_last_chunk(
    run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    data = (run / "uas1.mcap").read_bytes()
    (run / "uas1.mcap").unlink()
    (run / "uas1.mcap.partial").write_bytes(data[: len(data) * 2 // 3])  # a killed vehicle, mid-chunk
    log = open_run(run)
    assert log.scenario_value == open_run(run_dir).scenario_value
    assert not log.file("uas1").finished and log.file("uas1").error
    for cmd in _commands(tmp_path):
        code = main(_invoke(cmd, run))
        captured = capsys.readouterr()
        assert code in (0, 1) and "Traceback" not in captured.err, (cmd, captured.err)


def test_logs_without_the_scenario_digest_still_read(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def old_log(path: Path, text: str) -> None:
        with open(path, "wb") as f:
            writer = Writer(f)
            writer.start(profile="lawn-swipt", library="before yaml_sha256")
            writer.add_metadata("run", {"process": "gcs", "records_version": "1"})
            writer.add_metadata("scenario", {"yaml": text, "name": "paper-section-vi", "seed": "7"})
            writer.finish()

    (tmp_path / "old").mkdir()
    old_log(tmp_path / "old" / "gcs.mcap", default_scenario_text())
    assert open_run(tmp_path / "old").scenario_value == load_scenario()
    # without a digest a damaged scenario is still read through the loader: one line
    (tmp_path / "bad").mkdir()
    old_log(tmp_path / "bad" / "gcs.mcap", default_scenario_text().replace("dt_s: 0.1 ", "dt_s: 1e-300 "))
    assert main(["log", "info", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "recorded scenario does not load: control.dt_s" in err[0], err
