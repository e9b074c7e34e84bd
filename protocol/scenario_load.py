"""Load, check and dump scenarios: YAML -> typed frozen dataclasses, with key paths in errors.

Every problem is reported as one :class:`~protocol.errors.ScenarioError` naming the key
path and the offending value, before anything runs: unknown or missing keys, wrong types,
NaN/inf, per-field bounds, then cross-field rules (NFZ and airspace containment, duplicate
ids, bounds ordering, weights positive semidefinite).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from protocol.errors import ScenarioError
from protocol.scenario import Scenario
from protocol.scenario_checks import check_geometry

__all__ = [
    "DEFAULT_SCENARIO_RESOURCE",
    "default_scenario_text",
    "dump_scenario",
    "load_scenario",
    "parse_scenario",
    "scenario_to_dict",
    "with_overrides",
]

DEFAULT_SCENARIO_RESOURCE = "paper_section_vi.yaml"


def default_scenario_text() -> str:
    """The YAML text of the paper's Section VI scenario shipped with the package."""
    return resources.files("protocol").joinpath("data", DEFAULT_SCENARIO_RESOURCE).read_text("utf-8")


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Load and check a scenario file; the packaged default when ``path`` is None."""
    if path is None:
        text, source = default_scenario_text(), DEFAULT_SCENARIO_RESOURCE
    else:
        source = str(path)
        try:
            text = Path(path).read_text("utf-8")
        except OSError as exc:
            raise ScenarioError("", f"cannot read scenario {source}: {exc.strerror or exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ScenarioError("", f"{source} is not valid YAML{where}: {getattr(exc, 'problem', exc)}") from None
    return parse_scenario(data)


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
    if dataclasses.is_dataclass(tp):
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
            items = [_convert(a, item, f"{path}[{i}]", {}) for i, (a, item) in enumerate(zip(args, value))]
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
            raise ScenarioError(path, f"must be {sym} {limit}, got {_show(value if shown is None else shown)}")


def _matrix(value: Any, n: int, path: str) -> tuple[tuple[float, ...], ...]:
    """A weight matrix: ``n`` numbers (the diagonal) or an n x n nested list; must be symmetric PSD."""
    if not isinstance(value, (list, tuple)) or not value:
        raise ScenarioError(path, f"must be a list of {n} numbers (diagonal) or a {n}x{n} matrix, got {_show(value)}")
    if all(not isinstance(row, (list, tuple)) for row in value):
        if len(value) != n:
            raise ScenarioError(path, f"diagonal must have {n} elements, got {len(value)}")
        diag = [_convert(float, v, f"{path}[{i}]", {}) for i, v in enumerate(value)]
        rows = [[diag[i] if i == j else 0.0 for j in range(n)] for i in range(n)]
    else:
        if len(value) != n or any(not isinstance(row, (list, tuple)) or len(row) != n for row in value):
            raise ScenarioError(path, f"must be {n}x{n}, got {_show(value)}")
        rows = [[_convert(float, v, f"{path}[{i}][{j}]", {}) for j, v in enumerate(row)] for i, row in enumerate(value)]
    mat = np.array(rows)
    if not np.allclose(mat, mat.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(mat).max())):
        raise ScenarioError(path, f"must be symmetric, got {_show(rows)}")
    low = float(np.linalg.eigvalsh(mat).min())
    if low < -1e-12 * max(1.0, np.abs(mat).max()):
        raise ScenarioError(path, f"must be positive semidefinite, smallest eigenvalue {low:.3g}")
    return tuple(tuple(row) for row in rows)


# ---------------------------------------------------------------------------------------
# Cross-field rules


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
