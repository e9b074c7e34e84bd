"""JSON Schemas of the JSON channels of a run, and the small checker the recorder applies.

The schemas (draft 2020-12) list the keys every record must have; extra keys are allowed so
later issues can add fields without a schema break. The checker implements the subset the
schemas use (``type``, ``properties``, ``required``, ``items``, ``enum``, ``minItems``,
``maxItems``) so records are checked at write time without a jsonschema dependency.

Content rule: records carry simulation time and simulated values only, never wall-clock
readings, so a lockstep run with the same seed writes identical decision, truth and link
records. Solver wall-clock timings go to their own ``timing`` channel for that reason.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from logs.errors import LogError

__all__ = [
    "DECISION_SCHEMA",
    "GENERIC_SCHEMA",
    "LINK_DRAW_SCHEMA",
    "SCHEMAS",
    "SCHEMA_DIALECT",
    "TIMING_SCHEMA",
    "TRUTH_SCHEMA",
    "RecordChecker",
    "SchemaViolation",
    "check_record",
]

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}
_INT = {"type": "integer"}
_VEC2 = {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2}
_MATRIX = {"type": "array", "items": {"type": "array", "items": _NUM}}


def _obj(title: str, props: Mapping[str, Any], required: list[str], description: str) -> dict[str, Any]:
    return {
        "$schema": SCHEMA_DIALECT,
        "title": title,
        "description": description,
        "type": "object",
        "properties": dict(props),
        "required": required,
    }


_ESTIMATE = _obj(
    "StateEstimate",
    {"x_m": _NUM, "y_m": _NUM, "theta_rad": _NUM, "v_mps": _NUM},
    ["x_m", "y_m", "theta_rad", "v_mps"],
    "The BS's estimate of a UAS state (paper plane, theta from x counter-clockwise).",
)
_UAS_DECISION = _obj(
    "UasDecision",
    {
        "id": _INT,
        "estimate": _ESTIMATE,
        "u_mps2": _VEC2,
        "alpha": _NUM,
        "predicted_sinr": _NUM_OR_NULL,
        "rate_bits_per_use": _NUM,
        "eps": _NUM_OR_NULL,
        "harvested_power_w": _NUM_OR_NULL,
        "mpc_status": {"type": "string"},
    },
    ["id", "estimate", "u_mps2", "alpha", "predicted_sinr", "rate_bits_per_use", "eps", "harvested_power_w"],
    "The decision for one UAS in one slot.",
)
_BEAMFORMING = _obj(
    "Beamforming",
    {
        "status": {"type": "string"},
        "objective": _NUM_OR_NULL,
        "total_power_w": _NUM,
        "w_re": _MATRIX,
        "w_im": _MATRIX,
        "v_re": _MATRIX,
        "v_im": _MATRIX,
    },
    ["status", "objective", "total_power_w", "w_re", "w_im", "v_re", "v_im"],
    "Beams w_k (rows, K x Nt) and energy covariance V (Nt x Nt), real and imaginary parts.",
)

DECISION_SCHEMA = _obj(
    "lawn_swipt.GcsDecision",
    {
        "slot": _INT,
        "t_s": _NUM,
        "fbl_formula": {"type": "string", "enum": ["correct", "paper"]},
        "r_req_bits_per_use": _NUM,
        "g_min": _NUM_OR_NULL,
        "uas": {"type": "array", "items": _UAS_DECISION},
        "beamforming": _BEAMFORMING,
        "objective": _NUM_OR_NULL,
        "status": {"type": "string"},
    },
    ["slot", "t_s", "fbl_formula", "uas", "beamforming", "objective", "status"],
    "The GCS's per-slot decision: estimates, MPC inputs, PS ratios, beams and predictions.",
)

TIMING_SCHEMA = _obj(
    "lawn_swipt.GcsTiming",
    {"slot": _INT, "t_s": _NUM, "mpc_s": _NUM, "beamforming_s": _NUM, "total_s": _NUM},
    ["slot", "t_s", "total_s"],
    "Wall-clock solver timings of one slot (kept apart so decisions stay deterministic).",
)

TRUTH_SCHEMA = _obj(
    "lawn_swipt.UasTruth",
    {
        "slot": _INT,
        "t_s": _NUM,
        "uas_id": _INT,
        "x_m": _NUM,
        "y_m": _NUM,
        "theta_rad": _NUM,
        "v_mps": _NUM,
        "u_applied_mps2": _VEC2,
        "wind_mps": _VEC2,
        "battery_energy_j": _NUM,
        "battery_soc": _NUM,
        "harvested_energy_j": _NUM,
    },
    ["slot", "t_s", "uas_id", "x_m", "y_m", "theta_rad", "v_mps", "u_applied_mps2"],
    "A vehicle's true state at the end of a slot (paper plane).",
)

LINK_DRAW_SCHEMA = _obj(
    "lawn_swipt.LinkDraw",
    {
        "slot": _INT,
        "t_s": _NUM,
        "uas_id": _INT,
        "decoded": {"type": "boolean"},
        "sinr": _NUM,
        "eps": _NUM,
        "uniform": _NUM,
        "rate_bits_per_use": _NUM,
        "blocklength": _INT,
        "signal_power_w": _NUM,
        "interference_power_w": _NUM,
        "harvested_power_w": _NUM,
    },
    ["slot", "t_s", "uas_id", "decoded", "sinr", "eps"],
    "A vehicle's link draw for one slot: true SINR, eps at it, the uniform drawn, the outcome.",
)

GENERIC_SCHEMA = {"$schema": SCHEMA_DIALECT, "title": "lawn_swipt.Generic", "type": "object"}

#: Schema name -> schema, as registered in MCAP files.
SCHEMAS: dict[str, dict[str, Any]] = {
    s["title"]: s for s in (DECISION_SCHEMA, TIMING_SCHEMA, TRUTH_SCHEMA, LINK_DRAW_SCHEMA, GENERIC_SCHEMA)
}


class SchemaViolation(LogError):
    """A record does not match its channel's schema."""


_TYPES: dict[str, tuple[type, ...]] = {
    "object": (dict,),
    "array": (list,),
    "string": (str,),
    "boolean": (bool,),
    "integer": (int,),
    "number": (int, float),
    "null": (type(None),),
}


def _type_ok(value: Any, kind: str) -> bool:
    if kind in ("integer", "number") and isinstance(value, bool):
        return False
    return isinstance(value, _TYPES[kind])


def check_record(record: Any, schema: Mapping[str, Any], path: str = "$") -> None:
    """Raise :class:`SchemaViolation` naming the first key path where ``record`` breaks ``schema``."""
    kinds = schema.get("type")
    if kinds is not None:
        kinds = [kinds] if isinstance(kinds, str) else list(kinds)
        if not any(_type_ok(record, k) for k in kinds):
            raise SchemaViolation(f"{path}: expected {' or '.join(kinds)}, got {type(record).__name__}")
    if "enum" in schema and record not in schema["enum"]:
        raise SchemaViolation(f"{path}: {record!r} not one of {schema['enum']}")
    if isinstance(record, dict):
        for key in schema.get("required", ()):
            if key not in record:
                raise SchemaViolation(f"{path}: missing required key {key!r}")
        for key, sub in schema.get("properties", {}).items():
            if key in record:
                check_record(record[key], sub, f"{path}.{key}")
    elif isinstance(record, list):
        if "minItems" in schema and len(record) < schema["minItems"]:
            raise SchemaViolation(f"{path}: at least {schema['minItems']} items, got {len(record)}")
        if "maxItems" in schema and len(record) > schema["maxItems"]:
            raise SchemaViolation(f"{path}: at most {schema['maxItems']} items, got {len(record)}")
        items = schema.get("items")
        if items is not None and items.keys() == {"type"} and items["type"] in ("number", "integer"):
            # Fast path for the long numeric arrays of decisions and references (hot in the GCS loop).
            kind = items["type"]
            for i, item in enumerate(record):
                if not _type_ok(item, kind):
                    raise SchemaViolation(f"{path}[{i}]: expected {kind}, got {type(item).__name__}")
        elif items is not None:
            for i, item in enumerate(record):
                check_record(item, items, f"{path}[{i}]")


#: Exact Python types of decoded JSON per schema type (``bool`` is not a number here).
_EXACT: dict[str, tuple[type, ...]] = {
    "object": (dict,),
    "array": (list,),
    "string": (str,),
    "boolean": (bool,),
    "integer": (int,),
    "number": (int, float),
    "null": (type(None),),
}
_MISSING = object()


def _compile(schema: Mapping[str, Any]) -> Callable[[Any], bool]:
    """A predicate equivalent to :func:`check_record` passing, specialised to ``schema`` once."""
    kinds = schema.get("type")
    allowed = (
        None
        if kinds is None
        else frozenset(t for k in ([kinds] if isinstance(kinds, str) else kinds) for t in _EXACT[k])
    )
    enum = schema.get("enum")
    required = tuple(schema.get("required", ()))
    props = tuple((key, _compile(sub)) for key, sub in schema.get("properties", {}).items())
    lo, hi = schema.get("minItems"), schema.get("maxItems")
    items = schema.get("items")
    leaf = None  # an items schema that only names types: checked on the set of element types
    if items is not None and set(items) <= {"type", "title", "description"} and "type" in items:
        leaf = frozenset(
            t for k in ([items["type"]] if isinstance(items["type"], str) else items["type"]) for t in _EXACT[k]
        )
    item_check = _compile(items) if items is not None and leaf is None else None

    def check(value: Any) -> bool:
        t = type(value)
        if allowed is not None and t not in allowed:
            return False
        if enum is not None and value not in enum:
            return False
        if t is dict:
            for key in required:
                if key not in value:
                    return False
            for key, sub in props:
                item = value.get(key, _MISSING)
                if item is not _MISSING and not sub(item):
                    return False
        elif t is list:
            if (lo is not None and len(value) < lo) or (hi is not None and len(value) > hi):
                return False
            if leaf is not None:
                return set(map(type, value)) <= leaf
            if item_check is not None:
                return all(map(item_check, value))
        return True

    return check


class RecordChecker:
    """:func:`check_record` for many records: each schema is compiled once into a predicate and
    the descriptive walk runs only on a failing record, to name its key path.

    The predicate accepts exact decoded-JSON types only (``dict``/``list``/``int``/``float``/
    ``str``/``bool``/``None``): a tuple or numpy value fails it, so the recorder converts
    such a record (:func:`logs.recorder.to_jsonable`) and checks again."""

    def __init__(self) -> None:
        self._compiled: dict[int, tuple[Mapping[str, Any], Callable[[Any], bool]]] = {}

    def matches(self, record: Any, schema: Mapping[str, Any]) -> bool:
        """Whether ``record`` (plain decoded-JSON types only) satisfies ``schema``."""
        entry = self._compiled.get(id(schema))
        if entry is None or entry[0] is not schema:
            entry = self._compiled[id(schema)] = (schema, _compile(schema))
        return entry[1](record)

    def __call__(self, record: Any, schema: Mapping[str, Any]) -> None:
        """Raise :class:`SchemaViolation` naming the key path where ``record`` breaks ``schema``."""
        if not self.matches(record, schema):
            check_record(record, schema)  # raises with the key path
            raise SchemaViolation("$: does not match its schema")  # the two checkers disagree: a bug
