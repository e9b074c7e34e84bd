"""MCAP recording, reading, replay and export of lawn-swipt runs.

:class:`~logs.recorder.McapLog` writes one process's file of a run (raw MAVLink datagrams,
typed JSON records (:mod:`logs.records`) with the JSON Schemas derived from them, the scenario as metadata; crash-safe), and
:func:`~logs.reader.open_run` reads a run directory back, merged in time order.
Imports only ``protocol``.
"""

from logs.errors import LogError, LogUserError
from logs.reader import FileSummary, LogRecord, RunLog, open_run, read_mcap_file
from logs.recorder import MAVLINK_ENCODING, McapLog, create_run_dir, sim_time_ns, to_jsonable
from logs.schemas import SchemaViolation, check_record, record_schemas, schema_of

__all__ = [
    "MAVLINK_ENCODING",
    "FileSummary",
    "LogError",
    "LogRecord",
    "LogUserError",
    "McapLog",
    "RunLog",
    "SchemaViolation",
    "check_record",
    "create_run_dir",
    "open_run",
    "read_mcap_file",
    "record_schemas",
    "schema_of",
    "sim_time_ns",
    "to_jsonable",
]
