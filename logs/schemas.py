"""JSON Schemas of the JSON channels of a run: derived from the record dataclasses, and the one checker.

:func:`schema_of` derives a record kind's schema (draft 2020-12) from its dataclass
(:mod:`logs.records`): one property per field, ``required`` the fields without a default, the
type from the field's annotation. Extra keys are allowed so later issues can add fields
without a schema break. The checker (:class:`RecordChecker`, :func:`check_record`) implements
the subset the schemas use (``type``, ``properties``, ``required``, ``additionalProperties``,
``items``, ``enum``, ``minItems``, ``maxItems``) so records are checked at write time without a
jsonschema dependency: each schema is compiled once into a function that returns ``None`` for
a good record and the key path and reason for a bad one.

Content rule: records carry simulation time and simulated values only, never wall-clock
readings, so a lockstep run with the same seed writes identical decision, truth and link
records. Solver wall-clock timings go to their own ``timing`` channel for that reason.
"""

from __future__ import annotations

import dataclasses
import inspect
import types
import typing
from collections.abc import Callable, Mapping
from itertools import repeat
from typing import Any

from logs.errors import LogError
from logs.records import RECORD_KINDS

__all__ = [
    "GENERIC_SCHEMA",
    "SCHEMA_DIALECT",
    "RecordChecker",
    "SchemaViolation",
    "check_record",
    "record_schemas",
    "schema_of",
]

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
GENERIC_SCHEMA: Mapping[str, Any] = {"$schema": SCHEMA_DIALECT, "title": "lawn_swipt.Generic", "type": "object"}


class SchemaViolation(LogError):
    """A record does not match its channel's schema."""


# ---------------------------------------------------------------------------------- derivation
_SCALARS: dict[Any, str] = {bool: "boolean", int: "integer", float: "number", str: "string"}


def _type_schema(hint: Any) -> dict[str, Any]:
    """The JSON schema of one field annotation (scalars, ``X | None``, tuples, ``dict[str|int, X]``,
    ``Literal`` strings and nested record dataclasses)."""
    if hint in _SCALARS:
        return {"type": _SCALARS[hint]}
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        return _object_schema(hint)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        return {"type": "string", "enum": list(args)}
    if origin in (types.UnionType, typing.Union):
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1 and len(args) == 2:
            inner = _type_schema(rest[0])
            return {**inner, "type": [inner["type"], "null"]}
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": _type_schema(args[0])}
        if args and all(a == args[0] for a in args):
            return {"type": "array", "items": _type_schema(args[0]), "minItems": len(args), "maxItems": len(args)}
    if origin is dict and args and args[0] in (str, int):
        return {"type": "object", "additionalProperties": _type_schema(args[1])}
    raise TypeError(f"no JSON schema for annotation {hint!r}")


def _object_schema(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    fields = dataclasses.fields(cls)
    doc = inspect.getdoc(cls) or ""
    return {
        "title": str(getattr(cls, "TITLE", cls.__name__)),
        "description": doc.split("\n\n", 1)[0].replace("\n", " "),
        "type": "object",
        "properties": {f.name: _type_schema(hints[f.name]) for f in fields},
        "required": [
            f.name for f in fields if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        ],
    }


def schema_of(cls: type) -> dict[str, Any]:
    """The JSON schema of record kind ``cls`` (a dataclass of :mod:`logs.records`), derived from its fields."""
    if not (dataclasses.is_dataclass(cls) and isinstance(cls, type)):
        raise TypeError(f"{cls!r} is not a record dataclass")
    return {"$schema": SCHEMA_DIALECT, **_object_schema(cls)}


def record_schemas() -> dict[str, dict[str, Any]]:
    """Schema title -> schema of every record kind (as registered in MCAP files), plus the generic one."""
    out = {title: schema_of(kind) for title, kind in RECORD_KINDS.items()}
    out[str(GENERIC_SCHEMA["title"])] = dict(GENERIC_SCHEMA)
    return out


# ---------------------------------------------------------------------------------- checking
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
#: A compiled check: None when the value matches, else ``"<key path suffix>: <reason>"``.
_Check = Callable[[Any], "str | None"]


def _kinds(spec: Any) -> list[str]:
    return [spec] if isinstance(spec, str) else list(spec)


def _type_only(schema: Mapping[str, Any]) -> bool:
    """Whether ``schema`` only names types (its check is a type lookup)."""
    return "type" in schema and set(schema) <= {"type", "title", "description"}


def _types(spec: Any) -> frozenset[type]:
    return frozenset(t for k in _kinds(spec) for t in _EXACT[k])


def _compile(schema: Mapping[str, Any]) -> _Check:
    """``schema`` compiled once into a check of decoded-JSON values (exact types only).

    The properties that only name types are checked in one pass of C-level ``map`` calls
    (type of each value, or of the missing marker, in that key's allowed set); the key path
    and reason are looked up only when that pass fails."""
    kinds = schema.get("type")
    names = None if kinds is None else _kinds(kinds)
    allowed = None if kinds is None else _types(kinds)
    enum = schema.get("enum")
    required = tuple(schema.get("required", ()))
    properties = schema.get("properties", {})
    simple = tuple(
        (key, _types(sub["type"]), _kinds(sub["type"])) for key, sub in properties.items() if _type_only(sub)
    )
    simple_keys = tuple(key for key, _, _ in simple)
    # a missing key passes its set unless required (the marker's type is ``object``)
    simple_sets = tuple(key_types | ({object} if key not in required else set()) for key, key_types, _ in simple)
    props = tuple((key, _compile(sub)) for key, sub in properties.items() if not _type_only(sub))
    required_rest = tuple(key for key in required if key not in simple_keys)
    known = frozenset(properties)
    extra_schema = schema.get("additionalProperties")
    extra = _compile(extra_schema) if isinstance(extra_schema, Mapping) else None
    lo, hi = schema.get("minItems"), schema.get("maxItems")
    items = schema.get("items")
    leaf = None  # an items schema that only names types: checked on the set of element types
    if items is not None and _type_only(items):
        leaf_kinds = _kinds(items["type"])
        leaf = _types(items["type"])
    item_check = _compile(items) if items is not None and leaf is None else None

    def simple_error(value: dict[str, Any]) -> str:
        for key in required:
            if key not in value:
                return f": missing required key {key!r}"
        for key, key_types, kinds_ in simple:
            if key in value and type(value[key]) not in key_types:
                return f".{key}: expected {' or '.join(kinds_)}, got {type(value[key]).__name__}"
        raise AssertionError("unreachable: the fast pass failed on no key")

    def check(value: Any) -> str | None:
        t = type(value)
        if allowed is not None and t not in allowed:
            return f": expected {' or '.join(names or ())}, got {t.__name__}"
        if enum is not None and value not in enum:
            return f": {value!r} not one of {list(enum)}"
        if t is dict:
            if simple and not all(
                map(frozenset.__contains__, simple_sets, map(type, map(value.get, simple_keys, repeat(_MISSING))))
            ):
                return simple_error(value)
            for key in required_rest:
                if key not in value:
                    return f": missing required key {key!r}"
            for key, sub in props:
                item = value.get(key, _MISSING)
                if item is not _MISSING:
                    bad = sub(item)
                    if bad is not None:
                        return f".{key}{bad}"
            if extra is not None:
                for key, item in value.items():
                    if key not in known:
                        bad = extra(item)
                        if bad is not None:
                            return f".{key}{bad}"
        elif t is list:
            if lo is not None and len(value) < lo:
                return f": at least {lo} items, got {len(value)}"
            if hi is not None and len(value) > hi:
                return f": at most {hi} items, got {len(value)}"
            if leaf is not None:
                if set(map(type, value)) <= leaf:
                    return None
                i = next(i for i, v in enumerate(value) if type(v) not in leaf)
                return f"[{i}]: expected {' or '.join(leaf_kinds)}, got {type(value[i]).__name__}"
            if item_check is not None:
                for i, item in enumerate(value):
                    bad = item_check(item)
                    if bad is not None:
                        return f"[{i}]{bad}"
        return None

    return check


class RecordChecker:
    """The schema check of many records: each schema is compiled once (by identity).

    It accepts exact decoded-JSON types only (``dict``/``list``/``int``/``float``/``str``/
    ``bool``/``None``): a tuple or numpy value fails it, so the recorder converts such a
    record (:func:`logs.recorder.to_jsonable`) and checks again."""

    def __init__(self) -> None:
        self._compiled: dict[int, tuple[Mapping[str, Any], _Check]] = {}

    def _get(self, schema: Mapping[str, Any]) -> _Check:
        entry = self._compiled.get(id(schema))
        if entry is None or entry[0] is not schema:
            entry = self._compiled[id(schema)] = (schema, _compile(schema))
        return entry[1]

    def matches(self, record: Any, schema: Mapping[str, Any]) -> bool:
        """Whether ``record`` (plain decoded-JSON types only) satisfies ``schema``."""
        return self._get(schema)(record) is None

    def __call__(self, record: Any, schema: Mapping[str, Any]) -> None:
        """Raise :class:`SchemaViolation` naming the key path where ``record`` breaks ``schema``."""
        bad = self._get(schema)(record)
        if bad is not None:
            raise SchemaViolation(f"${bad}")


def check_record(record: Any, schema: Mapping[str, Any]) -> None:
    """Raise :class:`SchemaViolation` naming the first key path where ``record`` breaks ``schema``."""
    RecordChecker()(record, schema)
