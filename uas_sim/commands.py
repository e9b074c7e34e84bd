"""COMMAND_LONG and COMMAND_INT as one request, and the flight commands' decisions.

A COMMAND_INT is the same request as a COMMAND_LONG (MAVLink's command protocol): its ``x`` and
``y`` are latitude and longitude in 1e-7 degrees (param5/param6 of the long form) and ``z`` is
param7. Every request gets exactly one COMMAND_ACK addressed to the requester's system and
component (:func:`command_ack`): ACCEPTED, DENIED (a command that makes no sense in this phase,
e.g. takeoff while disarmed), or UNSUPPORTED (a command this vehicle does not implement); never
silence.

The flight commands (:data:`FLIGHT_COMMANDS`) change the :class:`uas_sim.modes.FlightPhase`
through :func:`decide_flight_command`; the vehicle flies what the new mode says.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.frames import GeodeticOrigin
from protocol.mavlink import MavMessage
from protocol.scenario import Airspace
from uas_sim import modes as md

__all__ = [
    "FLIGHT_COMMANDS",
    "CommandOutcome",
    "CommandRequest",
    "command_ack",
    "decide_flight_command",
]

MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_DO_REPOSITION = 192
MAV_CMD_DO_PAUSE_CONTINUE = 193
MAV_CMD_MISSION_START = 300
MAV_CMD_COMPONENT_ARM_DISARM = 400
#: PX4's magic param2 of COMPONENT_ARM_DISARM: force (disarm in the air lands at once here)
FORCE_MAGIC = 21196.0
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1

FLIGHT_COMMANDS = frozenset(
    {
        MAV_CMD_NAV_LOITER_UNLIM,
        MAV_CMD_NAV_RETURN_TO_LAUNCH,
        MAV_CMD_NAV_LAND,
        MAV_CMD_NAV_TAKEOFF,
        MAV_CMD_DO_SET_MODE,
        MAV_CMD_DO_REPOSITION,
        MAV_CMD_DO_PAUSE_CONTINUE,
        MAV_CMD_MISSION_START,
        MAV_CMD_COMPONENT_ARM_DISARM,
    }
)
#: STATUSTEXT names of the commands (rejections are announced)
COMMAND_NAMES = {
    MAV_CMD_NAV_LOITER_UNLIM: "LOITER_UNLIM",
    MAV_CMD_NAV_RETURN_TO_LAUNCH: "RTL",
    MAV_CMD_NAV_LAND: "LAND",
    MAV_CMD_NAV_TAKEOFF: "TAKEOFF",
    MAV_CMD_DO_SET_MODE: "SET_MODE",
    MAV_CMD_DO_REPOSITION: "REPOSITION",
    MAV_CMD_DO_PAUSE_CONTINUE: "PAUSE_CONTINUE",
    MAV_CMD_MISSION_START: "MISSION_START",
    MAV_CMD_COMPONENT_ARM_DISARM: "ARM_DISARM",
}


@dataclass(frozen=True)
class CommandRequest:
    """One command from COMMAND_LONG or COMMAND_INT, with the requester's ids."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    source_system: int
    source_component: int
    is_int: bool = False

    @classmethod
    def from_message(cls, msg: MavMessage) -> CommandRequest:
        """Read either form; COMMAND_INT's x/y (1e-7 deg) become param5/param6 in degrees."""
        head = (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4))
        if msg.get_type() == "COMMAND_INT":
            tail = (int(msg.x) / 1e7, int(msg.y) / 1e7, float(msg.z))
            is_int = True
        else:
            tail = (float(msg.param5), float(msg.param6), float(msg.param7))
            is_int = False
        return cls(int(msg.command), (*head, *tail), int(msg.get_srcSystem()), int(msg.get_srcComponent()), is_int)

    def param(self, n: int) -> float:
        """param1..param7."""
        return self.params[n - 1]

    @property
    def name(self) -> str:
        return COMMAND_NAMES.get(self.command, str(self.command))


def command_ack(req: CommandRequest, result: int) -> tuple[str, dict]:
    """The one COMMAND_ACK of ``req``, addressed to its sender's system and component."""
    return "COMMAND_ACK", {
        "command": req.command,
        "result": result,
        "progress": 0,
        "result_param2": 0,
        "target_system": req.source_system,
        "target_component": req.source_component,
    }


@dataclass(frozen=True)
class CommandOutcome:
    """A flight command's MAV_RESULT and, for DO_REPOSITION, the plane point to hold at."""

    result: int
    reposition_m: tuple[float, float] | None = None


def decide_flight_command(
    req: CommandRequest,
    phase: md.FlightPhase,
    origin: GeodeticOrigin,
    airspace: Airspace,
    can_offboard: bool,
    can_mission: bool,
) -> CommandOutcome:
    """Apply one flight command to ``phase``: ACCEPTED, DENIED where it makes no sense now (a
    reposition outside the airspace, a takeoff while disarmed), or UNSUPPORTED (a mode or option we
    do not have)."""
    cmd, p = req.command, req.param
    if cmd == MAV_CMD_COMPONENT_ARM_DISARM:
        if p(1) == 1.0:
            return CommandOutcome(phase.arm())
        if p(1) == 0.0:
            return CommandOutcome(phase.disarm(force=p(2) == FORCE_MAGIC))
        return CommandOutcome(md.MAV_RESULT_DENIED)
    if cmd == MAV_CMD_NAV_TAKEOFF:
        alt = p(7)
        return CommandOutcome(phase.takeoff(alt if math.isfinite(alt) and alt > 0 else None))
    if cmd == MAV_CMD_NAV_LAND:
        return CommandOutcome(phase.request_mode(md.LAND))
    if cmd == MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return CommandOutcome(phase.request_mode(md.RTL))
    if cmd == MAV_CMD_NAV_LOITER_UNLIM or (cmd == MAV_CMD_DO_PAUSE_CONTINUE and p(1) == 0.0):
        return CommandOutcome(phase.request_mode(md.LOITER))
    if cmd == MAV_CMD_DO_PAUSE_CONTINUE:  # continue: the mission, if there is one
        return CommandOutcome(phase.request_mode(md.MISSION, can_mission=can_mission))
    if cmd == MAV_CMD_MISSION_START:
        return CommandOutcome(phase.request_mode(md.MISSION, can_mission=can_mission))
    if cmd == MAV_CMD_DO_SET_MODE:
        if not math.isfinite(p(1)) or not int(p(1)) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return CommandOutcome(md.MAV_RESULT_UNSUPPORTED)  # only PX4 custom modes
        mode = md.mode_from_custom(int(p(2)) if math.isfinite(p(2)) else -1, int(p(3)) if math.isfinite(p(3)) else -1)
        if mode is None:
            return CommandOutcome(md.MAV_RESULT_UNSUPPORTED)
        return CommandOutcome(phase.request_mode(mode, can_offboard, can_mission))
    if cmd == MAV_CMD_DO_REPOSITION:
        lat, lon = p(5), p(6)
        if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180) or not phase.airborne:
            return CommandOutcome(md.MAV_RESULT_DENIED)
        x, y, _ = origin.to_plane(lat, lon, 0.0)
        if not airspace.contains(x, y):
            return CommandOutcome(md.MAV_RESULT_DENIED)
        result = phase.request_mode(md.LOITER)
        return CommandOutcome(result, (x, y) if result == md.MAV_RESULT_ACCEPTED else None)
    return CommandOutcome(md.MAV_RESULT_UNSUPPORTED)
