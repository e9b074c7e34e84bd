"""Foxglove-viewable channels of a run: JSON messages with Foxglove's well-known schemas.

Open a run's ``gcs.mcap`` in Foxglove: the Map panel shows ``/foxglove/uas<k>/location``
(``foxglove.LocationFix``, from the scenario's geodetic origin), the 3D panel (display frame
``world``) shows ``/foxglove/scene`` (``foxglove.SceneUpdate``, once at t = 0: the BS, the
reference paths, the destinations, the static NFZs, and a marker for each UAS and each
moving NFZ in that object's own frame, ``frame_locked`` so it follows the frame), ``/tf``
(``foxglove.FrameTransforms``, every slot: world -> ``uas<k>`` at the estimate and heading,
world -> ``nfz/<name>`` where each moving NFZ is at that time) and ``/foxglove/trails``
(every ``trail_every`` slots: one new segment of each flown path, which accumulate in the
viewer). The markers are drawn once and moved by the transforms, so a slot costs one
LocationFix per UAS and one small FrameTransforms, not a redrawn scene (3x less JSON).

Frame ``world`` is ENU with its origin at the plane's (0, 0) on the ground: the paper plane's
x east, y north (NOTES 7), z up, so scene coordinates are the paper's metres directly.
Positions are the GCS's estimates (what the station saw); times are simulation time only, so
the channels are as deterministic as the decisions. Scene and transform coordinates are
rounded to the millimetre and quaternions to 1e-9 (a viewer needs no more, and short numbers
halve the JSON encoding); the LocationFix degrees are not rounded.

The schemas (:data:`FOXGLOVE_SCHEMAS`) are built here field by field after the published
definitions (github.com/foxglove/foxglove-sdk, ``schemas/jsonschema``), with their ``required``
lists, and registered under the names Foxglove recognises (``foxglove.LocationFix``...).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np

from logs.recorder import DEFAULT_LOG_EPOCH_NS
from logs.sink import RecordSink
from protocol.scenario import Scenario

__all__ = [
    "FOXGLOVE_SCHEMAS",
    "FRAME_TRANSFORMS_SCHEMA",
    "FRAME_TRANSFORM_SCHEMA",
    "LOCATION_FIX_SCHEMA",
    "SCENE_UPDATE_SCHEMA",
    "WORLD_FRAME",
    "FoxgloveChannels",
    "ReferencePath",
    "frame_transform",
    "location_fix",
    "scene_entity",
    "timestamp",
]

WORLD_FRAME = "world"
_NUM, _STR, _BOOL = {"type": "number"}, {"type": "string"}, {"type": "boolean"}


def _object(title: str | None, props: Mapping[str, Any], required: Sequence[str] | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {
        "type": "object",
        "properties": dict(props),
        "required": list(props) if required is None else list(required),
    }
    if title:
        out["title"] = title
    return out


def _array(items: Mapping[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": dict(items)}


def _enum(title: str, names: Sequence[str]) -> dict[str, Any]:
    return {"title": title, "oneOf": [{"title": n, "const": i} for i, n in enumerate(names)]}


_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
}
_DURATION = {
    "type": "object",
    "title": "duration",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
}
_VEC3 = _object("foxglove.Vector3", {"x": _NUM, "y": _NUM, "z": _NUM})
_POINT3 = _object("foxglove.Point3", {"x": _NUM, "y": _NUM, "z": _NUM})
_QUAT = _object("foxglove.Quaternion", {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
_COLOR = _object("foxglove.Color", {"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM})
_POSE = _object("foxglove.Pose", {"position": _VEC3, "orientation": _QUAT})
_SIZED = {"pose": _POSE, "size": _VEC3, "color": _COLOR}
_PRIMITIVES = {
    "arrows": _object(
        "foxglove.ArrowPrimitive",
        {
            "pose": _POSE,
            "shaft_length": _NUM,
            "shaft_diameter": _NUM,
            "head_length": _NUM,
            "head_diameter": _NUM,
            "color": _COLOR,
        },
    ),
    "cubes": _object("foxglove.CubePrimitive", _SIZED),
    "spheres": _object("foxglove.SpherePrimitive", _SIZED),
    "cylinders": _object("foxglove.CylinderPrimitive", {**_SIZED, "bottom_scale": _NUM, "top_scale": _NUM}),
    "lines": _object(
        "foxglove.LinePrimitive",
        {
            "type": _enum("foxglove.LineType", ("LINE_STRIP", "LINE_LOOP", "LINE_LIST")),
            "pose": _POSE,
            "thickness": _NUM,
            "scale_invariant": _BOOL,
            "points": _array(_POINT3),
            "color": _COLOR,
            "colors": _array(_COLOR),
            "indices": _array({"type": "integer", "minimum": 0}),
        },
    ),
    "triangles": _object(
        "foxglove.TriangleListPrimitive",
        {
            "pose": _POSE,
            "points": _array(_POINT3),
            "color": _COLOR,
            "colors": _array(_COLOR),
            "indices": _array({"type": "integer", "minimum": 0}),
        },
    ),
    "texts": _object(
        "foxglove.TextPrimitive",
        {"pose": _POSE, "billboard": _BOOL, "font_size": _NUM, "scale_invariant": _BOOL, "color": _COLOR, "text": _STR},
    ),
    "models": _object(
        "foxglove.ModelPrimitive",
        {
            "pose": _POSE,
            "scale": _VEC3,
            "color": _COLOR,
            "override_color": _BOOL,
            "url": _STR,
            "media_type": _STR,
            "data": {"type": "string", "contentEncoding": "base64"},
        },
    ),
}
_ENTITY = _object(
    "foxglove.SceneEntity",
    {
        "timestamp": _TIME,
        "frame_id": _STR,
        "id": _STR,
        "lifetime": _DURATION,
        "frame_locked": _BOOL,
        "metadata": _array(_object("foxglove.KeyValuePair", {"key": _STR, "value": _STR})),
        **{name: _array(schema) for name, schema in _PRIMITIVES.items()},
    },
)
_DELETION = _object(
    "foxglove.SceneEntityDeletion",
    {"timestamp": _TIME, "type": _enum("foxglove.SceneEntityDeletionType", ("MATCHING_ID", "ALL")), "id": _STR},
)

#: ``foxglove.LocationFix``: a GNSS-style fix (degrees, metres above MSL).
LOCATION_FIX_SCHEMA = _object(
    "foxglove.LocationFix",
    {
        "timestamp": _TIME,
        "frame_id": _STR,
        "latitude": _NUM,
        "longitude": _NUM,
        "altitude": _NUM,
        "position_covariance": {"type": "array", "items": _NUM, "minItems": 9, "maxItems": 9},
        "position_covariance_type": _enum(
            "foxglove.PositionCovarianceType", ("UNKNOWN", "APPROXIMATED", "DIAGONAL_KNOWN", "KNOWN")
        ),
        "color": _COLOR,
    },
    ["latitude", "longitude", "altitude", "position_covariance", "position_covariance_type"],
)
#: ``foxglove.SceneUpdate``: entities to add or replace, and deletions.
SCENE_UPDATE_SCHEMA = _object("foxglove.SceneUpdate", {"deletions": _array(_DELETION), "entities": _array(_ENTITY)})
#: ``foxglove.FrameTransform``: the pose of a child frame in its parent.
FRAME_TRANSFORM_SCHEMA = _object(
    "foxglove.FrameTransform",
    {"timestamp": _TIME, "parent_frame_id": _STR, "child_frame_id": _STR, "translation": _VEC3, "rotation": _QUAT},
)
#: ``foxglove.FrameTransforms``: several transforms in one message (the ``/tf`` channel).
FRAME_TRANSFORMS_SCHEMA = _object("foxglove.FrameTransforms", {"transforms": _array(FRAME_TRANSFORM_SCHEMA)})
#: The schemas of the channels written (FrameTransform only inside FrameTransforms).
FOXGLOVE_SCHEMAS: dict[str, dict[str, Any]] = {
    s["title"]: s for s in (LOCATION_FIX_SCHEMA, SCENE_UPDATE_SCHEMA, FRAME_TRANSFORMS_SCHEMA)
}

_PALETTE = ((0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.58, 0.4, 0.74), (0.55, 0.34, 0.29))


def timestamp(t_ns: int) -> dict[str, int]:
    """A Foxglove time from sim time in ns."""
    return {"sec": int(t_ns // 1_000_000_000), "nsec": int(t_ns % 1_000_000_000)}


def _color(rgb: Sequence[float], a: float = 1.0) -> dict[str, float]:
    return {"r": float(rgb[0]), "g": float(rgb[1]), "b": float(rgb[2]), "a": float(a)}


def _yaw_quat(yaw_rad: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": round(math.sin(yaw_rad / 2.0), 9), "w": round(math.cos(yaw_rad / 2.0), 9)}


def _xyz(x: float, y: float, z: float) -> dict[str, float]:
    """A point in metres, to the millimetre."""
    return {"x": round(float(x), 3), "y": round(float(y), 3), "z": round(float(z), 3)}


def _pose(x: float, y: float, z: float, yaw_rad: float = 0.0) -> dict[str, Any]:
    return {"position": _xyz(x, y, z), "orientation": _yaw_quat(yaw_rad)}


def location_fix(
    t_ns: int, frame_id: str, lat_deg: float, lon_deg: float, alt_m: float, sigma_m: float = 1.0
) -> dict[str, Any]:
    """A LocationFix message (diagonal ENU covariance ``sigma_m^2``)."""
    var = float(sigma_m) ** 2
    return {
        "timestamp": timestamp(t_ns),
        "frame_id": frame_id,
        "latitude": float(lat_deg),
        "longitude": float(lon_deg),
        "altitude": float(alt_m),
        "position_covariance": [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, var],
        "position_covariance_type": 2,
    }


def frame_transform(t_ns: int, parent: str, child: str, xyz_m: Sequence[float], yaw_rad: float) -> dict[str, Any]:
    """A FrameTransform: ``child`` at ``xyz_m`` in ``parent``, rotated by ``yaw_rad`` about z (ENU, CCW from x)."""
    return {
        "timestamp": timestamp(t_ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": _xyz(xyz_m[0], xyz_m[1], xyz_m[2]),
        "rotation": _yaw_quat(yaw_rad),
    }


def scene_entity(
    t_ns: int,
    entity_id: str,
    frame_id: str = WORLD_FRAME,
    frame_locked: bool = False,
    **primitives: list[dict[str, Any]],
) -> dict[str, Any]:
    """A SceneEntity with every primitive list present (empty unless given); lifetime 0 = until replaced.
    ``frame_locked``: the entity follows ``frame_id`` as its transform moves (else it stays where
    the frame was at ``t_ns``)."""
    unknown = set(primitives) - set(_PRIMITIVES)
    if unknown:
        raise ValueError(f"unknown primitive lists {sorted(unknown)}")
    return {
        "timestamp": timestamp(t_ns),
        "frame_id": frame_id,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": bool(frame_locked),
        "metadata": [],
        **{name: list(primitives.get(name, [])) for name in _PRIMITIVES},
    }


def _line(points_xyz: np.ndarray, rgb: Sequence[float], thickness_px: float, alpha: float = 1.0) -> dict[str, Any]:
    return {
        "type": 0,
        "pose": _pose(0, 0, 0),
        "thickness": float(thickness_px),
        "scale_invariant": True,
        "points": [_xyz(p[0], p[1], p[2]) for p in points_xyz],
        "color": _color(rgb, alpha),
        "colors": [],
        "indices": [],
    }


def _text(x: float, y: float, z: float, text: str) -> dict[str, Any]:
    return {
        "pose": _pose(x, y, z),
        "billboard": True,
        "font_size": 14.0,
        "scale_invariant": True,
        "color": _color((0.1, 0.1, 0.1)),
        "text": text,
    }


def _write_scene(log: RecordSink, topic: str, entities: list[dict[str, Any]], t_ns: int) -> None:
    """One SceneUpdate adding or replacing ``entities`` (first record of the topic checked)."""
    log.write_json(topic, {"deletions": [], "entities": entities}, t_ns, SCENE_UPDATE_SCHEMA, check_every=False)


def _nfz_entity(
    t_ns: int, name: str, centre_m: Sequence[float], radius_m: float, height_m: float, frame_id: str = WORLD_FRAME
) -> dict[str, Any]:
    """An NFZ cylinder with its name, at ``centre_m`` in ``frame_id`` (frame-locked unless in ``world``)."""
    return scene_entity(
        t_ns,
        f"nfz/{name}",
        frame_id,
        frame_id != WORLD_FRAME,
        cylinders=[
            {
                "pose": _pose(centre_m[0], centre_m[1], height_m / 2),
                "size": _xyz(2 * radius_m, 2 * radius_m, height_m),
                "bottom_scale": 1.0,
                "top_scale": 1.0,
                "color": _color((0.85, 0.1, 0.1), 0.35),
            }
        ],
        texts=[_text(centre_m[0], centre_m[1], height_m + 4, name)],
    )


class ReferencePath(Protocol):
    """What the channels draw of a planned reference (``gcs_bs.planner.Reference``, which
    ``logs`` may not import): its states ``(N, 4)``, x and y in metres first."""

    @property
    def state(self) -> np.ndarray: ...

    def __len__(self) -> int: ...


class FoxgloveChannels:
    """Writes the Foxglove channels of a run into a log (anything with ``write_json(topic, record, t_ns, schema,
    check_every=...)``); each topic's first record is schema-checked, the rest come from the same builders."""

    def __init__(
        self,
        scenario: Scenario,
        references: Mapping[int, ReferencePath],
        trail_every: int = 10,
        epoch_ns: int = DEFAULT_LOG_EPOCH_NS,
    ) -> None:
        self.scenario = scenario
        #: the messages' own ``timestamp`` fields: the log's epoch + simulation time, as its log_time
        self.epoch_ns = int(epoch_ns)
        self.refs = references
        self.trail_every = max(1, int(trail_every))
        self.colors = {u.id: _PALETTE[i % len(_PALETTE)] for i, u in enumerate(scenario.uas)}
        self.trails: dict[int, list[tuple[float, float, float]]] = {u.id: [] for u in scenario.uas}
        self.nfz_height_m = 2.0 * max((u.altitude_m for u in scenario.uas), default=20.0)
        #: NFZs that move: a frame-locked marker each, moved by /tf every slot (the static ones sit in world)
        self.moving_nfz = tuple(z for z in scenario.nfz if z.is_mobile)

    def start(self, log: RecordSink, t_ns: int = 0) -> None:
        """The scene: the BS, each reference path and destination, the static NFZs, and the
        frame-locked markers of each UAS and moving NFZ (placed by ``/tf`` every slot)."""
        s = self.scenario
        bs = s.base_station
        stamp = self.epoch_ns + t_ns
        entities = [
            scene_entity(
                stamp,
                "bs",
                cubes=[
                    {
                        "pose": _pose(bs.position_m[0], bs.position_m[1], bs.height_m / 2),
                        "size": {"x": 6.0, "y": 6.0, "z": bs.height_m},
                        "color": _color((0.2, 0.2, 0.2)),
                    }
                ],
                texts=[_text(bs.position_m[0], bs.position_m[1], bs.height_m + 6, "BS")],
            )
        ]
        for u in s.uas:
            ref = self.refs.get(u.id)
            if ref is not None:
                pts = np.column_stack([ref.state[:, 0], ref.state[:, 1], np.full(len(ref), u.altitude_m)])
                entities.append(
                    scene_entity(
                        stamp,
                        f"reference/uas{u.id}",
                        lines=[_line(pts[::5] if len(pts) > 10 else pts, self.colors[u.id], 2.0, 0.5)],
                    )
                )
            d = u.destination_m
            entities.append(
                scene_entity(
                    stamp,
                    f"destination/uas{u.id}",
                    spheres=[
                        {
                            "pose": _pose(d[0], d[1], u.altitude_m),
                            "size": {"x": 4.0, "y": 4.0, "z": 4.0},
                            "color": _color(self.colors[u.id], 0.6),
                        }
                    ],
                )
            )
            entities.append(
                scene_entity(
                    stamp,
                    f"uas{u.id}",
                    f"uas{u.id}",
                    True,
                    spheres=[{"pose": _pose(0, 0, 0), "size": _xyz(5.0, 5.0, 5.0), "color": _color(self.colors[u.id])}],
                    texts=[_text(0, 0, 6, f"UAS {u.id}")],
                )
            )
        entities += [
            _nfz_entity(stamp, z.name, z.centre_m, z.radius_m, self.nfz_height_m) for z in s.nfz if not z.is_mobile
        ]
        entities += [
            _nfz_entity(stamp, z.name, (0.0, 0.0), z.radius_m, self.nfz_height_m, f"nfz/{z.name}")
            for z in self.moving_nfz
        ]
        _write_scene(log, "/foxglove/scene", entities, t_ns)

    def slot(self, log: RecordSink, n: int, t_s: float, estimates: Mapping[int, np.ndarray | None], t_ns: int) -> None:
        """One slot: each UAS's fix, the transforms of every UAS and moving NFZ; the trails every ``trail_every``."""
        s = self.scenario
        stamp = self.epoch_ns + t_ns
        transforms = []
        for k, est in estimates.items():
            if est is None:
                continue
            uas = s.uas_by_id(k)
            x, y, theta = float(est[0]), float(est[1]), float(est[2])
            lat, lon, alt = s.origin.to_geodetic(x, y, uas.altitude_m)
            log.write_json(
                f"/foxglove/uas{k}/location",
                location_fix(stamp, f"uas{k}", lat, lon, alt),
                t_ns,
                LOCATION_FIX_SCHEMA,
                check_every=False,
            )
            transforms.append(frame_transform(stamp, WORLD_FRAME, f"uas{k}", (x, y, uas.altitude_m), theta))
            self.trails.setdefault(k, []).append((x, y, uas.altitude_m))
        if self.moving_nfz:
            centres = s.nfz_set.centres_at(t_s)  # (M, 2): every NFZ at once
            for z, (cx, cy) in zip(s.nfz, centres, strict=True):
                if z.is_mobile:
                    transforms.append(frame_transform(stamp, WORLD_FRAME, f"nfz/{z.name}", (cx, cy, 0.0), 0.0))
        if transforms:
            log.write_json("/tf", {"transforms": transforms}, t_ns, FRAME_TRANSFORMS_SCHEMA, check_every=False)
        if n % self.trail_every == 0:
            # Each update adds one segment entity (the points since the last update, joined to
            # it), so the flown path accumulates in the viewer while the writer keeps only the
            # points of the current segment: constant memory and cost however long the run.
            trails = [
                scene_entity(
                    stamp, f"flown/uas{k}/{n}", lines=[_line(np.asarray(p), self.colors.get(k, (0, 0, 0)), 3.0)]
                )
                for k, p in self.trails.items()
                if len(p) >= 2
            ]
            if trails:
                _write_scene(log, "/foxglove/trails", trails, t_ns)
            self.trails = {k: p[-1:] for k, p in self.trails.items()}
