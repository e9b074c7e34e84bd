"""The format version of the typed log records, and reading older versions' field names.

Every file names its records version in its ``run`` metadata (``records_version``; a file
without it is version 1). Version 2 renamed the decision's ``predicted_sinr`` to ``sinr`` and
``r_req_bits_per_use`` to ``rate_req_bits_per_use`` (:data:`RENAMES`): ``from_record`` maps
the old names of an older version, and a newer version is refused in one line.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar, Protocol

from logs.errors import LogError

__all__ = [
    "RECORDS_VERSION",
    "RECORDS_VERSION_KEY",
    "RENAMES",
    "JsonRecord",
    "check_records_version",
    "file_records_version",
    "upgrade",
]

RECORDS_VERSION = 2
RECORDS_VERSION_KEY = "records_version"
#: Field renames by the version that made them: version -> schema title -> {old name: new name}.
RENAMES: Mapping[int, Mapping[str, Mapping[str, str]]] = {
    2: {
        "lawn_swipt.GcsDecision": {"r_req_bits_per_use": "rate_req_bits_per_use"},
        "lawn_swipt.UasDecision": {"predicted_sinr": "sinr"},
    },
}


def check_records_version(version: int, where: str = "log") -> int:
    """``version`` if this release reads it, else :class:`LogError` in one line naming it."""
    if not 1 <= version <= RECORDS_VERSION:
        raise LogError(
            f"{where}: records version {version}; this lawn-swipt reads versions 1 to {RECORDS_VERSION}"
            + (" (use a newer lawn-swipt)" if version > RECORDS_VERSION else "")
        )
    return version


def file_records_version(run_metadata: Mapping[str, str], where: str = "log") -> int:
    """The records version of a file from its ``run`` metadata (1 when absent: logs before the key)."""
    text = run_metadata.get(RECORDS_VERSION_KEY, "1")
    try:
        version = int(text)
    except ValueError:
        raise LogError(f"{where}: records version {text!r} is not a number") from None
    return check_records_version(version, where)


def upgrade(record: Mapping[str, Any], title: str, version: int) -> Mapping[str, Any]:
    """``record`` of kind ``title`` written at ``version`` with this release's field names."""
    if version == RECORDS_VERSION:
        return record
    check_records_version(version, title)
    out = dict(record)
    for v in range(version + 1, RECORDS_VERSION + 1):
        for old, new in RENAMES.get(v, {}).get(title, {}).items():
            if old in out and new not in out:
                out[new] = out.pop(old)
    return out


class JsonRecord(Protocol):
    """What ``McapLog.write_record`` writes: a record kind with its topic suffix and title."""

    TOPIC: ClassVar[str]
    TITLE: ClassVar[str]

    def to_record(self) -> dict[str, Any]: ...
