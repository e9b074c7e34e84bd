"""The vehicle's mission store and the MAVLink mission protocol (upload, download, clear).

Upload (the tool is the sender): MISSION_COUNT -> the vehicle asks MISSION_REQUEST_INT 0..n-1,
the tool answers MISSION_ITEM_INT (MISSION_ITEM accepted too), and the vehicle ends with
MISSION_ACK. The new mission replaces the old one only when every item arrived and was valid
(atomic, as PX4 does); a refused item ends the transfer with the ACK's error and the old mission
stays. An item out of turn is answered with a request for the expected one; a new MISSION_COUNT
restarts the transfer; a request not answered within :data:`REQUEST_RETRY_S` is sent again
(:meth:`MissionProtocol.retransmits`, up to :data:`REQUEST_RETRIES` times, then the transfer is
dropped), and the last item repeated after the ACK (the tool missed it) gets the ACK again.

Download: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT / MISSION_REQUEST for each
item -> MISSION_ITEM_INT, exactly as uploaded (frame, command, params, coordinates). Other mission
types (fence, rally) are empty: their list has 0 items and an upload is refused UNSUPPORTED.
MISSION_CLEAR_ALL empties the store; MISSION_SET_CURRENT picks the item flown next.

Items: MAV_CMD_NAV_WAYPOINT only (other commands: MAV_MISSION_UNSUPPORTED), in a global frame
(latitude / longitude, converted with the scenario's origin; altitude ignored: the simulation is
planar at the UAS's altitude) or MAV_FRAME_LOCAL_NED (x north, y east in metres, 1e-4 m units
in MISSION_ITEM_INT); a position outside the airspace is refused (INVALID_PARAM5_X / PARAM6_Y).
At most :data:`MAX_ITEMS` items (NO_SPACE beyond). Every reply is one frame per request (no
amplification); the vehicle rate-limits each source before parsing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.frames import GeodeticOrigin
from protocol.mavlink import Address, MavMessage
from protocol.scenario import Airspace

__all__ = [
    "MAX_ITEMS",
    "MISSION_MESSAGES",
    "REQUEST_RETRIES",
    "REQUEST_RETRY_S",
    "TRANSFER_TIMEOUT_S",
    "Mission",
    "MissionItem",
    "MissionProtocol",
    "Waypoint",
]

MAX_ITEMS = 256
TRANSFER_TIMEOUT_S = 5.0
#: an upload's request is sent again after this long without the item (wall clock), at most
#: :data:`REQUEST_RETRIES` times, then the transfer is dropped
REQUEST_RETRY_S = 1.0
REQUEST_RETRIES = 4
MAV_CMD_NAV_WAYPOINT = 16
MAV_FRAME_GLOBAL = 0
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
_GLOBAL_FRAMES = (
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
)
MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_ERROR = 1
MAV_MISSION_UNSUPPORTED_FRAME = 2
MAV_MISSION_UNSUPPORTED = 3
MAV_MISSION_NO_SPACE = 4
MAV_MISSION_INVALID_PARAM5_X = 10
MAV_MISSION_INVALID_PARAM6_Y = 11
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_DENIED = 14
#: the messages :meth:`MissionProtocol.handle` answers
MISSION_MESSAGES = frozenset(
    {
        "MISSION_COUNT",
        "MISSION_ITEM_INT",
        "MISSION_ITEM",
        "MISSION_REQUEST_LIST",
        "MISSION_REQUEST_INT",
        "MISSION_REQUEST",
        "MISSION_CLEAR_ALL",
        "MISSION_SET_CURRENT",
        "MISSION_ACK",
    }
)
Reply = tuple[str, dict]


@dataclass(frozen=True)
class Waypoint:
    """Where a mission item takes the vehicle: a plane position and its acceptance radius (0: NAV_ACC_RAD)."""

    x_m: float
    y_m: float
    acceptance_m: float


@dataclass(frozen=True)
class MissionItem:
    """One item as uploaded (the fields of MISSION_ITEM_INT, sent back unchanged) and its waypoint."""

    frame: int
    command: int
    autocontinue: int
    params: tuple[float, float, float, float]
    x: int
    y: int
    z: float
    waypoint: Waypoint


@dataclass(frozen=True)
class Mission:
    """The vehicle's stored mission (mission type 0)."""

    items: tuple[MissionItem, ...] = ()

    @property
    def waypoints(self) -> tuple[Waypoint, ...]:
        return tuple(item.waypoint for item in self.items)


@dataclass
class _Upload:
    partner: tuple[int, int]
    count: int
    items: list[MissionItem]
    last_s: float
    #: where the requests go (the caller's source address) and how often one was repeated
    address: Address | None = None
    retries: int = 0


def _item_fields(msg: MavMessage) -> tuple[int, int, float]:
    """(x, y, z) of MISSION_ITEM_INT, or of MISSION_ITEM converted to its integer encoding."""
    if msg.get_type() == "MISSION_ITEM_INT":
        return int(msg.x), int(msg.y), float(msg.z)
    frame, x, y = int(msg.frame), float(msg.x), float(msg.y)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError("non-finite coordinate")
    scale = 1e7 if frame in _GLOBAL_FRAMES else 1e4
    return int(round(x * scale)), int(round(y * scale)), float(msg.z)


class MissionProtocol:
    """The mission store of one vehicle and its side of the mission protocol."""

    def __init__(self, system_id: int, origin: GeodeticOrigin, airspace: Airspace) -> None:
        self.system_id = system_id
        self.origin = origin
        self.airspace = airspace
        self.mission = Mission()
        #: the item flown next (MISSION_SET_CURRENT; the follower advances it)
        self.current = 0
        #: bumped on every change of the stored mission, so a follower knows to restart
        self.version = 0
        self._upload: _Upload | None = None
        #: refused requests by kind (``mission_<reason>``)
        self.rejected: dict[str, int] = {}

    def _count(self, kind: str) -> None:
        self.rejected[kind] = self.rejected.get(kind, 0) + 1

    def _for_us(self, msg: MavMessage) -> bool:
        return int(getattr(msg, "target_system", 0)) in (0, self.system_id)

    @staticmethod
    def _to(msg: MavMessage) -> dict:
        return {"target_system": msg.get_srcSystem(), "target_component": msg.get_srcComponent()}

    def _ack(self, msg: MavMessage, result: int, mission_type: int = MAV_MISSION_TYPE_MISSION) -> Reply:
        return "MISSION_ACK", {**self._to(msg), "type": result, "mission_type": mission_type}

    @property
    def uploading(self) -> bool:
        """An upload is in progress (its request is repeated on the wall clock, :meth:`retransmits`)."""
        return self._upload is not None

    def retransmits(self, now_s: float) -> list[tuple[Reply, Address]]:
        """The upload's request again, with the address it goes to, once :data:`REQUEST_RETRY_S` passed."""
        up = self._upload
        if up is None or up.address is None or now_s - up.last_s < REQUEST_RETRY_S:
            return []
        if up.retries >= REQUEST_RETRIES:
            self._upload = None
            self._count("mission_upload_timeout")
            return []
        up.retries += 1
        up.last_s = now_s
        to = {"target_system": up.partner[0], "target_component": up.partner[1]}
        seq = len(up.items)
        return [(("MISSION_REQUEST_INT", {**to, "seq": seq, "mission_type": MAV_MISSION_TYPE_MISSION}), up.address)]

    def handle(self, msg: MavMessage, now_s: float, source: Address | None = None) -> list[Reply]:
        """The replies to one mission message (a write only when the caller trusts its sender);
        ``source`` is where an upload's repeated requests go (:meth:`retransmits`)."""
        kind = msg.get_type()
        if not self._for_us(msg):
            return []
        mission_type = int(getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION))
        if kind == "MISSION_REQUEST_LIST":
            count = len(self.mission.items) if mission_type == MAV_MISSION_TYPE_MISSION else 0
            return [("MISSION_COUNT", {**self._to(msg), "count": count, "mission_type": mission_type})]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            return [self._item_reply(msg, mission_type)]
        if kind == "MISSION_ACK":
            return []  # the end of a download: nothing to do
        if kind == "MISSION_CLEAR_ALL":
            if mission_type == MAV_MISSION_TYPE_MISSION:
                self._store(Mission())
            return [self._ack(msg, MAV_MISSION_ACCEPTED, mission_type)]
        if kind == "MISSION_SET_CURRENT":
            seq = int(msg.seq)
            if not 0 <= seq < len(self.mission.items):
                self._count("mission_bad_current")
                return [self._ack(msg, MAV_MISSION_INVALID_SEQUENCE)]
            self.current = seq
            return [self.current_message()]
        if kind == "MISSION_COUNT":
            replies = self._start_upload(msg, mission_type, now_s)
            if self._upload is not None:
                self._upload.address = source
            return replies
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._item(msg, now_s)
        return []

    def current_message(self) -> Reply:
        """MISSION_CURRENT: the item flown next, of how many (mission_state 0: unknown, as allowed)."""
        return "MISSION_CURRENT", {
            "seq": self.current,
            "total": len(self.mission.items) if self.mission.items else 0xFFFF,
            "mission_state": 0,
            "mission_mode": 0,
        }

    def _store(self, mission: Mission) -> None:
        self.mission = mission
        self.current = 0
        self.version += 1

    def _item_reply(self, msg: MavMessage, mission_type: int) -> Reply:
        seq = int(msg.seq)
        items = self.mission.items if mission_type == MAV_MISSION_TYPE_MISSION else ()
        if not 0 <= seq < len(items):
            self._count("mission_bad_request")
            return self._ack(msg, MAV_MISSION_INVALID_SEQUENCE, mission_type)
        item = items[seq]
        p1, p2, p3, p4 = item.params
        return "MISSION_ITEM_INT", {
            **self._to(msg),
            "seq": seq,
            "frame": item.frame,
            "command": item.command,
            "current": int(seq == self.current),
            "autocontinue": item.autocontinue,
            "param1": p1,
            "param2": p2,
            "param3": p3,
            "param4": p4,
            "x": item.x,
            "y": item.y,
            "z": item.z,
            "mission_type": mission_type,
        }

    def _start_upload(self, msg: MavMessage, mission_type: int, now_s: float) -> list[Reply]:
        count = int(msg.count)
        if mission_type != MAV_MISSION_TYPE_MISSION:
            self._count("mission_unsupported_type")
            return [self._ack(msg, MAV_MISSION_UNSUPPORTED, mission_type)]
        if count > MAX_ITEMS:
            self._count("mission_no_space")
            return [self._ack(msg, MAV_MISSION_NO_SPACE)]
        self._upload = None
        if count == 0:  # an empty upload clears the mission
            self._store(Mission())
            return [self._ack(msg, MAV_MISSION_ACCEPTED)]
        self._upload = _Upload((msg.get_srcSystem(), msg.get_srcComponent()), count, [], now_s)
        return [self._request(msg, 0)]

    def _request(self, msg: MavMessage, seq: int) -> Reply:
        return "MISSION_REQUEST_INT", {**self._to(msg), "seq": seq, "mission_type": MAV_MISSION_TYPE_MISSION}

    def _item(self, msg: MavMessage, now_s: float) -> list[Reply]:
        up = self._upload
        if up is not None and now_s - up.last_s > TRANSFER_TIMEOUT_S:
            self._upload = up = None
            self._count("mission_upload_timeout")
        items = self.mission.items
        if up is None and items and int(msg.seq) == len(items) - 1:
            return [self._ack(msg, MAV_MISSION_ACCEPTED)]  # the last item again: our ACK was lost
        if up is None or (msg.get_srcSystem(), msg.get_srcComponent()) != up.partner:
            self._count("mission_item_without_upload")
            return [self._ack(msg, MAV_MISSION_DENIED)] if up is None else []
        if int(getattr(msg, "mission_type", 0)) != MAV_MISSION_TYPE_MISSION:
            return [self._request(msg, len(up.items))]
        seq = int(msg.seq)
        expected = len(up.items)
        if seq != expected:  # a repeat or one out of turn: ask again for the one expected
            return [self._request(msg, expected)]
        up.last_s, up.retries = now_s, 0
        result, item = self._parse_item(msg)
        if item is None:
            self._upload = None
            self._count("mission_bad_item")
            return [self._ack(msg, result)]
        up.items.append(item)
        if len(up.items) < up.count:
            return [self._request(msg, len(up.items))]
        self._upload = None
        self._store(Mission(tuple(up.items)))
        return [self._ack(msg, MAV_MISSION_ACCEPTED)]

    def _parse_item(self, msg: MavMessage) -> tuple[int, MissionItem | None]:
        frame, command = int(msg.frame), int(msg.command)
        params = (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4))
        if command != MAV_CMD_NAV_WAYPOINT:
            return MAV_MISSION_UNSUPPORTED, None
        x, y, z = _item_fields(msg)
        if frame in _GLOBAL_FRAMES:
            px, py, _ = self.origin.to_plane(x * 1e-7, y * 1e-7, self.origin.alt_m)
        elif frame == MAV_FRAME_LOCAL_NED:
            px, py = y * 1e-4, x * 1e-4  # NED (north, east) -> plane (x east, y north)
        else:
            return MAV_MISSION_UNSUPPORTED_FRAME, None
        a = self.airspace  # param5 / x is north (latitude), param6 / y east (longitude)
        if not a.x_min_m <= px <= a.x_max_m:
            return MAV_MISSION_INVALID_PARAM6_Y, None
        if not a.y_min_m <= py <= a.y_max_m:
            return MAV_MISSION_INVALID_PARAM5_X, None
        if any(math.isinf(p) for p in params) or not math.isfinite(z):
            return MAV_MISSION_ERROR, None
        radius = params[1] if params[1] > 0 else 0.0  # NaN (unset, as PX4 allows) compares False
        wp = Waypoint(float(px), float(py), float(radius))
        return MAV_MISSION_ACCEPTED, MissionItem(frame, command, int(msg.autocontinue), params, x, y, z, wp)
