"""Load, check and dump scenarios: YAML -> typed frozen dataclasses, with key paths in errors.

Every problem is reported as one :class:`~protocol.errors.ScenarioError` naming the key
path and the offending value, before anything runs: unknown or missing keys, wrong types,
NaN/inf, per-field bounds, then cross-field rules (NFZ and airspace containment, duplicate
ids, bounds ordering, weights positive semidefinite).
"""

from __future__ import annotations

import dataclasses
import math
import os
import stat
import typing
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from protocol.errors import ScenarioError
from protocol.scenario import (
    MAX_ACCEL_MPS2,
    MAX_AIRSPACE_SIDE_M,
    MAX_NFZ,
    MAX_REFERENCE_SLOTS,
    MAX_SPEED_MPS,
    MAX_UAS,
    Scenario,
)
from protocol.scenario_checks import check_geometry

__all__ = [
    "DEFAULT_SCENARIO_RESOURCE",
    "MAX_SCENARIO_BYTES",
    "MAX_YAML_DEPTH",
    "MAX_YAML_NODES",
    "default_scenario_text",
    "dump_scenario",
    "load_scenario",
    "parse_scenario",
    "parse_scenario_text",
    "read_scenario_file",
    "scenario_data_from_text",
    "scenario_to_dict",
    "with_overrides",
]

DEFAULT_SCENARIO_RESOURCE = "paper_section_vi.yaml"
#: A scenario file larger than this is refused before parsing (the default is ~7 kB; 1 MiB
#: parses in about a second, where a 50 MB list took minutes and gigabytes).
MAX_SCENARIO_BYTES = 1 << 20
#: Nesting deeper than this is refused (the schema's deepest value is a 4 x 4 weight matrix
#: inside a mapping: depth 4).
MAX_YAML_DEPTH = 32
#: At most this many YAML nodes, counted with every alias expanded, so an alias bomb
#: ("billion laughs") is refused before it is walked; the default scenario has ~300.
MAX_YAML_NODES = 100_000
#: libyaml's loader when present (fast, and its nesting limit keeps deep input off the C stack).
_BaseLoader: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def default_scenario_text() -> str:
    """The YAML text of the paper's Section VI scenario shipped with the package."""
    return resources.files("protocol").joinpath("data", DEFAULT_SCENARIO_RESOURCE).read_text("utf-8")


def read_scenario_file(path: str | Path, limit_bytes: int = MAX_SCENARIO_BYTES) -> str:
    """The UTF-8 text of a regular file of at most ``limit_bytes``, else one :class:`ScenarioError`.

    Opened non-blocking and checked with ``fstat`` before reading, so a FIFO, a device
    (``/dev/zero``) or a directory is refused at once instead of hanging or filling memory."""
    source = str(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise ScenarioError("", f"cannot read scenario {source}: {exc.strerror or exc}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            kind = "a directory" if stat.S_ISDIR(info.st_mode) else "not a regular file"
            raise ScenarioError("", f"cannot read scenario {source}: {kind}")
        if info.st_size > limit_bytes:
            raise ScenarioError(
                "", f"scenario {source} is {info.st_size} bytes: larger than the {limit_bytes}-byte limit"
            )
        chunks: list[bytes] = []
        size = 0
        while size <= limit_bytes:  # a file growing while read is still cut at the limit
            chunk = os.read(fd, limit_bytes + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise ScenarioError("", f"cannot read scenario {source}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if size > limit_bytes:
        raise ScenarioError("", f"scenario {source} is larger than the {limit_bytes}-byte limit")
    data = b"".join(chunks)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError("", f"scenario {source} is not UTF-8 text (byte {exc.start}: {exc.reason})") from None


def scenario_data_from_text(text: str, source: str = "<scenario>") -> Any:
    """Plain data from scenario YAML text: safe tags only, no duplicate keys, bounded size, depth
    and alias expansion; every problem one :class:`ScenarioError` naming the line."""
    if len(text) > MAX_SCENARIO_BYTES:
        raise ScenarioError("", f"{source} is larger than the {MAX_SCENARIO_BYTES}-byte limit")
    loader = _BaseLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_nodes(node, source)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ScenarioError("", f"{source} is not valid YAML{where}: {getattr(exc, 'problem', exc)}") from None
    except RecursionError:  # the pure-Python composer on deep nesting (libyaml stops at its own limit)
        raise ScenarioError("", f"{source}: nesting deeper than the YAML reader allows") from None
    finally:
        loader.dispose()


def _check_nodes(root: yaml.Node, source: str) -> None:
    """Walk the composed YAML (aliases expanded, iteratively): depth, node count, duplicate keys."""
    stack: list[tuple[yaml.Node, str, int]] = [(root, "", 0)]
    visited = 0
    while stack:
        node, path, depth = stack.pop()
        visited += 1
        if visited > MAX_YAML_NODES:
            raise ScenarioError(
                "", f"{source}: more than {MAX_YAML_NODES} YAML values with aliases expanded (an alias bomb?)"
            )
        if depth > MAX_YAML_DEPTH:
            line = node.start_mark.line + 1
            raise ScenarioError(path or "<root>", f"nested deeper than {MAX_YAML_DEPTH} levels (line {line})")
        if isinstance(node, yaml.MappingNode):
            first_line: dict[Any, int] = {}
            for key, value in node.value:
                name = key.value if isinstance(key, yaml.ScalarNode) else None
                line = key.start_mark.line + 1
                sub = _join(path, str(name))
                if name is not None and name != "<<":
                    if name in first_line:
                        raise ScenarioError(sub, f"duplicate key at line {line} (first at line {first_line[name]})")
                    first_line[name] = line
                stack.append((key, sub, depth + 1))
                stack.append((value, sub, depth + 1))
        elif isinstance(node, yaml.SequenceNode):
            stack.extend((item, f"{path}[{i}]", depth + 1) for i, item in enumerate(node.value))


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Load and check a scenario file; the packaged default when ``path`` is None."""
    if path is None:
        text, source = default_scenario_text(), DEFAULT_SCENARIO_RESOURCE
    else:
        text, source = read_scenario_file(path), str(path)
    return parse_scenario_text(text, source)


def parse_scenario_text(text: str, source: str = "<scenario>") -> Scenario:
    """Check scenario YAML text (as recorded in a log) and build the :class:`Scenario`."""
    return parse_scenario(scenario_data_from_text(text, source))


def parse_scenario(data: Any) -> Scenario:
    """Check a plain mapping (as from YAML) and build the :class:`Scenario`."""
    scenario = _build(Scenario, data, "")
    _check_cross_field(scenario)
    check_geometry(scenario)  # starts, destinations and zones over time: protocol.scenario_checks
    return scenario


def with_overrides(scenario: Scenario, overrides: Mapping[str, Any]) -> Scenario:
    """A copy of ``scenario`` with dotted-path values replaced (``{"control.horizon": 20}``), re-checked."""
    data = scenario_to_dict(scenario)
    for dotted, value in overrides.items():
        node = data
        keys = dotted.split(".")
        for key in keys[:-1]:
            node = node[int(key)] if isinstance(node, list) else node[key]
        last = keys[-1]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    return parse_scenario(data)


def scenario_to_dict(scenario: Any) -> Any:
    """The fully resolved scenario as plain YAML/JSON-ready data (tuples become lists)."""
    if dataclasses.is_dataclass(scenario):
        return {f.name: scenario_to_dict(getattr(scenario, f.name)) for f in dataclasses.fields(scenario)}
    if isinstance(scenario, (tuple, list)):
        return [scenario_to_dict(item) for item in scenario]
    return scenario


def dump_scenario(scenario: Scenario) -> str:
    """The fully resolved scenario as YAML text that :func:`parse_scenario` reads back."""
    return yaml.safe_dump(scenario_to_dict(scenario), sort_keys=False, default_flow_style=None)


# ---------------------------------------------------------------------------------------
# Generic typed construction


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _show(value: Any) -> str:
    text = repr(value) if isinstance(value, str) else str(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _build(cls: type, data: Any, path: str) -> Any:
    if not isinstance(data, Mapping):
        raise ScenarioError(path or "<root>", f"must be a mapping, got {_show(data)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            raise ScenarioError(_join(path, str(key)), f"unknown key (allowed: {', '.join(fields)})")
    values = {}
    for name, fld in fields.items():
        sub = _join(path, name)
        if name not in data:
            raise ScenarioError(sub, "missing required key")
        values[name] = _convert(hints[name], data[name], sub, fld.metadata)
    return cls(**values)


def _convert(tp: Any, value: Any, path: str, rules: Mapping[str, Any]) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return _build(tp, value, path)
    if "matrix" in rules:
        return _matrix(value, int(rules["matrix"]), path)
    if origin is Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ScenarioError(path, f"must be one of {', '.join(map(str, allowed))}, got {_show(value)}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(path, f"must be a list, got {_show(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            items = [_convert(args[0], item, f"{path}[{i}]", {}) for i, item in enumerate(value)]
        else:
            if len(value) != len(args):
                raise ScenarioError(path, f"must have {len(args)} elements, got {len(value)}")
            items = [_convert(a, item, f"{path}[{i}]", {}) for i, (a, item) in enumerate(zip(args, value, strict=True))]
        return tuple(items)
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(path, f"must be true or false, got {_show(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(path, f"must be an integer, got {_show(value)}")
        _check_bounds(value, path, rules)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(path, f"must be a number, got {_show(value)}")
        number = float(value)
        if not math.isfinite(number):
            raise ScenarioError(path, f"must be a finite number, got {_show(value)}")
        _check_bounds(number, path, rules, shown=value)
        return number
    if tp is str:
        if not isinstance(value, str) or not value:
            raise ScenarioError(path, f"must be a non-empty string, got {_show(value)}")
        return value
    raise TypeError(f"unsupported scenario field type {tp!r} at {path}")  # a bug, not user input


def _check_bounds(value: float, path: str, rules: Mapping[str, Any], shown: Any = None) -> None:
    """Apply the field's ``gt``/``ge``/``lt``/``le`` rules; the message shows the value as written."""
    checks = (
        ("gt", value > rules.get("gt", -math.inf), ">"),
        ("ge", value >= rules.get("ge", -math.inf), ">="),
        ("lt", value < rules.get("lt", math.inf), "<"),
        ("le", value <= rules.get("le", math.inf), "<="),
    )
    for key, ok, sym in checks:
        if key in rules and not ok:
            bound = rules[key]
            limit = f"{bound:g}" if isinstance(bound, float) else str(bound)
            why = f" ({rules['why']})" if "why" in rules else ""
            raise ScenarioError(path, f"must be {sym} {limit}{why}, got {_show(value if shown is None else shown)}")


def _matrix(value: Any, n: int, path: str) -> tuple[tuple[float, ...], ...]:
    """A weight matrix: ``n`` numbers (the diagonal) or an n x n nested list; must be symmetric PSD."""
    if not isinstance(value, (list, tuple)) or not value:
        raise ScenarioError(path, f"must be a list of {n} numbers (diagonal) or a {n}x{n} matrix, got {_show(value)}")
    if all(not isinstance(row, (list, tuple)) for row in value):
        if len(value) != n:
            raise ScenarioError(path, f"diagonal must have {n} elements, got {len(value)}")
        diag = [_convert(float, v, f"{path}[{i}]", _WEIGHT_RULES) for i, v in enumerate(value)]
        rows = [[diag[i] if i == j else 0.0 for j in range(n)] for i in range(n)]
    else:
        if len(value) != n or any(not isinstance(row, (list, tuple)) or len(row) != n for row in value):
            raise ScenarioError(path, f"must be {n}x{n}, got {_show(value)}")
        rows = [
            [_convert(float, v, f"{path}[{i}][{j}]", _WEIGHT_RULES) for j, v in enumerate(row)]
            for i, row in enumerate(value)
        ]
    mat = np.array(rows)
    if not np.allclose(mat, mat.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(mat).max())):
        raise ScenarioError(path, f"must be symmetric, got {_show(rows)}")
    low = float(np.linalg.eigvalsh(mat).min())
    if low < -1e-12 * max(1.0, np.abs(mat).max()):
        raise ScenarioError(path, f"must be positive semidefinite, smallest eigenvalue {low:.3g}")
    return tuple(tuple(row) for row in rows)


# ---------------------------------------------------------------------------------------
# Cross-field rules


#: Weight entries beyond this make the MPC's QP ill-conditioned (the default weights are 1).
_WEIGHT_RULES: Mapping[str, Any] = {"ge": -1e9, "le": 1e9}
#: |coordinate| of the BS and NFZ centres (which may lie outside the airspace) at most this.
_MAX_COORDINATE_M = 10 * MAX_AIRSPACE_SIDE_M


def _check_norm(path: str, vector: tuple[float, float], limit: float, what: str) -> None:
    norm = math.hypot(*vector)
    if not norm <= limit:
        raise ScenarioError(path, f"{what} must be <= {limit:g}, got {norm:g} ([{vector[0]:g}, {vector[1]:g}])")


def _check_semantic_bounds(s: Scenario) -> None:
    """Bounds across fields that keep an accepted scenario plannable, flyable and loggable."""
    if not -500.0 <= s.origin.alt_m <= 10_000.0:
        raise ScenarioError("origin.alt_m", f"must be in [-500, 10000], got {s.origin.alt_m:g}")
    a = s.airspace
    for key in ("x_min_m", "x_max_m", "y_min_m", "y_max_m"):
        value = getattr(a, key)
        if not abs(value) <= _MAX_COORDINATE_M:
            raise ScenarioError(f"airspace.{key}", f"|value| must be <= {_MAX_COORDINATE_M:g}, got {value:g}")
    for key, side in (("x_max_m", a.x_max_m - a.x_min_m), ("y_max_m", a.y_max_m - a.y_min_m)):
        if side > MAX_AIRSPACE_SIDE_M:
            raise ScenarioError(f"airspace.{key}", f"the side must be <= {MAX_AIRSPACE_SIDE_M:g} m, got {side:g}")
    if len(s.uas) > MAX_UAS:
        raise ScenarioError("uas", f"at most {MAX_UAS} UAS, got {len(s.uas)}")
    if len(s.nfz) > MAX_NFZ:
        raise ScenarioError("nfz", f"at most {MAX_NFZ} NFZs, got {len(s.nfz)}")
    bs = s.base_station
    _check_norm("base_station.position_m", bs.position_m, _MAX_COORDINATE_M, "the distance from the origin")
    for m, zone in enumerate(s.nfz):
        _check_norm(f"nfz[{m}].centre_m", zone.centre_m, _MAX_COORDINATE_M, "the distance from the origin")
        _check_norm(f"nfz[{m}].velocity_mps", zone.velocity_mps, MAX_SPEED_MPS, "the speed (m/s)")
    c = s.control
    for key in ("u_min_mps2", "u_max_mps2", "du_min_mps2", "du_max_mps2"):
        for axis, value in enumerate(getattr(c, key)):
            if not abs(value) <= MAX_ACCEL_MPS2:
                raise ScenarioError(f"control.{key}[{axis}]", f"|value| must be <= {MAX_ACCEL_MPS2:g}, got {value:g}")
    if not c.min_speed_mps <= s.stream.cruise_speed_mps <= c.max_speed_mps:
        raise ScenarioError(
            "stream.cruise_speed_mps",
            f"must be within control.min_speed_mps .. max_speed_mps ({c.min_speed_mps:g} .. {c.max_speed_mps:g}), "
            f"got {s.stream.cruise_speed_mps:g}",
        )
    slots = s.stream.max_duration_s / c.dt_s
    if slots > MAX_REFERENCE_SLOTS:
        raise ScenarioError(
            "stream.max_duration_s",
            f"must be <= {MAX_REFERENCE_SLOTS} slots of control.dt_s ({c.dt_s:g} s), got "
            f"{s.stream.max_duration_s:g} s ({slots:.4g} slots)",
        )
    _check_norm("wind.mean_mps", s.wind.mean_mps, MAX_SPEED_MPS, "the speed (m/s)")


def _check_cross_field(s: Scenario) -> None:
    if not -90.0 <= s.origin.lat_deg <= 90.0:
        raise ScenarioError("origin.lat_deg", f"must be in [-90, 90], got {s.origin.lat_deg:g}")
    if not -180.0 <= s.origin.lon_deg <= 180.0:
        raise ScenarioError("origin.lon_deg", f"must be in [-180, 180], got {s.origin.lon_deg:g}")
    a = s.airspace
    if a.x_max_m <= a.x_min_m:
        raise ScenarioError("airspace.x_max_m", f"must be > x_min_m ({a.x_min_m:g}), got {a.x_max_m:g}")
    if a.y_max_m <= a.y_min_m:
        raise ScenarioError("airspace.y_max_m", f"must be > y_min_m ({a.y_min_m:g}), got {a.y_max_m:g}")
    if not s.uas:
        raise ScenarioError("uas", "must list at least one UAS")
    _check_semantic_bounds(s)
    st = s.stream
    if st.theta2_rad <= st.theta1_rad:
        raise ScenarioError("stream.theta2_rad", f"must be > theta1_rad ({st.theta1_rad:g}), got {st.theta2_rad:g}")
    c = s.control
    for lo_name, hi_name in (("u_min_mps2", "u_max_mps2"), ("du_min_mps2", "du_max_mps2")):
        lo, hi = getattr(c, lo_name), getattr(c, hi_name)
        for axis in range(2):
            if lo[axis] > hi[axis]:
                raise ScenarioError(
                    f"control.{lo_name}[{axis}]",
                    f"must be <= control.{hi_name}[{axis}] ({hi[axis]:g}), got {lo[axis]:g}",
                )
    if c.max_speed_mps <= c.min_speed_mps:
        raise ScenarioError(
            "control.max_speed_mps", f"must be > min_speed_mps ({c.min_speed_mps:g}), got {c.max_speed_mps:g}"
        )
    if c.dt_s * c.horizon > st.max_duration_s:
        raise ScenarioError("control.horizon", f"horizon x dt_s exceeds stream.max_duration_s, got {c.horizon}")
    seen: dict[int, int] = {}
    for i, vehicle in enumerate(s.uas):
        if vehicle.id in seen:
            raise ScenarioError(f"uas[{i}].id", f"duplicate UAS id (also uas[{seen[vehicle.id]}]), got {vehicle.id}")
        seen[vehicle.id] = i
    names: dict[str, int] = {}
    for m, zone in enumerate(s.nfz):
        if zone.name in names:
            raise ScenarioError(
                f"nfz[{m}].name", f"duplicate NFZ name (also nfz[{names[zone.name]}]), got {zone.name!r}"
            )
        names[zone.name] = m
