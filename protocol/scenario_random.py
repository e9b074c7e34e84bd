"""Random scenarios for a corpus: the geometry classes that break naive planning, on purpose.

``lawn-swipt scenario random --seed N`` writes one of these as a commented YAML file. Every
draw comes from :func:`protocol.seeding.scenario_rng` (retries included), so one seed and one
set of options give one byte-identical file. Everything but the airspace, the base station's
position, the UAS, the zones and ``stream.max_duration_s`` is the paper's Section VI scenario.

Classes (:data:`CLASSES`; each is built on purpose, the comments of the file say where):

* ``overlap``: a moving zone crosses a static zone near a UAS's straight path, while the UAS
  passes there (the union of the two is what the UAS must clear);
* ``behind``: a UAS's destination lies 1-5 m behind a static zone's margin, seen from its start;
* ``on_line``: a static zone centred on a UAS's straight start-destination line;
* ``symmetric``: a stagnation layout: a zone exactly midway between start and destination,
  and/or two equal zones mirrored about the line;
* ``fast_mover``: a zone moving at 0.3-0.5 x the cruise speed across a UAS's straight path
  when the UAS gets there;
* ``many_uas``: 10-20 UAS;
* ``large_airspace``: a square airspace of 600-1500 m side (the paper's is 500 m).

Besides these, ``n_static`` static and ``n_moving`` slow (0.5-2 m/s) background zones are
placed at random. A draw the loader would refuse (:mod:`protocol.scenario_checks`) is never
returned: UAS and zones are redrawn from the same stream until the scenario loads.

The generator lives in ``protocol`` because it produces scenario values and depends on
nothing but the scenario schema, its loader and checks and the seeding table; the vehicle,
the station and the composition layer can all use it (the CLI in ``lawn_swipt`` only wraps it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from protocol.errors import ProtocolUserError, ScenarioError
from protocol.scenario import Nfz, Scenario
from protocol.scenario_checks import MIN_START_SEPARATION_M, destination_conflict, start_conflict
from protocol.scenario_load import load_scenario, parse_scenario, scenario_to_dict
from protocol.seeding import scenario_rng

__all__ = [
    "CLASSES",
    "GEOMETRY_CLASSES",
    "GeneratedScenario",
    "RandomScenarioOptions",
    "generate_scenario",
    "random_scenario_yaml",
    "scenario_yaml",
]

GEOMETRY_CLASSES: tuple[str, ...] = ("overlap", "behind", "on_line", "symmetric", "fast_mover")
CLASSES: tuple[str, ...] = (*GEOMETRY_CLASSES, "many_uas", "large_airspace")

_DRAW_PROBABILITY = {"many_uas": 0.25, "large_airspace": 0.25}  # the others 0.5: keep the corpus quick
_PAPER_SIDE_M = 500.0
_MARGIN_M = 5.0
_MAX_ATTEMPTS = 200
_PLACE_TRIES = 100


@dataclass(frozen=True)
class RandomScenarioOptions:
    """What ``scenario random`` was asked for; None: drawn from the seed's stream."""

    seed: int
    n_uas: int | None = None
    n_static: int | None = None
    n_moving: int | None = None
    airspace_m: float | None = None
    classes: tuple[str, ...] | None = None


@dataclass(frozen=True)
class GeneratedScenario:
    """A generated scenario and what made it: its classes, a note per UAS and zone, the tries."""

    scenario: Scenario
    options: RandomScenarioOptions
    classes: tuple[str, ...]
    uas_notes: tuple[str, ...]
    nfz_notes: tuple[str, ...]
    attempts: int


@dataclass(frozen=True)
class _Draft:
    """One attempt's UAS and zones, before the loader's checks."""

    points: list[tuple[tuple[float, float], tuple[float, float]]]
    uas_notes: list[str]
    zones: list[Nfz]
    nfz_notes: list[str]


def _r(x: float) -> float:
    return round(float(x), 2)


def _pt(p: np.ndarray) -> tuple[float, float]:
    return (_r(p[0]), _r(p[1]))


def _check_options(o: RandomScenarioOptions) -> None:
    if o.seed < 0:
        raise ProtocolUserError(f"--seed must be >= 0, got {o.seed}")
    for name, value, low in (("--uas", o.n_uas, 1), ("--static", o.n_static, 0), ("--moving", o.n_moving, 0)):
        if value is not None and value < low:
            raise ProtocolUserError(f"{name} must be >= {low}, got {value}")
    if o.n_uas is not None and o.n_uas > 250:
        raise ProtocolUserError(f"--uas must be <= 250 (MAVLink system ids), got {o.n_uas}")
    if o.airspace_m is not None and not (math.isfinite(o.airspace_m) and o.airspace_m >= 100.0):
        raise ProtocolUserError(f"--airspace-m must be >= 100, got {o.airspace_m:g}")
    for c in o.classes or ():
        if c not in CLASSES:
            raise ProtocolUserError(f"unknown class {c!r} (allowed: {', '.join(CLASSES)})")
    wanted = set(o.classes or ())
    if "many_uas" in wanted and o.n_uas is not None and o.n_uas < 10:
        raise ProtocolUserError(f"class many_uas needs --uas >= 10, got {o.n_uas}")
    if "large_airspace" in wanted and o.airspace_m is not None and o.airspace_m <= _PAPER_SIDE_M:
        raise ProtocolUserError(f"class large_airspace needs --airspace-m > 500, got {o.airspace_m:g}")


def generate_scenario(options: RandomScenarioOptions) -> GeneratedScenario:
    """The scenario of ``options`` (every draw from ``scenario_rng(options.seed)``)."""
    _check_options(options)
    rng = scenario_rng(options.seed)
    if options.classes is None:
        wanted = [c for c in CLASSES if rng.random() < _DRAW_PROBABILITY.get(c, 0.5)]
        if not wanted:
            wanted = [CLASSES[int(rng.integers(len(CLASSES)))]]
    else:
        wanted = [c for c in CLASSES if c in options.classes]
    if options.n_uas is not None:
        n_uas = options.n_uas
    else:
        n_uas = int(rng.integers(10, 21)) if "many_uas" in wanted else int(rng.integers(1, 6))
    if options.airspace_m is not None:
        side = float(options.airspace_m)
    else:
        side = _r(rng.uniform(600.0, 1500.0)) if "large_airspace" in wanted else _PAPER_SIDE_M
    n_static = options.n_static if options.n_static is not None else int(rng.integers(0, 4))
    n_moving = options.n_moving if options.n_moving is not None else int(rng.integers(0, 3))
    base = scenario_to_dict(load_scenario(None))
    cruise = float(base["stream"]["cruise_speed_mps"])
    horizon = float(math.ceil(base["stream"]["max_duration_s"] * max(1.0, side / _PAPER_SIDE_M)))
    geometry = [c for c in wanted if c in GEOMETRY_CLASSES]
    for attempt in range(1, _MAX_ATTEMPTS + 1):
        draft = _draft(rng, side, n_uas, n_static, n_moving, geometry, cruise, horizon)
        if draft is None:
            continue
        data = _scenario_data(base, options.seed, side, horizon, draft)
        try:
            scenario = parse_scenario(data)
        except ScenarioError:
            continue
        labels = list(geometry)
        if n_uas >= 10:
            labels.append("many_uas")
        if side > _PAPER_SIDE_M:
            labels.append("large_airspace")
        return GeneratedScenario(
            scenario, options, tuple(labels), tuple(draft.uas_notes), tuple(draft.nfz_notes), attempt
        )
    raise ProtocolUserError(
        f"no valid scenario in {_MAX_ATTEMPTS} draws for these options (too many zones or UAS for the airspace?)"
    )


def _random_point(rng: np.random.Generator, side: float) -> np.ndarray:
    return rng.uniform(0.05 * side, 0.95 * side, size=2)


def _random_start(rng: np.random.Generator, side: float) -> np.ndarray:
    """On the airspace's boundary half the time (an entry point, as the paper's), else inside."""
    if rng.random() < 0.5:
        return _random_point(rng, side)
    along, edge = rng.uniform(0.0, side), int(rng.integers(4))
    return np.array([(0.0, along), (side, along), (along, 0.0), (along, side)][edge])


def _random_pair(rng: np.random.Generator, side: float) -> tuple[np.ndarray, np.ndarray]:
    """A start and a destination at least 0.4 side apart."""
    start = _random_start(rng, side)
    while True:
        dest = _random_point(rng, side)
        if np.hypot(*(dest - start)) >= 0.4 * side:
            return start, dest


def _zone(name: str, centre: np.ndarray, radius_m: float, velocity: np.ndarray | None = None) -> Nfz:
    vel = (0.0, 0.0) if velocity is None else _pt(velocity)
    return Nfz(name, _pt(centre), _r(radius_m), vel, _MARGIN_M)


def _crossing_mover(name: str, at: np.ndarray, t_at_s: float, speed: float, heading: float, radius: float) -> Nfz:
    """A zone moving at ``speed`` along ``heading`` that is centred on ``at`` at ``t_at_s``."""
    vel = speed * np.array([math.cos(heading), math.sin(heading)])
    return _zone(name, at - vel * t_at_s, radius, vel)


def _class_zones(
    rng: np.random.Generator,
    cls: str,
    start: np.ndarray,
    dest: np.ndarray,
    cruise: float,
    first: int,
    uas_id: int,
) -> tuple[list[Nfz], list[str]]:
    """The zones that make UAS ``uas_id`` (start, dest) an instance of ``cls``, named from NFZ``first``."""
    span = dest - start
    dist = float(np.hypot(*span))
    u = span / dist
    n = np.array([-u[1], u[0]])
    name = f"NFZ{first}"
    if cls == "behind":
        radius, gap = rng.uniform(15.0, 35.0), rng.uniform(1.0, 5.0)
        zone = _zone(name, dest - u * (radius + _MARGIN_M + gap), radius)
        return [zone], [f"behind: UAS {uas_id}'s destination {gap:.1f} m behind its margin"]
    if cls == "on_line":
        frac, radius = rng.uniform(0.3, 0.7), rng.uniform(15.0, 40.0)
        zone = _zone(name, start + frac * span, radius)
        return [zone], [f"on_line: centred on UAS {uas_id}'s start-destination line at {frac:.2f} of it"]
    if cls == "symmetric":
        variant = ("midpoint", "pair", "both")[int(rng.integers(3))]
        zones, notes = [], []
        radius = rng.uniform(15.0, 35.0)
        if variant in ("midpoint", "both"):
            zones.append(_zone(name, start + 0.5 * span, radius))
            notes.append(f"symmetric: exactly midway between UAS {uas_id}'s start and destination")
        if variant in ("pair", "both"):
            frac = 0.5 if variant == "pair" else rng.uniform(0.25, 0.35)
            reach = radius + _MARGIN_M
            half = rng.uniform(0.5 * reach, 2.0 * reach)
            for side, sign in (("left", 1.0), ("right", -1.0)):
                zones.append(_zone(f"NFZ{first + len(zones)}", start + frac * span + sign * half * n, radius))
                notes.append(
                    f"symmetric: {side} of a pair mirrored about UAS {uas_id}'s line at {frac:.2f}, {half:.1f} m off it"
                )
        return zones, notes
    if cls == "fast_mover":
        frac = rng.uniform(0.3, 0.7)
        speed = rng.uniform(0.3, 0.5) * cruise
        heading = math.atan2(u[1], u[0]) + rng.choice([-1.0, 1.0]) * rng.uniform(math.pi / 4, 3 * math.pi / 4)
        zone = _crossing_mover(name, start + frac * span, frac * dist / cruise, speed, heading, rng.uniform(15, 30))
        return [zone], [
            f"fast_mover: {speed:.1f} m/s ({speed / cruise:.2f} x cruise) across UAS {uas_id}'s line "
            f"at {frac:.2f} of it when the UAS gets there"
        ]
    if cls == "overlap":
        frac, radius = rng.uniform(0.3, 0.7), rng.uniform(20.0, 40.0)
        centre = start + frac * span + rng.uniform(-radius, radius) * n
        static = _zone(name, centre, radius)
        speed = rng.uniform(1.0, 0.5 * cruise)
        meet = centre + rng.uniform(-0.5, 0.5, size=2) * radius
        mover = _crossing_mover(
            f"NFZ{first + 1}", meet, frac * dist / cruise, speed, rng.uniform(-math.pi, math.pi), rng.uniform(15, 30)
        )
        return [static, mover], [
            f"overlap: static, near UAS {uas_id}'s line at {frac:.2f} of it",
            f"overlap: {speed:.1f} m/s, crosses NFZ{first} when UAS {uas_id} passes it",
        ]
    raise ValueError(f"unknown geometry class {cls!r}")  # a bug: the options were checked


def _point_ok(
    zones: list[Nfz],
    start: np.ndarray,
    dest: np.ndarray,
    starts: list[tuple[float, float]],
    horizon: float,
) -> bool:
    s, d = _pt(start), _pt(dest)
    if start_conflict(tuple(zones), s) or destination_conflict(tuple(zones), d, horizon):
        return False
    return all(math.hypot(s[0] - o[0], s[1] - o[1]) >= 5.0 * MIN_START_SEPARATION_M for o in starts)


def _draft(
    rng: np.random.Generator,
    side: float,
    n_uas: int,
    n_static: int,
    n_moving: int,
    geometry: list[str],
    cruise: float,
    horizon: float,
) -> _Draft | None:
    """One attempt: class UAS and zones, background zones, the other UAS; None if one does not fit."""
    points: list[tuple[np.ndarray, np.ndarray]] = []
    uas_notes: list[str] = []
    zones: list[Nfz] = []
    nfz_notes: list[str] = []
    for k, cls in enumerate(geometry):
        index = k % n_uas
        if index == len(points):
            points.append(_random_pair(rng, side))
            uas_notes.append(cls)
        else:
            uas_notes[index] += f", {cls}"
        new, notes = _class_zones(rng, cls, *points[index], cruise, len(zones) + 1, index + 1)
        zones += new
        nfz_notes += notes
    for start, dest in points:  # the class zones of one UAS must leave the others' points free
        if not _point_ok(zones, start, dest, [], horizon):
            return None
    for kind in ["static"] * n_static + ["moving"] * n_moving:
        for _ in range(_PLACE_TRIES):
            radius = rng.uniform(15.0, 40.0)
            velocity = None
            if kind == "moving":
                heading = rng.uniform(-math.pi, math.pi)
                velocity = rng.uniform(0.5, 2.0) * np.array([math.cos(heading), math.sin(heading)])
            zone = _zone(f"NFZ{len(zones) + 1}", rng.uniform(0.0, side, size=2), radius, velocity)
            if all(_point_ok([zone], s, d, [], horizon) for s, d in points):
                zones.append(zone)
                nfz_notes.append(f"background {kind}")
                break
        else:
            return None
    while len(points) < n_uas:
        for _ in range(_PLACE_TRIES):
            start, dest = _random_pair(rng, side)
            if _point_ok(zones, start, dest, [_pt(s) for s, _ in points], horizon):
                points.append((start, dest))
                uas_notes.append("background")
                break
        else:
            return None
    return _Draft([(_pt(s), _pt(d)) for s, d in points], uas_notes, zones, nfz_notes)


def _scenario_data(base: dict[str, Any], seed: int, side: float, horizon: float, draft: _Draft) -> dict[str, Any]:
    """The scenario mapping: the paper's settings with this draft's geometry."""
    data = dict(base)
    data["name"] = f"random-{seed}"
    data["seed"] = seed
    data["airspace"] = {"x_min_m": 0.0, "x_max_m": side, "y_min_m": 0.0, "y_max_m": side}
    data["base_station"] = {**base["base_station"], "position_m": [_r(0.4 * side), _r(0.4 * side)]}
    data["stream"] = {**base["stream"], "max_duration_s": horizon}
    template = base["uas"][0]
    data["uas"] = [
        {**template, "id": k + 1, "start_m": list(s), "destination_m": list(d)} for k, (s, d) in enumerate(draft.points)
    ]
    data["nfz"] = [scenario_to_dict(zone) for zone in draft.zones]
    for zone in data["nfz"]:
        zone["centre_m"], zone["velocity_mps"] = list(zone["centre_m"]), list(zone["velocity_mps"])
    return data


def _flow(value: Any) -> str:
    """``value`` as one line of flow-style YAML (a root scalar's document end marker dropped)."""
    text = yaml.safe_dump(value, default_flow_style=True, sort_keys=False, width=100000)
    return text.removesuffix("\n...\n").strip()


def scenario_yaml(generated: GeneratedScenario) -> str:
    """The commented YAML file of ``generated`` (loads back to the same scenario)."""
    s, o = generated.scenario, generated.options
    n_mov = sum(z.is_mobile for z in s.nfz)
    asked = " ".join(
        f"{flag} {value:g}" if isinstance(value, float) else f"{flag} {value}"
        for flag, value in (
            ("--uas", o.n_uas),
            ("--static", o.n_static),
            ("--moving", o.n_moving),
            ("--airspace-m", o.airspace_m),
        )
        if value is not None
    )
    if o.classes is not None:
        asked += " --class " + " ".join(o.classes)
    side = s.airspace.x_max_m
    lines = [
        f"# Random scenario: lawn-swipt scenario random --seed {o.seed}{' ' + asked if asked else ''}",
        "# (generator protocol.scenario_random, stream protocol.seeding.scenario_rng; same seed and options,",
        "# same file). Every setting not named below is the paper's Section VI scenario (scenario default).",
        f"# classes: {', '.join(generated.classes) or 'none'}"
        + (" (drawn from the seed)" if o.classes is None else " (asked for)"),
        f"# parameters: airspace {side:g} m x {side:g} m, {len(s.uas)} UAS, {len(s.nfz)} NFZs "
        f"({len(s.nfz) - n_mov} static, {n_mov} moving), margin {_MARGIN_M:g} m, base station at 0.4 x side,",
        f"# stream.max_duration_s {s.stream.max_duration_s:g} s (180 s per 500 m of side); draw {generated.attempts}"
        " (earlier draws did not fit and were redrawn from the same stream)",
    ]
    data = scenario_to_dict(s)
    for key, value in data.items():
        if key == "uas":
            lines.append("uas:")
            for entry, note in zip(value, generated.uas_notes, strict=True):
                lines.append(f"  - {_flow(entry)}  # {note}")
        elif key == "nfz":
            lines.append("nfz:" + ("" if value else " []"))
            for entry, note in zip(value, generated.nfz_notes, strict=True):
                lines.append(f"  - {_flow(entry)}  # {note}")
        elif isinstance(value, dict):
            lines.append(f"{key}:")
            lines += [f"  {sub}: {_flow(item)}" for sub, item in value.items()]
        else:
            lines.append(f"{key}: {_flow(value)}")
    return "\n".join(lines) + "\n"


def random_scenario_yaml(options: RandomScenarioOptions) -> str:
    """The commented YAML file of the scenario that ``options`` give."""
    return scenario_yaml(generate_scenario(options))
