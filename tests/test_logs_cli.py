"""``lawn-swipt log info|cat`` and ``lawn-swipt mavlink info`` on real files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lawn_swipt.cli import main
from logs import McapLog
from protocol import load_scenario
from protocol.mavlink import MavCodec, SlotCommand, command_frame_bits


def _run(tmp_path: Path) -> Path:
    codec = MavCodec(255, 190)
    with McapLog(tmp_path, "gcs", scenario=load_scenario()) as log:
        for k in range(5):
            log.write_mavlink(
                "tx", "uas1", codec.encode_slot_command(SlotCommand(1, k, k, 0.0, 0.0, 0.5, 1.7, 1e-3, 256)), k * 100
            )
            log.write_json("/gcs/note", {"k": k}, k * 100 + 1)
    # a second process that was killed: its file is cut in the middle
    with McapLog(tmp_path, "uas1") as log:
        for k in range(200):
            log.write_json("/uas1/x", {"k": k, "pad": "y" * 200}, k)
    data = (tmp_path / "uas1.mcap").read_bytes()
    (tmp_path / "uas1.mcap").unlink()
    (tmp_path / "uas1.mcap.partial").write_bytes(data[: len(data) // 2])
    return tmp_path


def test_log_info_reports_finished_and_partial_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["log", "info", str(_run(tmp_path)), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scenario"] == "paper-section-vi" and not out["finished"]
    gcs, uas = out["files"]
    assert (gcs["file"], gcs["finished"], gcs["messages"], gcs["fbl_formula"]) == ("gcs.mcap", True, 10, "correct")
    assert uas["file"] == "uas1.mcap.partial" and not uas["finished"] and uas["stopped_by"]
    assert uas["bytes_read"] <= uas["file_bytes"] and 0 <= uas["messages"] < 200


def test_log_cat_prints_decoded_records_in_time_order(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["log", "cat", str(_run(tmp_path)), "--topic", "/gcs/mavlink/tx/uas1", "--topic", "/gcs/note"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [line["topic"] for line in lines] == ["/gcs/mavlink/tx/uas1", "/gcs/note"] * 5
    assert [line["value"][0]["slot"] for line in lines[::2]] == list(range(5))


def test_user_errors_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["log", "info", str(tmp_path / "missing")]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_mavlink_info(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["mavlink", "info", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["command_frame_bits"] == command_frame_bits(False) == 384
    assert [m["name"] for m in out["messages"]] == [
        "LAWN_SLOT_COMMAND",
        "LAWN_TX_CONFIG",
        "LAWN_TX_BEAM",
        "LAWN_LINK_REPORT",
        "LAWN_END_OF_RUN",
        "LAWN_END_OF_RUN_ACK",
    ]
