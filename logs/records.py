"""The typed records of a run's JSON channels: one frozen dataclass per record kind.

Each kind writes itself with ``to_record()`` (plain JSON data, the channel's message) and reads
itself back with ``from_record(data, version)``; its JSON schema is derived from the dataclass
(:func:`logs.schemas.schema_of`), and ``McapLog.write_record`` writes it to
``/<process>/<TOPIC>``. Readers take records through :meth:`logs.reader.RunLog.records`.
The GCS's kinds live in :mod:`logs.records_gcs`, the vehicle's in :mod:`logs.records_uas`,
the format version in :mod:`logs.record_version`; this module gathers them.

One name per quantity: the GCS's decision and the vehicle's link draw carry the same names
(``sinr``, ``eps``, ``harvested_power_w``) for the GCS's prediction (at its estimate) and the
truth (at the true position). ``eps`` is the block error probability of the command frame
(coding rate frame bits / blocklength) at that SINR.
"""

from __future__ import annotations

from collections.abc import Mapping

from logs.record_version import (
    RECORDS_VERSION,
    RECORDS_VERSION_KEY,
    RENAMES,
    JsonRecord,
    check_records_version,
    file_records_version,
    upgrade,
)
from logs.records_gcs import (
    BeamformingRecord,
    CertificateRecord,
    DecisionRecord,
    EstimateRecord,
    ReferenceRecord,
    ResumeRecord,
    SummaryRecord,
    TimingRecord,
    UasDecisionRecord,
)
from logs.records_solver import SolverFailureRecord
from logs.records_uas import (
    CountersRecord,
    FailsafeRecord,
    FenceRecord,
    LandedRecord,
    LinkDrawRecord,
    TruthRecord,
    parser_dropped,
)

__all__ = [
    "RECORDS_VERSION",
    "RECORDS_VERSION_KEY",
    "RECORD_KINDS",
    "RENAMES",
    "BeamformingRecord",
    "CertificateRecord",
    "CountersRecord",
    "DecisionRecord",
    "EstimateRecord",
    "FailsafeRecord",
    "FenceRecord",
    "JsonRecord",
    "LandedRecord",
    "LinkDrawRecord",
    "ReferenceRecord",
    "ResumeRecord",
    "SolverFailureRecord",
    "SummaryRecord",
    "TimingRecord",
    "TruthRecord",
    "UasDecisionRecord",
    "check_records_version",
    "file_records_version",
    "parser_dropped",
    "upgrade",
]

#: Every record kind, by schema title.
RECORD_KINDS: Mapping[str, type] = {
    k.TITLE: k
    for k in (
        DecisionRecord,
        TimingRecord,
        ReferenceRecord,
        SummaryRecord,
        ResumeRecord,
        SolverFailureRecord,
        TruthRecord,
        LinkDrawRecord,
        CountersRecord,
        FailsafeRecord,
        FenceRecord,
        LandedRecord,
    )
}
