"""Replay, verify, tlog export, report and Foxglove channels on one real recorded SITL run.

One module-scoped run (``lawn-swipt run --duration 10``, real processes and UDP) of the paper
scenario with ``target_eps = 0.05`` and no SE floor, so decode failures (and with them the
controllers' memory resets that ``verify`` must reproduce) occur in 10 s.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from logs import open_run
from logs.foxglove import FOXGLOVE_SCHEMAS
from logs.recorder import DEFAULT_LOG_EPOCH_NS
from logs.replay import select_frames
from logs.tlog import read_tlog, split_frames, tlog_records
from protocol.mavlink import MavCodec, load_dialect
from protocol.scenario_load import dump_scenario, load_scenario, parse_scenario, with_overrides

CLI = [sys.executable, "-m", "lawn_swipt.cli"]
VENV_BIN = Path(sys.executable).parent


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("recorded")
    scenario = with_overrides(load_scenario(None), {"link.target_eps": 0.05, "link.se_threshold_bps_hz": 0.0})
    path = root / "scenario.yaml"
    path.write_text(dump_scenario(scenario))
    out = root / "run"
    res = _cli("run", path, "--duration", "10", "--out", out, timeout=240)
    assert res.returncode == 0, res.stderr
    return out


def _frames(data: bytes) -> list[bytes]:
    frames, skipped = split_frames(data)
    assert skipped == 0
    return frames


# ---------------------------------------------------------------------------------- replay
def test_replay_delivers_every_frame_in_order_with_timing(run_dir: Path) -> None:
    expected = select_frames(open_run(run_dir), vehicle=2, start_s=2.0, end_s=7.0)
    assert expected and all(f.uas_id == 2 for f in expected)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    port = sock.getsockname()[1]
    got: list[tuple[float, bytes]] = []
    stop = threading.Event()

    def listen() -> None:
        while not stop.is_set():
            try:
                data, _ = sock.recvfrom(65535)
            except TimeoutError:
                continue
            got.append((time.monotonic(), data))

    thread = threading.Thread(target=listen, daemon=True)
    thread.start()
    res = _cli("replay", run_dir, "--to", f"udpout:127.0.0.1:{port}", "--vehicle", 2, "--start", 2, "--end", 7)
    time.sleep(0.3)
    stop.set()
    thread.join()
    sock.close()
    assert res.returncode == 0, res.stderr
    # every recorded frame, in order, byte for byte, decoded by pymavlink (through our adapter)
    codec = MavCodec(0, 0)
    sent = [fr for f in expected for fr in _frames(f.data)]
    received = [fr for _, d in got for fr in _frames(d)]
    assert received == sent
    decoded = [m for _, d in got for m in codec.parse_datagram(d).messages]
    assert len(decoded) == len(sent) and all(m.get_srcSystem() == 2 for m in decoded)
    # Paced by simulated time, not sent as fast as possible: a send is never before its instant
    # t0 + (t - t_first) / speed, so the replay took at least the window's sim span. (How late
    # sends are is the machine's load, not the replay's: that is printed, not asserted; the
    # schedule itself is tested on a simulated clock in test_logs_replay.py.)
    t_log = np.array([f.log_time_ns for f in expected]) * 1e-9
    assert t_log[-1] - t_log[0] >= 4.9  # the 5-s window
    m = re.search(r"in ([0-9.]+) s \(sim span ([0-9.]+) s at x1;", res.stdout)
    assert m, res.stdout
    wall_s, span_s = float(m.group(1)), float(m.group(2))  # both printed to 0.1 s
    assert abs(span_s - (t_log[-1] - t_log[0])) <= 0.05 and wall_s >= span_s, res.stdout
    arrivals = np.array([t for t, _ in got])
    assert np.all(np.diff(arrivals) >= 0)


# ---------------------------------------------------------------------------------- verify
def _rewrite_with_altered_decision(src: Path, dst: Path, slot: int) -> None:
    """Copy a gcs.mcap, changing one UAS's u in the decision record of ``slot``."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as fin, open(dst, "wb") as fout:
        reader = make_reader(fin)
        writer = Writer(fout)
        header = reader.get_header()
        writer.start(profile=header.profile, library=header.library)
        for meta in reader.iter_metadata():
            writer.add_metadata(meta.name, meta.metadata)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas.get(channel.schema_id, 0), channel.metadata
                )
            data = message.data
            if channel.topic == "/gcs/decision":
                record = json.loads(data)
                if record["slot"] == slot:
                    record["uas"][0]["u_mps2"][0] += 1e-3  # 1000 times the tolerance
                    data = json.dumps(record).encode()
            writer.add_message(channels[channel.id], message.log_time, data, message.publish_time, message.sequence)
        writer.finish()


def test_verify_passes_on_the_run_and_names_an_altered_slot(run_dir: Path, tmp_path: Path) -> None:
    res = _cli("verify", run_dir, "--json")
    assert res.returncode == 0, res.stdout + res.stderr
    out = json.loads(res.stdout)
    assert out["ok"] and out["slots_checked"] == 100 and out["mismatches"] == []
    summary = json.loads(_cli("log", "cat", run_dir, "--topic", "/gcs/summary").stdout.splitlines()[-1])
    failures = sum(
        1
        for line in _cli(
            "log", "cat", run_dir, "--topic", "/uas1/link", "--topic", "/uas2/link", "--topic", "/uas3/link"
        ).stdout.splitlines()
        if '"decoded": false' in line
    )
    assert summary["value"]["slots"] == 100 and failures > 0  # resets were exercised and reproduced
    altered = tmp_path / "altered"
    shutil.copytree(run_dir, altered)
    _rewrite_with_altered_decision(run_dir / "gcs.mcap", altered / "gcs.mcap", slot=42)
    res = _cli("verify", altered)
    assert res.returncode == 1, res.stdout + res.stderr
    lines = [line for line in res.stdout.splitlines() if line.startswith("slot ")]
    assert len(lines) == 1 and lines[0].startswith("slot 42 ") and "u_mps2" in lines[0]


# ---------------------------------------------------------------------------------- tlog
def test_tlog_round_trips_through_pymavlink_and_mavlogdump(run_dir: Path, tmp_path: Path) -> None:
    from pymavlink import mavutil

    path = tmp_path / "run.tlog"
    res = _cli("export-tlog", run_dir, "-o", path)
    assert res.returncode == 0, res.stderr
    expected = [(usec, frame) for usec, frame, _ in tlog_records(open_run(run_dir)) if frame]
    assert read_tlog(path) == expected
    saved = mavutil.mavlink
    mavutil.mavlink = load_dialect()  # our dialect, so LAWN_* frames decode too
    try:
        conn = mavutil.mavlink_connection(str(path))
        got = []
        while (msg := conn.recv_match()) is not None:
            if msg.get_type() != "BAD_DATA":
                got.append((round(msg._timestamp * 1e6), bytes(msg.get_msgbuf())))
        conn.close()
    finally:
        mavutil.mavlink = saved
    assert [f for _, f in got] == [f for _, f in expected]
    # pymavlink keeps the stamp as a float of seconds since 1970: 1 us resolution needs 2^-52 *
    # 1.8e9 s = 0.4 us of float64 resolution, so the round trip is exact to +-1 us.
    assert max(abs(a - b) for (a, _), (b, _) in zip(got, expected, strict=True)) <= 1
    n_local = sum(1 for _, f in expected if f[0] == 0xFD and int.from_bytes(f[7:10], "little") == 32)
    dump = subprocess.run(
        [sys.executable, str(VENV_BIN / "mavlogdump.py"), "--types", "LOCAL_POSITION_NED", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert dump.returncode == 0, dump.stderr
    lines = [line for line in dump.stdout.splitlines() if "LOCAL_POSITION_NED" in line]
    assert n_local > 0 and len(lines) == n_local


# ---------------------------------------------------------------------------------- report
def test_report_writes_non_empty_figures_csv_and_html(run_dir: Path, tmp_path: Path) -> None:
    import matplotlib.image as mpimg

    out = tmp_path / "report"
    res = _cli("report", run_dir, "-o", out)
    assert res.returncode == 0, res.stderr
    for name in ("trajectories", "objective", "link", "tracking"):
        img = mpimg.imread(out / f"{name}.png")
        assert img.shape[0] > 300 and img.shape[1] > 500
        assert float(np.std(img[..., :3])) > 0.02  # not blank: lines and labels on white
    rows = (out / "timeseries.csv").read_text().splitlines()
    # header + one row per UAS and slot of the flight: the 100 commanded slots and the state the
    # last one ended in (not the failsafe hold a vehicle flies until the launcher stops it)
    assert len(rows) == 1 + 3 * 101
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 4 and "<table>" in page and "src='http" not in page


# ---------------------------------------------------------------------------------- foxglove
def test_foxglove_messages_validate_and_match_the_run(run_dir: Path) -> None:
    from jsonschema import Draft202012Validator
    from mcap.reader import make_reader

    validators = {name: Draft202012Validator(schema) for name, schema in FOXGLOVE_SCHEMAS.items()}
    for schema in FOXGLOVE_SCHEMAS.values():
        Draft202012Validator.check_schema(schema)
    counts: dict[str, int] = {}
    scenes: list[dict] = []
    run = open_run(run_dir)
    scenario = parse_scenario(run.scenario)
    decisions = {r.value["slot"]: r.value for r in run.messages(["/gcs/decision"])}
    with open(run_dir / "gcs.mcap", "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages():
            if schema is None or not schema.name.startswith("foxglove."):
                continue
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            assert json.loads(schema.data) == FOXGLOVE_SCHEMAS[schema.name]
            value = json.loads(message.data)
            validators[schema.name].validate(value)
            counts[schema.name] = counts.get(schema.name, 0) + 1
            sim_ns = message.log_time - DEFAULT_LOG_EPOCH_NS  # MCAP log_time: the epoch + sim time
            stamps = [value["timestamp"]] if "timestamp" in value else []
            stamps += [e["timestamp"] for e in value.get("transforms", []) + value.get("entities", [])]
            assert stamps and all(st["sec"] * 10**9 + st["nsec"] == message.log_time for st in stamps)  # a real date
            n = round(sim_ns / 1e8)
            if schema.name == "foxglove.LocationFix" and n in decisions:
                k = int(channel.topic.split("/")[2][3:])
                est = next(u["estimate"] for u in decisions[n]["uas"] if u["id"] == k)
                x, y, _ = scenario.origin.to_plane(value["latitude"], value["longitude"], value["altitude"])
                assert abs(x - est["x_m"]) < 1e-6 and abs(y - est["y_m"]) < 1e-6  # degrees carry ~1e-9 m
            if schema.name == "foxglove.FrameTransforms":
                assert channel.topic == "/tf"
                frames = {tf["child_frame_id"]: tf for tf in value["transforms"]}
                assert {tf["parent_frame_id"] for tf in value["transforms"]} == {"world"}
                for z in scenario.nfz:  # every moving NFZ's frame where the NFZ is at that time
                    if z.is_mobile:
                        cx, cy = z.centre_at(sim_ns * 1e-9)
                        pos = frames[f"nfz/{z.name}"]["translation"]  # rounded to the millimetre
                        assert abs(pos["x"] - cx) <= 5e-4 and abs(pos["y"] - cy) <= 5e-4 and pos["z"] == 0.0
                    else:
                        assert f"nfz/{z.name}" not in frames
                if n in decisions:  # every UAS's frame at the GCS's estimate, heading as ENU yaw
                    for u in decisions[n]["uas"]:
                        tf = frames[f"uas{u['id']}"]
                        assert abs(tf["translation"]["x"] - u["estimate"]["x_m"]) <= 5e-4
                        assert abs(tf["translation"]["y"] - u["estimate"]["y_m"]) <= 5e-4
                        yaw = 2 * math.atan2(tf["rotation"]["z"], tf["rotation"]["w"])
                        assert abs(math.remainder(yaw - u["estimate"]["theta_rad"], 2 * math.pi)) <= 1e-8
            if channel.topic == "/foxglove/scene":
                scenes.append(value)
    # One scene: the static NFZs where they are in the world; each moving NFZ and each UAS a
    # marker in its own frame, frame-locked, so the transforms above move it.
    assert len(scenes) == 1
    entities = {e["id"]: e for e in scenes[0]["entities"]}
    for z in scenario.nfz:
        e = entities[f"nfz/{z.name}"]
        cyl = e["cylinders"][0]
        assert abs(cyl["size"]["x"] - 2 * z.radius_m) <= 5e-4
        if z.is_mobile:
            assert e["frame_id"] == f"nfz/{z.name}" and e["frame_locked"]
            assert cyl["pose"]["position"]["x"] == 0.0 and cyl["pose"]["position"]["y"] == 0.0
        else:
            assert e["frame_id"] == "world" and not e["frame_locked"]
            assert abs(cyl["pose"]["position"]["x"] - z.centre_m[0]) <= 5e-4
            assert abs(cyl["pose"]["position"]["y"] - z.centre_m[1]) <= 5e-4
    for u in scenario.uas:
        e = entities[f"uas{u.id}"]
        assert e["frame_id"] == f"uas{u.id}" and e["frame_locked"] and e["spheres"]
    assert counts["foxglove.LocationFix"] == 3 * 100 and counts["foxglove.FrameTransforms"] == 100
    assert counts["foxglove.SceneUpdate"] == 1 + 9  # the scene, then a trail segment at slots 10, 20, ... 90


# ---------------------------------------------------------------------------------- records
def test_every_json_record_matches_its_derived_schema_and_reads_back(run_dir: Path) -> None:
    """What the writers wrote: each JSON channel but the Foxglove ones carries a record kind's
    schema (derived from the dataclass, registered as is), every message passes that schema in
    the recorder's checker and in jsonschema, and reads back as its kind to the same JSON."""
    from jsonschema import Draft202012Validator
    from mcap.reader import make_reader

    from logs import check_record, schema_of
    from logs.records import RECORD_KINDS, RECORDS_VERSION

    kinds: dict[str, int] = {}
    for path in sorted(run_dir.glob("*.mcap")):
        with open(path, "rb") as fh:
            reader = make_reader(fh)
            meta = {m.name: m.metadata for m in reader.iter_metadata()}
            assert meta["run"]["records_version"] == str(RECORDS_VERSION)
            for schema, channel, message in reader.iter_messages():
                if channel.message_encoding != "json" or schema.name.startswith("foxglove."):
                    continue
                kind = RECORD_KINDS[schema.name]  # no generic JSON channel left
                assert channel.topic == f"/{path.stem}/{kind.TOPIC}"
                derived = schema_of(kind)
                assert json.loads(schema.data) == derived
                value = json.loads(message.data)
                check_record(value, derived)
                Draft202012Validator(derived).validate(value)
                assert kind.from_record(value).to_record() == value
                kinds[schema.name] = kinds.get(schema.name, 0) + 1
    assert kinds["lawn_swipt.GcsDecision"] == kinds["lawn_swipt.GcsTiming"] == 100
    assert kinds["lawn_swipt.UasTruth"] == 3 * 101  # each slot flown, then the final state
    assert {"lawn_swipt.GcsReference", "lawn_swipt.GcsSummary", "lawn_swipt.UasCounters", "lawn_swipt.LinkDraw"} <= set(
        kinds
    )


def _rewrite_as_records_version_1(src: Path, dst: Path) -> None:
    """Copy a run's file as the release before the records version wrote it: no
    ``records_version`` in the run metadata, the decision's ``predicted_sinr`` and
    ``r_req_bits_per_use`` under their old names."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as fin, open(dst, "wb") as fout:
        reader = make_reader(fin)
        writer = Writer(fout)
        header = reader.get_header()
        writer.start(profile=header.profile, library=header.library)
        for meta in reader.iter_metadata():
            data = {k: v for k, v in meta.metadata.items() if not (meta.name == "run" and k == "records_version")}
            writer.add_metadata(meta.name, data)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas.get(channel.schema_id, 0), channel.metadata
                )
            data = message.data
            if channel.topic == "/gcs/decision":
                record = json.loads(data)
                record["r_req_bits_per_use"] = record.pop("rate_req_bits_per_use")
                for u in record["uas"]:
                    u["predicted_sinr"] = u.pop("sinr")
                data = json.dumps(record).encode()
            writer.add_message(channels[channel.id], message.log_time, data, message.publish_time, message.sequence)
        writer.finish()


def test_a_records_version_1_run_reads_as_this_one(run_dir: Path, tmp_path: Path) -> None:
    from logs.records import DecisionRecord
    from logs.report import run_series
    from logs.summary import summarise_run

    old = tmp_path / "v1"
    shutil.copytree(run_dir, old)
    for path in run_dir.glob("*.mcap"):
        _rewrite_as_records_version_1(path, old / path.name)
    a, b = open_run(run_dir), open_run(old)
    assert "records_version" not in b.file("gcs").metadata["run"]
    assert b.records(DecisionRecord, "gcs") == a.records(DecisionRecord, "gcs")
    sa, sb = run_series(a), run_series(b)
    for k, series in sa["uas"].items():
        for name, values in series.items():
            np.testing.assert_array_equal(sb["uas"][k][name], values, err_msg=f"uas {k} {name}")
    assert summarise_run(old).uas == summarise_run(run_dir).uas
    res = _cli("verify", old, "--json")
    assert res.returncode == 0 and json.loads(res.stdout)["ok"], res.stdout + res.stderr


# ---------------------------------------------------------------------------------- bad input
def test_missing_foreign_and_truncated_logs_give_clear_errors(run_dir: Path, tmp_path: Path) -> None:
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "gcs.mcap").write_bytes(b"PK\x03\x04 this is a zip file, not MCAP" * 10)
    cut = tmp_path / "cut"
    shutil.copytree(run_dir, cut)
    data = (cut / "gcs.mcap").read_bytes()
    (cut / "gcs.mcap").write_bytes(data[: len(data) // 2])  # mid-chunk
    commands = [
        ("verify",),
        ("report", "-o", tmp_path / "r"),
        ("export-tlog", "-o", tmp_path / "x.tlog"),
        ("replay", "--to", "udpout:127.0.0.1:9", "--speed", "inf"),
    ]
    for target in (tmp_path / "missing", foreign):
        for cmd in commands:
            res = _cli(cmd[0], target, *cmd[1:])
            assert res.returncode == 2 and "Traceback" not in res.stderr, (cmd, res.stderr)
            assert "error: " in res.stderr.strip().splitlines()[-1]
    for cmd in commands:
        res = _cli(cmd[0], cut, *cmd[1:])
        assert "Traceback" not in res.stderr, (cmd, res.stderr)
        assert res.returncode in (0, 1, 2)
        text = res.stdout + res.stderr
        assert "gcs.mcap" in text and ("read partially" in text or "stopped by" in text or "error" in text), (cmd, text)
