"""Typed log records: every kind round-trips, its derived schema accepts what it writes, old
records versions are read with their old names mapped and newer ones refused in one line."""

from __future__ import annotations

import dataclasses
import json
import typing
from pathlib import Path
from typing import Any

import orjson
import pytest
from jsonschema import Draft202012Validator

from logs import LogError, McapLog, SchemaViolation, check_record, open_run, schema_of
from logs.records import (
    RECORD_KINDS,
    RECORDS_VERSION,
    RENAMES,
    BeamformingRecord,
    CountersRecord,
    DecisionRecord,
    EstimateRecord,
    FailsafeRecord,
    FenceRecord,
    LandedRecord,
    LinkDrawRecord,
    ReferenceRecord,
    ResumeRecord,
    SolverFailureRecord,
    SummaryRecord,
    TimingRecord,
    TruthRecord,
    UasDecisionRecord,
)

_PARSER = {"bad_crc": 0, "bytes": 4096, "datagrams": 12, "frames": 30, "ignored": 3, "replayed": 1}


def _uas_decision(k: int, harvested_w: float | None = 5.2e-7) -> UasDecisionRecord:
    return UasDecisionRecord(
        id=k,
        estimate=EstimateRecord(500.0 - k, 230.0, -2.5, 11.75),
        u_mps2=(0.9, -0.7),
        alpha=0.002,
        sinr=0.495,
        g_min=0.494,
        rate_bits_per_use=0.4766,
        rate_req_bits_per_use=0.4765625,
        eps=1e-3,
        harvested_power_w=harvested_w,
        received_power_w=6.6e-7,
        mpc_cost=19.75,
        r_st_bits=0.0,
        mpc_status="solved",
        served=True,
        feasible=k != 2,
        reason="" if k != 2 else "rate",
    )


def _decision(slot: int = 3, harvested_w: float | None = 5.2e-7) -> DecisionRecord:
    return DecisionRecord(
        slot=slot,
        t_s=slot * 0.1,
        fbl_formula="correct",
        rate_req_bits_per_use=0.4765625,
        g_min=0.495,
        frame_bits=488,
        scheme="exact",
        controller="mpc",
        uas=(_uas_decision(1, harvested_w), _uas_decision(2)),
        beamforming=BeamformingRecord(
            status="Solved,Solved",
            objective=1.37e-6,
            total_power_w=10.0,
            iterations=2,
            objective_history=(1.2e-6, 1.37e-6),
            sdp_rank=(1, 1),
            probe_age=0,
            probe_gained=False,
            w_re=((0.7, 0.6), (0.1, -0.2)),
            w_im=((0.0, 0.1), (0.2, 0.0)),
            v_re=((1e-9, 0.0), (0.0, 1e-9)),
            v_im=((0.0, -1e-10), (1e-10, 0.0)),
        ),
        objective=4.2e7,
        status="degraded",
    )


def _examples() -> list[Any]:
    """One record of every kind (the nested ones inside the decision)."""
    return [
        _decision(),
        TimingRecord(3, 0.3, 0.001, 0.002, 0.004, 0.0008),
        ReferenceRecord(
            2,
            0.1,
            True,
            (0.0, 0.1),
            (500.0, 499.2),
            (230.0, 229.3),
            (-2.38, -2.38),
            (10.0, 10.1),
            (-0.1, -0.1),
            (0.1, 0.1),
        ),
        SummaryRecord(
            slots=728,
            end_reason="all arrived",
            done_slot={1: 588, 2: 545},
            first_arrival_slot={1: 570},
            commands_sent={1: 588, 2: 545},
            lost=(3,),
            missed_deadlines=0,
            lockstep=True,
            scheme="exact",
            controller="mpc",
            slot_time_s={"p50": 0.0027, "p90": 0.0044, "p99": 0.007, "max": 0.025},
            unknown_systems=1,
            parser=dict(_PARSER),
            start_slot=0,
            reacquired=(),
            signing="required",
            frame_bits=488,
            unlogged_rejected_datagrams=0,
            rejected={"unsigned_not_applied": 3},
            solver_failures={"beamforming": 2, "beamforming_injected": 1, "mpc": 0},
        ),
        ResumeRecord(120),
        SolverFailureRecord(
            slot=196,
            t_s=19.6,
            scheme="exact",
            solver="clarabel",
            error="panic: Eigval error: Eigen(1)",
            injected=False,
            fallback="previous",
            uas_ids=(1, 2),
            position_m=((500.0, 230.0), (100.0, 500.0)),
            altitude_m=(20.0, 20.0),
            rate_req_bits_per_use=(0.4765625, 0.4765625),
            mpc_cost=(1.0, 2.5),
            eh_efficiency=(0.8, 0.8),
            previous_alpha=(0.3, 0.0),
            previous_served=(True, False),
            previous_probe_age=3,
            previous_probe_gained=False,
        ),
        SolverFailureRecord(
            0,
            0.0,
            "paper",
            "cvxpy-clarabel (p4)",
            "injected",
            True,
            "mrt",
            (1,),
            ((1.0, 2.0),),
            (20.0,),
            (0.375,),
            (1.0,),
            (0.8,),
            None,
            None,
            0,
            False,
        ),
        TruthRecord(4, 0.4, 1, 497.1, 227.2, -2.37, 9.7, (2.6, 0.7), 43982.0, 0.4998, 1.6e-7, wind_mps=(-1.8, -0.1)),
        TruthRecord(589, 58.9, 1, 20.0, 30.0, 1.0, 5.0, (0.0, 0.0), 40000.0, 0.46, 6.7e-5, final=True),
        LinkDrawRecord(4, 0.4, 1, True, 0.495, 1e-3, 0.77, 0.4765625, 1024, 2.2e-7, 4.4e-7, 5.3e-7, False),
        CountersRecord(
            uas_id=1,
            slots=588,
            decoded=587,
            failed_decodes=1,
            stale_commands=2,
            out_of_range_commands=0,
            foreign_commands=0,
            skipped_slots=0,
            rejected_setpoints=1,
            failsafe_events=0,
            failsafe_resumes=0,
            hold_slots=0,
            unlogged_rejected_datagrams=0,
            unapplicable={"ValueError": 2},
            signing="required",
            tx_chunks_bad=0,
            tx_slots_dropped=0,
            parser=dict(_PARSER),
            rejected={"far_future_commands": 1},
        ),
        FailsafeRecord("hold", 300, (120.0, -40.0), 1.2),
        FenceRecord(12, 1.2, 1, "setpoint", (4.0, 0.0), (-4.0, 4.0), "nfz", "NFZ1", -0.5),
        LandedRecord(310, 310, "duration reached", (120.0, -40.0)),
    ]


def _through_json(record: dict[str, Any]) -> Any:
    return json.loads(orjson.dumps(record, option=orjson.OPT_SORT_KEYS))


def test_every_kind_has_an_example() -> None:
    assert {type(r).TITLE for r in _examples()} == set(RECORD_KINDS)
    assert len({k.TOPIC for k in RECORD_KINDS.values()}) == len(RECORD_KINDS)  # one topic per kind


@pytest.mark.parametrize("record", _examples(), ids=lambda r: type(r).__name__)
def test_round_trip_through_json(record: Any) -> None:
    kind = type(record)
    data = _through_json(record.to_record())
    back = kind.from_record(data)
    assert back == record
    assert back.to_record() == data  # and symmetric the other way
    assert dataclasses.is_dataclass(kind) and kind.__dataclass_params__.frozen  # type: ignore[attr-defined]


@pytest.mark.parametrize("record", _examples(), ids=lambda r: type(r).__name__)
def test_derived_schema_matches_the_dataclass_and_accepts_its_records(record: Any) -> None:
    kind = type(record)
    schema = schema_of(kind)
    Draft202012Validator.check_schema(schema)
    fields = dataclasses.fields(kind)
    assert schema["title"] == kind.TITLE
    assert list(schema["properties"]) == [f.name for f in fields]
    assert schema["required"] == [
        f.name for f in fields if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]
    data = record.to_record()
    assert set(data) <= set(schema["properties"]) and set(schema["required"]) <= set(data)
    check_record(data, schema)  # the recorder's checker
    Draft202012Validator(schema).validate(data)  # and an independent one


def test_schema_types_follow_the_annotations() -> None:
    props = schema_of(DecisionRecord)["properties"]
    assert props["slot"] == {"type": "integer"} and props["t_s"] == {"type": "number"}
    assert props["objective"] == {"type": ["number", "null"]}
    assert props["fbl_formula"] == {"type": "string", "enum": list(typing.get_args(typing.Literal["correct", "paper"]))}
    uas = props["uas"]["items"]["properties"]
    assert uas["u_mps2"] == {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}
    assert uas["served"] == {"type": "boolean"} and uas["estimate"]["required"] == ["x_m", "y_m", "theta_rad", "v_mps"]
    matrix = props["beamforming"]["properties"]["w_re"]
    assert matrix == {"type": "array", "items": {"type": "array", "items": {"type": "number"}}}
    done = schema_of(SummaryRecord)["properties"]["done_slot"]
    assert done == {"type": "object", "additionalProperties": {"type": "integer"}}
    with pytest.raises(SchemaViolation, match=r"^\$\.done_slot\.1: expected integer, got str$"):
        check_record({**_examples()[3].to_record(), "done_slot": {"1": "588"}}, schema_of(SummaryRecord))


def test_one_name_per_quantity_across_the_decision_and_the_link_draw() -> None:
    """The GCS's prediction and the vehicle's truth of a quantity carry one name."""
    predicted = set(schema_of(UasDecisionRecord)["properties"])
    true = set(schema_of(LinkDrawRecord)["properties"])
    assert {"sinr", "eps", "harvested_power_w"} <= predicted & true
    assert not any(
        name.startswith(("predicted_", "r_req")) for name in predicted | set(schema_of(DecisionRecord)["properties"])
    )


def test_a_version_1_decision_reads_with_its_old_names() -> None:
    record = _decision()
    data = _through_json(record.to_record())
    data["r_req_bits_per_use"] = data.pop("rate_req_bits_per_use")
    for u in data["uas"]:
        u["predicted_sinr"] = u.pop("sinr")
    assert RENAMES[2]["lawn_swipt.UasDecision"] == {"predicted_sinr": "sinr"}
    assert DecisionRecord.from_record(data, version=1) == record
    with pytest.raises(KeyError):
        DecisionRecord.from_record(data)  # this version's reader does not guess
    with pytest.raises(LogError, match=f"records version {RECORDS_VERSION + 1}; this lawn-swipt reads versions 1 to"):
        DecisionRecord.from_record(data, version=RECORDS_VERSION + 1)


def test_files_name_their_records_version_and_readers_honour_it(tmp_path: Path) -> None:
    record = _decision()
    old = _through_json(record.to_record())
    old["r_req_bits_per_use"] = old.pop("rate_req_bits_per_use")
    for u in old["uas"]:
        u["predicted_sinr"] = u.pop("sinr")
    with McapLog(tmp_path / "new", "gcs") as log:
        log.write_record(record, 0)
        log.write_record(_decision(4, harvested_w=float("nan")), 100_000_000)  # NaN is written as null
    with McapLog(tmp_path / "old", "gcs", extra_metadata={"records_version": "1"}) as log:
        log.write_json("/gcs/decision", old, 0)  # a version-1 writer's record
    with McapLog(tmp_path / "future", "gcs", extra_metadata={"records_version": str(RECORDS_VERSION + 1)}) as log:
        log.write_record(record, 0)
    new = open_run(tmp_path / "new")
    assert new.file("gcs").metadata["run"]["records_version"] == str(RECORDS_VERSION)
    decisions = new.records(DecisionRecord, "gcs")
    assert decisions[0] == record and decisions[1].uas[0].harvested_power_w is None
    assert open_run(tmp_path / "old").records(DecisionRecord, "gcs") == [record]
    future = open_run(tmp_path / "future")
    assert future.records(TruthRecord, "gcs") == []  # no records: nothing to refuse
    with pytest.raises(LogError) as err:
        future.records(DecisionRecord, "gcs")
    message = str(err.value)
    assert "\n" not in message and f"records version {RECORDS_VERSION + 1}" in message and "gcs.mcap" in message


def test_a_malformed_record_is_one_log_error(tmp_path: Path) -> None:
    data = _through_json(_decision().to_record())
    del data["uas"][0]["alpha"]
    with McapLog(tmp_path, "gcs") as log:
        log.write_json("/gcs/decision", data, 0)  # the generic schema lets it through
        with pytest.raises(SchemaViolation, match=r"^\$\.uas\[0\]: missing required key 'alpha'$"):
            log.write_json("/gcs/decision", data, 0, schema_of(DecisionRecord))
    with pytest.raises(LogError, match=r"/gcs/decision record at t = 0.000 s is malformed \(KeyError: 'alpha'\)"):
        open_run(tmp_path).records(DecisionRecord, "gcs")
