"""MCAP run logs: write, read back merged, schemas, metadata, pymavlink decoding, determinism."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import pytest
from mcap.reader import make_reader

from logs import LogError, McapLog, SchemaViolation, create_run_dir, open_run, schema_of, sim_time_ns
from logs.records import (
    BeamformingRecord,
    DecisionRecord,
    EstimateRecord,
    LinkDrawRecord,
    ResumeRecord,
    TimingRecord,
    TruthRecord,
    UasDecisionRecord,
)
from protocol import load_scenario, parse_scenario
from protocol.mavlink import LinkReport, MavCodec, SlotCommand, load_dialect


def _clock(start: int):
    counter = itertools.count(start, 1000)
    return lambda: next(counter)


def _decision(slot: int) -> DecisionRecord:
    return DecisionRecord(
        slot=slot,
        t_s=slot * 0.1,
        fbl_formula="correct",
        rate_req_bits_per_use=1.7,
        g_min=24.0,
        frame_bits=256,
        scheme="exact",
        controller="mpc",
        uas=(
            UasDecisionRecord(
                id=1,
                estimate=EstimateRecord(500.0 - slot, 230.0, 3.1, 10.0),
                u_mps2=(0.1 * slot, -0.2),
                alpha=0.6,
                sinr=25.0,
                g_min=24.0,
                rate_bits_per_use=1.7,
                rate_req_bits_per_use=1.7,
                eps=1e-3,
                harvested_power_w=float("nan"),  # infeasible slots log null
                received_power_w=1e-6,
                mpc_cost=1.0,
                r_st_bits=0.0,
                mpc_status="solved",
                served=True,
                feasible=True,
                reason="",
            ),
        ),
        beamforming=BeamformingRecord(
            status="optimal",
            objective=1.5,
            total_power_w=10.0,
            iterations=1,
            objective_history=(1.5,),
            sdp_rank=(1,),
            probe_age=0,
            probe_gained=False,
            w_re=((1.0, 0.0),),
            w_im=((0.0, 1.0),),
            v_re=((0.1, 0.0), (0.0, 0.1)),
            v_im=((0.0, 0.0), (0.0, 0.0)),
        ),
        objective=1.5,
        status="ok",
    )


def _write_run(root: Path, wall_start: int) -> Path:
    scenario = load_scenario()
    run = create_run_dir(root, "unit")
    gcs_codec, uas_codec = MavCodec(255, 190), MavCodec(1, 1)
    wall = _clock(wall_start)  # one wall clock shared by both "processes": call order = real order
    with (
        McapLog(run, "gcs", scenario=scenario, wall_clock_ns=wall) as gcs,
        McapLog(run, "uas1", scenario=scenario, wall_clock_ns=wall) as uas,
    ):
        for slot in range(30):
            t = sim_time_ns(slot * 0.1)
            frame = gcs_codec.encode_slot_command(
                SlotCommand(1, slot, t // 1000, 0.1 * slot, -0.2, 0.6, 1.7, 1e-3, 256)
            )
            gcs.write_record(_decision(slot), t)
            gcs.write_record(TimingRecord(slot, slot * 0.1, 0.001, 0.001, 0.003, 0.001), t)
            gcs.write_mavlink("tx", "uas1", frame, t)
            uas.write_mavlink("rx", "gcs", frame, t)
            uas.write_record(
                LinkDrawRecord(slot, slot * 0.1, 1, slot % 7 != 3, 25.0, 1e-3, 0.5, 1.7, 256, 1e-7, 1e-9, 1e-6, False),
                t,
            )
            uas.write_record(
                TruthRecord(slot, slot * 0.1, 1, 500.0 - slot, 230.0, 3.1, 10.0, (0.1 * slot, -0.2), 44000.0, 0.5, 0.0),
                t + 50_000_000,
            )
            report = uas_codec.encode_link_report(
                LinkReport(slot, t // 1000, slot, True, 25.0, 1e-3, 1e-6, 1e-6 * slot, 44000.0, 0.5)
            )
            uas.write_mavlink("tx", "gcs", report, t + 50_000_000)
            gcs.write_mavlink("rx", "uas1", report, t + 50_000_000)
    return run


def test_write_then_read_back_merged(tmp_path: Path) -> None:
    run = _write_run(tmp_path, wall_start=1_700_000_000_000_000_000)
    assert sorted(p.name for p in run.iterdir()) == ["gcs.mcap", "uas1.mcap"]  # renamed from .partial
    log = open_run(run)
    assert log.finished and [f.process for f in log.files] == ["gcs", "uas1"]
    assert all(f.error is None and f.bytes_read == f.file_size_bytes for f in log.files)
    records = list(log.messages())
    assert len(records) == log.message_count == 30 * 8
    keys = [(r.log_time_ns, r.publish_time_ns) for r in records]
    assert keys == sorted(keys)  # merged by sim time, wall clock breaking ties
    # a frame's send (gcs tx) precedes its receive (uas rx) at the same sim time
    first = [r.topic for r in records if r.log_time_ns == 0 and "mavlink" in r.topic]
    assert first == ["/gcs/mavlink/tx/uas1", "/uas1/mavlink/rx/gcs"]
    decisions = [r.value for r in records if r.topic == "/gcs/decision"]
    assert [d["slot"] for d in decisions] == list(range(30))
    assert decisions[0]["uas"][0]["harvested_power_w"] is None  # NaN became null
    commands = [m for r in records if r.topic == "/uas1/mavlink/rx/gcs" for m in r.value]
    assert [SlotCommand.from_message(m).slot for m in commands] == list(range(30))
    reports = [m for r in records if r.topic == "/gcs/mavlink/rx/uas1" for m in r.value]
    assert [m.get_type() for m in reports] == ["LAWN_LINK_REPORT"] * 30
    # the resolved scenario comes back as metadata and parses to the same scenario
    assert parse_scenario(log.scenario) == load_scenario()
    meta = log.file("gcs").metadata
    assert meta["run"]["fbl_formula"] == "correct" and meta["end"]["status"] == "ok"
    assert log.file("gcs").attachments["lawn_swipt.xml"].startswith(b"<?xml")


def test_channels_schemas_and_metadata_as_mcap_sees_them(tmp_path: Path) -> None:
    run = _write_run(tmp_path, wall_start=1)
    with open(run / "gcs.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    channels = {c.topic: c for c in summary.channels.values()}
    raw = channels["/gcs/mavlink/tx/uas1"]
    assert raw.message_encoding == "mavlink2" and raw.schema_id == 0
    info = load_dialect().LAWN_DIALECT_INFO
    assert raw.metadata["dialect"] == "lawn_swipt" and raw.metadata["dialect_xml_sha256"] == info.xml_sha256
    assert (raw.metadata["direction"], raw.metadata["process"], raw.metadata["peer"]) == ("tx", "gcs", "uas1")
    decision = channels["/gcs/decision"]
    schema = summary.schemas[decision.schema_id]
    assert decision.message_encoding == "json" and schema.encoding == "jsonschema"
    assert json.loads(schema.data)["title"] == "lawn_swipt.GcsDecision"
    assert summary.statistics.message_count == 30 * 4


def test_pymavlink_decodes_the_recorded_frames(tmp_path: Path) -> None:
    """Independently of our parser: pymavlink's own stream parser reads the raw channel bytes."""
    run = _write_run(tmp_path, wall_start=1)
    d = load_dialect()
    mav = d.MAVLink(None)
    with open(run / "uas1.mcap", "rb") as f:
        reader = make_reader(f)
        data = b"".join(m.data for _, ch, m in reader.iter_messages() if ch.message_encoding == "mavlink2")
    msgs = mav.parse_buffer(data)
    assert [m.get_type() for m in msgs].count("LAWN_SLOT_COMMAND") == 30
    assert [m.get_type() for m in msgs].count("LAWN_LINK_REPORT") == 30


def test_content_is_deterministic_across_wall_clocks(tmp_path: Path) -> None:
    a = open_run(_write_run(tmp_path / "a", wall_start=10))
    b = open_run(_write_run(tmp_path / "b", wall_start=10**18))

    def content(log):
        return [
            (r.topic, r.log_time_ns, r.sequence, r.data)
            for r in log.messages()
            if r.message_encoding == "json" and "timing" not in r.topic
        ]

    assert content(a) == content(b) and len(content(a)) == 90


def test_schema_violations_and_misuse_are_log_errors(tmp_path: Path) -> None:
    with McapLog(tmp_path, "gcs") as log:
        bad = _decision(0).to_record()
        del bad["uas"][0]["alpha"]
        with pytest.raises(SchemaViolation, match=r"uas\[0\]: missing required key 'alpha'"):
            log.write_json("/gcs/decision", bad, 0, schema_of(DecisionRecord))
        with pytest.raises(SchemaViolation):
            log.write_json("/gcs/truth", {"slot": "one"}, 0, schema_of(TruthRecord))
        with pytest.raises(SchemaViolation, match=r"\$\.start_slot: expected integer, got str"):
            log.write_record(ResumeRecord("one"), 0)  # type: ignore[arg-type]
        # a NaN where the schema wants a number: nulled, then refused with its key path (the
        # encoder would write it as null silently; the recorder must not)
        with pytest.raises(SchemaViolation, match=r"\$\.t_s: expected number"):
            log.write_record(TimingRecord(1, float("nan"), 0.0, 0.0, 0.0, 0.0), 0)
        with pytest.raises(LogError):
            log.write_mavlink("sideways", "uas1", b"", 0)  # type: ignore[arg-type]
        with pytest.raises(LogError):
            log.write_json("/gcs/x", {"a": 1}, -5)
        with pytest.raises(LogError):
            log.write_json("/gcs/x", {"w": 1 + 2j}, 0)
        with pytest.raises(LogError):
            McapLog(tmp_path, "gcs")  # the same process twice in a run
        log.write_json("/gcs/x", {"a": 1}, 0)
    with pytest.raises(LogError):
        log.write_json("/gcs/x", {"a": 1}, 0)  # closed
    with pytest.raises(LogError):
        open_run(tmp_path / "nothing")


def test_the_checker_names_the_key_path_of_what_breaks_the_schema() -> None:
    """The one checker, on a decision record changed one key at a time: its verdict, and the
    key path and reason it gives."""
    import copy

    from logs.schemas import RecordChecker

    def mutate(path: tuple, value: object) -> dict:
        rec = copy.deepcopy(_decision(3).to_record())
        rec["uas"][0]["harvested_power_w"] = None  # plain JSON: NaN is nulled before the check
        node = rec
        for key in path[:-1]:
            node = node[key]
        if value is KeyError:
            del node[path[-1]]
        else:
            node[path[-1]] = value
        return rec

    cases = [
        (("slot",), 4, None),
        (("slot",), 4.5, "$.slot: expected integer, got float"),
        (("slot",), True, "$.slot: expected integer, got bool"),
        (("t_s",), 1, None),
        (("t_s",), "0.1", "$.t_s: expected number, got str"),
        (("fbl_formula",), "paper", None),
        (("fbl_formula",), "other", "$.fbl_formula: 'other' not one of ['correct', 'paper']"),
        (("uas", 0, "u_mps2"), [1.0], "$.uas[0].u_mps2: at least 2 items, got 1"),
        (("uas", 0, "u_mps2"), [1.0, 2.0, 3.0], "$.uas[0].u_mps2: at most 2 items, got 3"),
        (("uas", 0, "u_mps2"), [1.0, None], "$.uas[0].u_mps2[1]: expected number, got NoneType"),
        (("uas", 0, "alpha"), KeyError, "$.uas[0]: missing required key 'alpha'"),
        (("uas", 0, "eps"), None, None),
        (("uas", 0, "estimate", "v_mps"), [1.0], "$.uas[0].estimate.v_mps: expected number, got list"),
        (("beamforming", "w_re"), [[1.0], [False]], "$.beamforming.w_re[1][0]: expected number, got bool"),
        (("beamforming", "v_re"), [[1.0, 2]], None),
        (("beamforming", "v_im"), [1.0], "$.beamforming.v_im[0]: expected array, got float"),
        (("objective",), None, None),
        (("uas", 0, "extra"), {"anything": [1, "x"]}, None),
        (("status",), KeyError, "$: missing required key 'status'"),
    ]
    checker = RecordChecker()
    schema = schema_of(DecisionRecord)
    for path, value, expected in cases:
        rec = mutate(path, value)
        assert checker.matches(rec, schema) is (expected is None), (path, value)
        if expected is None:
            checker(rec, schema)
        else:
            with pytest.raises(SchemaViolation) as err:
                checker(rec, schema)
            assert str(err.value) == expected
