"""The vehicle's answers to a GCS: commands, parameters, missions and external setpoints.

``VehicleServices.handle(msg, now_s)`` returns the replies as ``(message name, fields)``;
it never raises on odd input (unknown parameters get no reply to a read, non-finite setpoints
are ignored and counted). Commands (COMMAND_LONG / COMMAND_INT) come in through
:meth:`VehicleServices.command` (the vehicle sends the one COMMAND_ACK, :mod:`uas_sim.commands`).

PARAM_SET is checked per parameter (:data:`PARAM_SPECS`: type, bounds, writable) and a refused
one is answered with the common message PARAM_ERROR (DOES_NOT_EXIST, VALUE_OUT_OF_RANGE for a
wrong type, a non-finite or out-of-bounds value, READ_ONLY) and counted in ``rejected``: the
reply never echoes a value that was not applied. Every parameter is read-only: the scenario
fixes them, and the simulation reads none of them back, so accepting a write would claim a
change that does not happen. A field value that does
not convert (:data:`FIELD_VALUE_ERRORS`) is the one exception the vehicle counts per frame
instead of crashing; any other exception out of a handler is a bug and surfaces.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from protocol.mavlink import MavMessage
from uas_sim.commands import CommandRequest
from uas_sim.telemetry import MESSAGE_IDS, STREAM_INTERVALS_S

__all__ = ["FIELD_VALUE_ERRORS", "PARAM_SPECS", "ExternalSetpoint", "ParamSpec", "VehicleServices"]

#: What converting a hostile but well-formed frame's field values may raise (NaN or inf to int,
#: bytes that are not text): the vehicle counts such a frame as unapplicable and drops it.
FIELD_VALUE_ERRORS: tuple[type[Exception], ...] = (ValueError, OverflowError)

MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_PARAM_TYPE_REAL32 = 9
MAV_MISSION_TYPE_MISSION = 0
MAV_PARAM_ERROR_DOES_NOT_EXIST = 1
MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE = 2
MAV_PARAM_ERROR_READ_ONLY = 5
MAV_FRAME_LOCAL_NED = 1
# SET_POSITION_TARGET_LOCAL_NED type_mask: bits 6-8 clear = acceleration used.
_ACCEL_IGNORE_BITS = 0b111 << 6
#: An external acceleration setpoint stays in force this long (simulation seconds).
SETPOINT_TIMEOUT_S = 0.5


@dataclass(frozen=True)
class ParamSpec:
    """One parameter's type (MAV_PARAM_TYPE), bounds and whether PARAM_SET may change it."""

    low: float
    high: float
    writable: bool = False
    param_type: int = MAV_PARAM_TYPE_REAL32


#: The vehicle's parameters: all read-only (see the module doc), with the bounds a write is checked against.
PARAM_SPECS: dict[str, ParamSpec] = {
    "SYSID_THISMAV": ParamSpec(1.0, 255.0),
    "LAWN_ALT_M": ParamSpec(0.0, 1.0e4),
    "LAWN_EH_ETA": ParamSpec(0.0, 1.0),
    "LAWN_DT_S": ParamSpec(1.0e-3, 10.0),
    "LAWN_FAIL_POLICY": ParamSpec(0.0, 1.0),
}


@dataclass(frozen=True)
class ExternalSetpoint:
    """An acceleration setpoint from SET_POSITION_TARGET_LOCAL_NED, in the paper plane."""

    u_mps2: tuple[float, float]
    received_t_s: float


@dataclass
class VehicleServices:
    """Parameter table, stream intervals and external setpoint of one vehicle."""

    system_id: int
    params: dict[str, float]
    reply_message: Callable[[str], tuple[str, dict] | None]
    intervals_s: dict[str, float] = field(default_factory=lambda: dict(STREAM_INTERVALS_S))
    setpoint: ExternalSetpoint | None = None
    rejected_setpoints: int = 0
    #: refused requests by kind (``param_set_<error>``)
    rejected: dict[str, int] = field(default_factory=dict)

    def active_setpoint(self, now_s: float) -> ExternalSetpoint | None:
        """The external setpoint if it is recent enough to fly."""
        if self.setpoint is not None and now_s - self.setpoint.received_t_s <= SETPOINT_TIMEOUT_S:
            return self.setpoint
        return None

    def _for_us(self, msg: MavMessage) -> bool:
        target = getattr(msg, "target_system", 0)
        return target in (0, self.system_id)

    def _param_value(self, name: str) -> tuple[str, dict]:
        names = sorted(self.params)
        return "PARAM_VALUE", {
            "param_id": name,
            "param_value": float(self.params[name]),
            "param_type": MAV_PARAM_TYPE_REAL32,
            "param_count": len(names),
            "param_index": names.index(name),
        }

    def handle(self, msg: MavMessage, now_s: float) -> list[tuple[str, dict]]:
        """Replies to one message (empty for messages this service does not own)."""
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST" and self._for_us(msg):
            return [self._param_value(name) for name in sorted(self.params)]
        if kind == "PARAM_REQUEST_READ" and self._for_us(msg):
            names = sorted(self.params)
            pid = msg.param_id.decode() if isinstance(msg.param_id, bytes) else str(msg.param_id)
            pid = pid.rstrip("\x00")
            if pid in self.params:
                return [self._param_value(pid)]
            if pid == "" and 0 <= msg.param_index < len(names):
                return [self._param_value(names[msg.param_index])]
            return []
        if kind == "PARAM_SET" and self._for_us(msg):
            return [self._param_set(msg)]
        if kind == "MISSION_REQUEST_LIST" and self._for_us(msg):
            return [
                (
                    "MISSION_COUNT",
                    {
                        "target_system": msg.get_srcSystem(),
                        "target_component": msg.get_srcComponent(),
                        "count": 0,
                        "mission_type": getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION),
                    },
                )
            ]
        if kind == "SET_POSITION_TARGET_LOCAL_NED" and self._for_us(msg):
            self._setpoint(msg, now_s)
        return []

    def _param_set(self, msg: MavMessage) -> tuple[str, dict]:
        """Apply a valid write to a writable parameter (PARAM_VALUE), else PARAM_ERROR (counted)."""
        pid = (msg.param_id.decode() if isinstance(msg.param_id, bytes) else str(msg.param_id)).rstrip("\x00")
        spec = PARAM_SPECS.get(pid)
        value = float(msg.param_value)
        if spec is None or pid not in self.params:
            error, reason = MAV_PARAM_ERROR_DOES_NOT_EXIST, "unknown"
        elif int(msg.param_type) != spec.param_type or not (math.isfinite(value) and spec.low <= value <= spec.high):
            error, reason = MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE, "out_of_range"
        elif not spec.writable:
            error, reason = MAV_PARAM_ERROR_READ_ONLY, "read_only"
        else:
            self.params[pid] = value
            return self._param_value(pid)
        key = f"param_set_{reason}"
        self.rejected[key] = self.rejected.get(key, 0) + 1
        names = sorted(self.params)
        return "PARAM_ERROR", {
            "target_system": msg.get_srcSystem(),
            "target_component": msg.get_srcComponent(),
            "param_id": pid[:16],
            "param_index": names.index(pid) if pid in self.params else -1,
            "error": error,
        }

    def _setpoint(self, msg: MavMessage, now_s: float) -> None:
        afx, afy = float(msg.afx), float(msg.afy)
        if msg.type_mask & _ACCEL_IGNORE_BITS or not (math.isfinite(afx) and math.isfinite(afy)):
            self.rejected_setpoints += 1
            return
        # NED acceleration (north, east) -> paper plane (x east, y north).
        self.setpoint = ExternalSetpoint((afy, afx), now_s)

    def command(self, req: CommandRequest) -> tuple[int, list[tuple[str, dict]]]:
        """A non-flight command (COMMAND_LONG or COMMAND_INT): its MAV_RESULT and the messages that
        follow the COMMAND_ACK (a requested message). UNSUPPORTED for a command we do not have."""
        cmd, p1 = req.command, req.param(1)
        if cmd in (MAV_CMD_REQUEST_MESSAGE, MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msg_id = 148 if cmd == MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES else int(p1) if np.isfinite(p1) else -1
            name = MESSAGE_IDS.get(msg_id)
            reply = self.reply_message(name) if name else None
            if reply is None:
                return MAV_RESULT_DENIED, []
            return MAV_RESULT_ACCEPTED, [reply]
        if cmd == MAV_CMD_SET_MESSAGE_INTERVAL:
            name = MESSAGE_IDS.get(int(p1)) if np.isfinite(p1) else None
            interval_us = req.param(2)
            if name is None or name not in self.intervals_s or not math.isfinite(interval_us):
                return MAV_RESULT_DENIED, []
            if interval_us == 0:
                self.intervals_s[name] = STREAM_INTERVALS_S[name]
            elif interval_us < 0:
                self.intervals_s[name] = math.inf
            else:
                self.intervals_s[name] = interval_us / 1e6
            return MAV_RESULT_ACCEPTED, []
        return MAV_RESULT_UNSUPPORTED, []
