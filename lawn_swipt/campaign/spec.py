"""The campaign spec: what to run, read from YAML and checked before any job starts.

A spec (``lawn-swipt campaign run SPEC.yaml``) is a mapping::

    kind: track                 # track | slot-sweep | sitl | stress | noop
    scenarios: [default]        # "default", a scenario file (relative to the spec),
                                # or {random: {seeds: [0, 1]}} / {random: {seeds: {start: 0, count: 10}}}
    seeds: {start: 0, count: 4} # or a list of ints (default [0])
    schemes: [exact, mrt]       # slot-sweep and sitl only (default [exact])
    controllers: [mpc-N10, pid] # track, sitl and stress only (default [mpc])
    grid:                       # any scenario key path -> the values it takes
      base_station.pmax_dbm: [25, 30, 35]
    options: {stride: 20}       # the kind's settings (see KIND_OPTIONS)

One job per point of scenarios x seeds x schemes x controllers x grid (the product, in
that order). What a seed means: ``track`` and ``slot-sweep``: the Monte Carlo run index of
:func:`lawn_swipt.loop.plan_for_seed` (0 flies the scenario's own starts, n >= 1 random boundary
entries and run n's wind); ``sitl``: the run's seed (``run --seed``); ``stress``: the flight seed
(wind and decode draws); ``noop``: nothing (a job that does no work: the bench's overhead).

Every problem is one :class:`CampaignSpecError` naming the spec file and the key path
(``spec.yaml: grid.base_station.pmax_dbm[2]: must be <= 60, got 99``): unknown keys, an axis
naming no scenario key, an empty list or grid axis, a value outside the key's bounds (each value
is applied to every file scenario, or to the default for random ones, with the scenario loader's
own checks). A combination of values that only fails together fails as its job (status failed).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

from lawn_swipt.errors import UsageError

__all__ = [
    "CONTROLLER_KINDS",
    "KINDS",
    "KIND_OPTIONS",
    "CampaignSpec",
    "CampaignSpecError",
    "ScenarioRef",
    "load_spec",
    "parse_controller",
    "parse_spec",
    "spec_digest",
]

KINDS: tuple[str, ...] = ("track", "slot-sweep", "sitl", "stress", "noop")
#: Controller labels (as ``lawn_swipt.loop.ControllerSpec.label``): mpc, mpc-N<h>, ...-nokeepout, lqr, pid.
CONTROLLER_KINDS: tuple[str, ...] = ("mpc", "lqr", "pid")
#: Each kind's options and their defaults (None: unset).
KIND_OPTIONS: Mapping[str, Mapping[str, Any]] = {
    "track": {},
    # stride: every N-th slot of the flight; stride_by_scheme: a scheme's own stride (paper is slow);
    # max_slots: at most this many (subsampled) slots a job; warm_start: each slot from the previous one
    "slot-sweep": {"stride": 20, "stride_by_scheme": {}, "max_slots": None, "warm_start": True},
    "sitl": {"duration_s": None},
    "stress": {"links": ["lossless", "lossy"], "loss": None},
    "noop": {"sleep_s": 0.0},
}
_AXES_USED = {
    "track": ("controllers",),
    "slot-sweep": ("schemes",),
    "sitl": ("schemes", "controllers"),
    "stress": ("controllers",),
    "noop": (),
}
_TOP_KEYS = ("kind", "scenarios", "seeds", "schemes", "controllers", "grid", "options")
_MAX_JOBS = 1_000_000
#: stands for a spec without ``grid`` (an explicit empty grid is refused)
_NO_GRID: Mapping[str, Any] = {}


class CampaignSpecError(UsageError):
    """A campaign spec is invalid: one line naming the spec file and the key path (exit 2)."""


@dataclass(frozen=True)
class ScenarioRef:
    """One scenario of a campaign: its label (a table column), and what a worker needs to build it.

    ``source`` is ``default``, ``file`` (``text`` holds the file's YAML, so a worker on another
    host needs no shared disk) or ``random`` (``seed``: :mod:`protocol.scenario_random`'s seed)."""

    label: str
    source: str
    text: str = ""
    seed: int = 0


@dataclass(frozen=True)
class CampaignSpec:
    """A checked spec: the axes' values (grid in the spec's order) and the kind's options."""

    kind: str
    scenarios: tuple[ScenarioRef, ...]
    seeds: tuple[int, ...]
    schemes: tuple[str | None, ...]
    controllers: tuple[str | None, ...]
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    options: tuple[tuple[str, Any], ...]
    #: the spec as read (plain data), recorded with the results
    data: Mapping[str, Any]

    @property
    def grid_keys(self) -> tuple[str, ...]:
        """The grid's scenario key paths: one table column each."""
        return tuple(k for k, _ in self.grid)

    @property
    def n_jobs(self) -> int:
        n = len(self.scenarios) * len(self.seeds) * len(self.schemes) * len(self.controllers)
        for _, values in self.grid:
            n *= len(values)
        return n


def spec_digest(data: Any) -> str:
    """A stable hash of plain data: sha256 of its canonical JSON (sorted keys), 16 hex digits."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=True, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and check a spec file (scenario files relative to its folder)."""
    from protocol.errors import ScenarioError
    from protocol.scenario_load import read_scenario_file, scenario_data_from_text

    source = str(path)
    try:
        data = scenario_data_from_text(read_scenario_file(path), source)
    except ScenarioError as exc:
        raise CampaignSpecError(str(exc).replace("scenario", "spec", 1)) from None
    return parse_spec(data, source, Path(path).parent)


def parse_spec(data: Any, source: str = "<spec>", base_dir: Path | None = None) -> CampaignSpec:
    """Check plain spec data (as from YAML); every problem one :class:`CampaignSpecError`."""
    if not isinstance(data, Mapping):
        raise CampaignSpecError(f"{source}: must be a mapping with kind, scenarios, ...")
    for key in data:
        if key not in _TOP_KEYS:
            _fail(source, str(key), f"unknown key (allowed: {', '.join(_TOP_KEYS)})")
    kind = data.get("kind")
    if kind not in KINDS:
        _fail(source, "kind", f"must be one of {', '.join(KINDS)}, got {kind!r}")
    for axis in ("schemes", "controllers"):
        if axis in data and axis not in _AXES_USED[kind]:
            _fail(source, axis, f"not used by kind {kind}")
    scenarios = _scenarios(data.get("scenarios", ["default"]), source, base_dir or Path("."))
    seeds = _int_list(data.get("seeds", [0]), "seeds", source)
    schemes: tuple[str | None, ...] = (None,)
    if "schemes" in _AXES_USED[kind]:
        schemes = tuple(_schemes(data.get("schemes", ["exact"]), source))
    controllers: tuple[str | None, ...] = (None,)
    if "controllers" in _AXES_USED[kind]:
        controllers = tuple(_controllers(data.get("controllers", ["mpc"]), source, kind))
    grid = _grid(data.get("grid", _NO_GRID), source, scenarios)
    options = _options(data.get("options", {}), source, kind)
    spec = CampaignSpec(kind, scenarios, seeds, schemes, controllers, grid, options, dict(data))
    if spec.n_jobs > _MAX_JOBS:
        raise CampaignSpecError(f"{source}: {spec.n_jobs} jobs: more than the {_MAX_JOBS} a campaign may hold")
    return spec


def parse_controller(label: str) -> tuple[str, int | None, bool | None]:
    """``mpc-N20-nokeepout`` -> (kind, horizon, keep_out); ValueError if it is not a controller label."""
    parts = label.split("-")
    kind, rest = parts[0], parts[1:]
    if kind not in CONTROLLER_KINDS:
        raise ValueError(label)
    horizon: int | None = None
    keep_out: bool | None = None
    if rest and kind == "mpc" and rest[0].startswith("N") and rest[0][1:].isdigit() and int(rest[0][1:]) >= 1:
        horizon = int(rest.pop(0)[1:])
    if rest == ["nokeepout"] and kind == "mpc":
        keep_out, rest = False, []
    if rest:
        raise ValueError(label)
    return kind, horizon, keep_out


def _fail(source: str, path: str, problem: str) -> NoReturn:
    raise CampaignSpecError(f"{source}: {path}: {problem}")


def _non_empty_list(value: Any, path: str, source: str) -> list[Any]:
    if not isinstance(value, list):
        _fail(source, path, f"must be a list, got {value!r}")
    if not value:
        _fail(source, path, "must not be empty")
    return value


def _int_list(value: Any, path: str, source: str) -> tuple[int, ...]:
    """A list of non-negative ints, or ``{start: S, count: N}`` (S, S + 1, ..., S + N - 1)."""
    if isinstance(value, Mapping):
        for key in value:
            if key not in ("start", "count"):
                _fail(source, f"{path}.{key}", "unknown key (allowed: start, count)")
        start, count = value.get("start", 0), value.get("count")
        for name, v, low in (("start", start, 0), ("count", count, 1)):
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                _fail(source, f"{path}.{name}", f"must be an integer >= {low}, got {v!r}")
        return tuple(range(start, start + count))
    items = _non_empty_list(value, path, source)
    for i, v in enumerate(items):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            _fail(source, f"{path}[{i}]", f"must be an integer >= 0, got {v!r}")
    if len(set(items)) != len(items):
        _fail(source, path, "lists a seed twice")
    return tuple(items)


def _scenarios(value: Any, source: str, base_dir: Path) -> tuple[ScenarioRef, ...]:
    from protocol.errors import ScenarioError
    from protocol.scenario_load import load_scenario, read_scenario_file

    refs: list[ScenarioRef] = []
    for i, item in enumerate(_non_empty_list(value, "scenarios", source)):
        path = f"scenarios[{i}]"
        if item == "default":
            refs.append(ScenarioRef("default", "default"))
        elif isinstance(item, str) and item:
            file = Path(item) if Path(item).is_absolute() else base_dir / item
            try:
                load_scenario(file)
                text = read_scenario_file(file)
            except ScenarioError as exc:
                _fail(source, path, str(exc))
            refs.append(ScenarioRef(item, "file", text=text))
        elif isinstance(item, Mapping) and set(item) == {"random"}:
            inner = item["random"]
            if not isinstance(inner, Mapping) or set(inner) != {"seeds"}:
                _fail(source, f"{path}.random", "must be a mapping with one key: seeds")
            for seed in _int_list(inner["seeds"], f"{path}.random.seeds", source):
                refs.append(ScenarioRef(f"random:{seed}", "random", seed=seed))
        else:
            _fail(source, path, f"expected 'default', a scenario file or {{random: {{seeds: ...}}}}, got {item!r}")
    labels = [r.label for r in refs]
    if len(set(labels)) != len(labels):
        _fail(source, "scenarios", "lists a scenario twice")
    return tuple(refs)


def _schemes(value: Any, source: str) -> list[str]:
    from gcs_bs.beamforming.decision import SCHEMES

    items = _non_empty_list(value, "schemes", source)
    for i, s in enumerate(items):
        if s not in SCHEMES:
            _fail(source, f"schemes[{i}]", f"must be one of {', '.join(SCHEMES)}, got {s!r}")
    if len(set(items)) != len(items):
        _fail(source, "schemes", "lists a scheme twice")
    return items


def _controllers(value: Any, source: str, kind: str) -> list[str]:
    items = _non_empty_list(value, "controllers", source)
    for i, c in enumerate(items):
        try:
            parsed = parse_controller(c) if isinstance(c, str) else None
        except ValueError:
            parsed = None
        if parsed is None or (kind == "sitl" and c not in CONTROLLER_KINDS):
            allowed = ", ".join(CONTROLLER_KINDS) + ("" if kind == "sitl" else ", mpc-N<horizon>[-nokeepout]")
            _fail(source, f"controllers[{i}]", f"must be one of {allowed}, got {c!r}")
    if len(set(items)) != len(items):
        _fail(source, "controllers", "lists a controller twice")
    return items


def _grid(value: Any, source: str, scenarios: tuple[ScenarioRef, ...]) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    """Each axis a scenario key path with a non-empty list of values, each value within the key's bounds."""
    from protocol.errors import ScenarioError
    from protocol.scenario_load import load_scenario, parse_scenario_text, scenario_to_dict, with_overrides

    if not isinstance(value, Mapping):
        _fail(source, "grid", f"must be a mapping of scenario key paths to lists of values, got {value!r}")
    if not value and value is not _NO_GRID:
        _fail(source, "grid", "is empty (name at least one scenario key path, or leave grid out)")
    bases: list[Any] = []
    for ref in scenarios:
        if ref.source == "file":
            bases.append(parse_scenario_text(ref.text, ref.label))
        elif not any(b is None for b in bases):
            bases.append(None)  # the default stands for the random scenarios: the same schema
    loaded = [load_scenario(None) if b is None else b for b in bases]
    axes = []
    for key, values in value.items():
        path = f"grid.{key}"
        if not isinstance(key, str) or not key:
            _fail(source, "grid", f"axis names must be scenario key paths, got {key!r}")
        items = _non_empty_list(values, path, source)
        for base in loaded:
            node: Any = scenario_to_dict(base)
            for part in key.split("."):
                if isinstance(node, list) and part.isdigit() and int(part) < len(node):
                    node = node[int(part)]
                elif isinstance(node, dict) and part in node:
                    node = node[part]
                else:
                    _fail(source, path, "names no scenario key")
            if isinstance(node, dict):
                _fail(source, path, "names a section, not a value")
            for i, v in enumerate(items):
                try:
                    with_overrides(base, {key: v})
                except ScenarioError as exc:
                    _fail(source, f"{path}[{i}]", exc.problem if exc.path == key else str(exc))
        if len({json.dumps(v, sort_keys=True) for v in items}) != len(items):
            _fail(source, path, "lists a value twice")
        axes.append((key, tuple(items)))
    return tuple(axes)


def _options(value: Any, source: str, kind: str) -> tuple[tuple[str, Any], ...]:
    """The kind's options, defaults filled in, each checked."""
    if not isinstance(value, Mapping):
        _fail(source, "options", f"must be a mapping, got {value!r}")
    allowed = KIND_OPTIONS[kind]
    for key in value:
        if key not in allowed:
            names = ", ".join(allowed) or "none"
            _fail(source, f"options.{key}", f"unknown option for kind {kind} (allowed: {names})")
    out = {**allowed, **value}

    def positive_int(name: str, v: Any) -> None:
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            _fail(source, f"options.{name}", f"must be an integer >= 1, got {v!r}")

    if kind == "slot-sweep":
        positive_int("stride", out["stride"])
        if out["max_slots"] is not None:
            positive_int("max_slots", out["max_slots"])
        if not isinstance(out["warm_start"], bool):
            _fail(source, "options.warm_start", f"must be true or false, got {out['warm_start']!r}")
        by = out["stride_by_scheme"]
        if not isinstance(by, Mapping):
            _fail(source, "options.stride_by_scheme", f"must be a mapping scheme -> stride, got {by!r}")
        for s, v in by.items():
            positive_int(f"stride_by_scheme.{s}", v)
        out["stride_by_scheme"] = dict(sorted(by.items()))
    elif kind == "sitl":
        d = out["duration_s"]
        if d is not None and (isinstance(d, bool) or not isinstance(d, (int, float)) or not 0 < d < 1e6):
            _fail(source, "options.duration_s", f"must be a number of seconds > 0, got {d!r}")
    elif kind == "stress":
        links = out["links"]
        if not isinstance(links, list) or not links or any(x not in ("lossless", "lossy") for x in links):
            _fail(source, "options.links", f"must be a non-empty list of lossless, lossy, got {links!r}")
        loss = out["loss"]
        if loss is not None and (isinstance(loss, bool) or not isinstance(loss, (int, float)) or not 0 <= loss < 1):
            _fail(source, "options.loss", f"must be a probability in [0, 1), got {loss!r}")
    elif kind == "noop":
        s = out["sleep_s"]
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not 0 <= s <= 3600:
            _fail(source, "options.sleep_s", f"must be a number of seconds in [0, 3600], got {s!r}")
    return tuple(sorted(out.items()))
