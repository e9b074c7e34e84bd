"""The vehicle's parameter, mission, TIMESYNC and PING answers, and who may ask for what.

:class:`LinkServices` owns the parameter table (:mod:`uas_sim.params`), the mission store and
protocol (:mod:`uas_sim.mission`) and the mission follower (:mod:`uas_sim.mission_follow`); the
vehicle hands it every frame of :data:`OWNED_MESSAGES` and sends the replies back to the source.

Who may ask (the attacker's view): a *write* (PARAM_SET, mission upload, clear, set-current) is
applied only from a trusted frame: signed under signing ``required`` (the base-station link), or
unsigned on the operator port (:mod:`uas_sim.operator`, none by default); an untrusted write is
refused and counted, never answered (under ``required`` the parser already drops it).
Flying the mission is a mode (AUTO.MISSION: MAV_CMD_MISSION_START or DO_SET_MODE,
:mod:`uas_sim.commands`), offered while a mission is stored; the vehicle then calls
:meth:`LinkServices.mission_step` once a slot. A *read* (:data:`READ_ONLY_MESSAGES`: the parameter
list or one parameter, the mission download, PING, TIMESYNC) is answered unsigned too, but only
to a telemetry output the vehicle was started with (``--out``: where its telemetry goes anyway),
never to any other source, so a spoofed request cannot turn the vehicle into a reflector
toward a third party. Every request gets at most one reply frame except PARAM_REQUEST_LIST
(one PARAM_VALUE per parameter), which is answered at most once per
:data:`PARAM_LIST_INTERVAL_S` per source; and each source is rate-limited before parsing.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from types import ModuleType

import numpy as np

from protocol.mavlink import Address, MavMessage, SigningConfig
from uas_sim.mission import MISSION_MESSAGES, MissionProtocol
from uas_sim.mission_follow import FollowSettings, FollowStep, MissionFollower
from uas_sim.params import (
    MAV_PARAM_ERROR_DOES_NOT_EXIST,
    MAV_PARAM_ERROR_READ_ONLY,
    MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE,
    MAV_PARAM_TYPE_REAL32,
    ParamTable,
)

__all__ = [
    "OWNED_MESSAGES",
    "PARAM_LIST_INTERVAL_S",
    "READ_ONLY_MESSAGES",
    "LinkServices",
    "follow_settings",
    "with_unsigned_reads",
]

#: a source's PARAM_REQUEST_LIST is answered at most this often (wall clock)
PARAM_LIST_INTERVAL_S = 1.0
#: requests answered unsigned on a telemetry output (they change nothing)
READ_ONLY_MESSAGES = frozenset(
    {
        "PARAM_REQUEST_LIST",
        "PARAM_REQUEST_READ",
        "MISSION_REQUEST_LIST",
        "MISSION_REQUEST_INT",
        "MISSION_REQUEST",
        "MISSION_ACK",
        "PING",
        "TIMESYNC",
    }
)
_PARAM_MESSAGES = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"})
#: everything :meth:`LinkServices.handle` answers
OWNED_MESSAGES = _PARAM_MESSAGES | MISSION_MESSAGES | {"PING", "TIMESYNC"}
Reply = tuple[str, dict]
#: the counter name of each PARAM_ERROR code (``param_set_<name>``)
_PARAM_ERROR_KINDS = {
    MAV_PARAM_ERROR_DOES_NOT_EXIST: "unknown",
    MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE: "out_of_range",
    MAV_PARAM_ERROR_READ_ONLY: "read_only",
}


def _text(value: object) -> str:
    return (value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)).rstrip("\x00")


@dataclass
class LinkServices:
    """Parameters, mission and link-timing answers of one vehicle."""

    system_id: int
    params: ParamTable
    mission: MissionProtocol
    #: the follower flying the mission, while the mission runs (see :meth:`start_mission`)
    follower: MissionFollower | None = None
    #: refused requests by kind
    rejected: dict[str, int] = field(default_factory=dict)
    _list_wall: dict[Address, float] = field(default_factory=dict)

    def _count(self, kind: str) -> None:
        self.rejected[kind] = self.rejected.get(kind, 0) + 1

    @staticmethod
    def owns(msg: MavMessage) -> bool:
        """Whether :meth:`handle` answers ``msg``."""
        return msg.get_type() in OWNED_MESSAGES

    def handle(self, msg: MavMessage, trusted: bool, source: Address, wall_s: float, t_s: float) -> list[Reply]:
        """The replies to one owned frame (``trusted``: it may write; else only reads are answered)."""
        kind = msg.get_type()
        if not trusted and kind not in READ_ONLY_MESSAGES:
            self._count("unsigned_write_refused")
            return []
        if int(getattr(msg, "target_system", 0)) not in (0, self.system_id):
            return []
        if kind in _PARAM_MESSAGES:
            return self._param(msg, source, wall_s)
        if kind == "PING":
            return self._ping(msg, t_s)
        if kind == "TIMESYNC":
            return self._timesync(msg, t_s)
        version, current = self.mission.version, self.mission.current
        replies = self.mission.handle(msg, wall_s, source)
        if self.follower is not None and self.mission.version != version:
            self.follower = MissionFollower(self.mission.mission) if self.mission.mission.items else None
        elif self.follower is not None and self.mission.current != current:
            self.follower.current = self.mission.current
        return replies

    # ------------------------------------------------------------------ mission flight
    def start_mission(self, first: int | None = None) -> bool:
        """Fly the stored mission from item ``first`` (default: the current item); False if empty."""
        items = self.mission.mission.items
        if not items:
            return False
        if first is not None:
            self.mission.current = min(max(first, 0), len(items) - 1)
        self.follower = MissionFollower(self.mission.mission, self.mission.current)
        return True

    def stop_mission(self) -> None:
        self.follower = None

    def mission_step(self, state: np.ndarray, settings: FollowSettings) -> tuple[FollowStep, list[Reply]]:
        """The follower's input for this slot and the frames that announce progress (MISSION_ITEM_REACHED, MISSION_CURRENT)."""
        assert self.follower is not None
        step = self.follower.step(state, settings)
        replies: list[Reply] = []
        if step.reached is not None:
            self.mission.current = min(self.follower.current, len(self.mission.mission.items) - 1)
            replies = [("MISSION_ITEM_REACHED", {"seq": step.reached}), self.mission.current_message()]
        return step, replies

    # ------------------------------------------------------------------ parameters
    def value_message(self, name: str) -> Reply:
        return "PARAM_VALUE", {
            "param_id": name,
            "param_value": self.params.get(name),
            "param_type": MAV_PARAM_TYPE_REAL32,
            "param_count": len(self.params),
            "param_index": self.params.index(name),
        }

    def _param(self, msg: MavMessage, source: Address, wall_s: float) -> list[Reply]:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            if wall_s - self._list_wall.get(source, -math.inf) < PARAM_LIST_INTERVAL_S:
                self._count("param_list_throttled")
                return []
            self._list_wall[source] = wall_s
            if len(self._list_wall) > 64:  # bounded memory under spoofed sources
                self._list_wall = {source: wall_s}
            return [self.value_message(name) for name in self.params.names]
        pid = _text(msg.param_id)
        if kind == "PARAM_REQUEST_READ":
            if pid in self.params:
                return [self.value_message(pid)]
            index = int(msg.param_index)
            if pid == "" and 0 <= index < len(self.params):
                return [self.value_message(self.params.names[index])]
            self._count("param_read_unknown")
            return [self._param_error(msg, pid, MAV_PARAM_ERROR_DOES_NOT_EXIST)]
        error = self.params.set(pid, float(msg.param_value), int(msg.param_type))
        if error is None:
            return [self.value_message(pid)]
        self._count(f"param_set_{_PARAM_ERROR_KINDS.get(error, 'refused')}")
        return [self._param_error(msg, pid, error)]

    def _param_error(self, msg: MavMessage, pid: str, error: int) -> Reply:
        return "PARAM_ERROR", {
            "target_system": msg.get_srcSystem(),
            "target_component": msg.get_srcComponent(),
            "param_id": pid[:16],
            "param_index": self.params.index(pid) if pid in self.params else -1,
            "error": error,
        }

    # ------------------------------------------------------------------ link timing
    @staticmethod
    def _ping(msg: MavMessage, t_s: float) -> list[Reply]:
        """A PING request (target 0/0) is answered with its time and sequence, addressed to the sender."""
        if int(msg.target_system) != 0 or int(msg.target_component) != 0:
            return []  # a response (to someone's ping), not a request
        return [
            (
                "PING",
                {
                    "time_usec": int(msg.time_usec),
                    "seq": int(msg.seq),
                    "target_system": msg.get_srcSystem(),
                    "target_component": msg.get_srcComponent(),
                },
            )
        ]

    @staticmethod
    def _timesync(msg: MavMessage, t_s: float) -> list[Reply]:
        """A TIMESYNC request (tc1 = 0) is answered with tc1 = the vehicle's time (ns; the simulation
        clock of its time_boot_ms, at least 1 so it reads as a response) and the request's ts1."""
        if int(msg.tc1) != 0:
            return []
        return [("TIMESYNC", {"tc1": max(1, int(round(t_s * 1e9))), "ts1": int(msg.ts1)})]


def follow_settings(get: Callable[[str], float], circle_radius_m: float, circle_speed_mps: float) -> FollowSettings:
    """The follower's settings from the parameter table (cruise capped by MPC_XY_VEL_MAX)."""
    cap = get("MPC_XY_VEL_MAX")
    return FollowSettings(
        cruise_mps=min(get("MPC_XY_CRUISE"), cap),
        max_accel_mps2=get("MPC_ACC_HOR_MAX"),
        acceptance_m=get("NAV_ACC_RAD"),
        circle_radius_m=circle_radius_m,
        circle_speed_mps=min(circle_speed_mps, cap),
    )


def with_unsigned_reads(signing: SigningConfig, dialect: ModuleType) -> SigningConfig:
    """``signing`` whose parser also lets :data:`READ_ONLY_MESSAGES` through unsigned (for a vehicle
    with telemetry outputs: it answers them there, and only there; see the module doc)."""
    ids = frozenset(int(getattr(dialect, f"MAVLINK_MSG_ID_{name}")) for name in READ_ONLY_MESSAGES)
    return replace(signing, unsigned_allowed_ids=signing.unsigned_allowed_ids | ids)
