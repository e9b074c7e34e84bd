"""The vehicle's answers to a GCS: non-flight commands, stream intervals and external setpoints.

``VehicleServices.handle(msg, now_s)`` returns the replies as ``(message name, fields)``;
it never raises on odd input (non-finite setpoints are ignored and counted). Commands
(COMMAND_LONG / COMMAND_INT) come in through :meth:`VehicleServices.command` (the vehicle sends
the one COMMAND_ACK, :mod:`uas_sim.commands`). Parameters, missions, PING and TIMESYNC are
:mod:`uas_sim.link_services`'. A field value that does not convert (:data:`FIELD_VALUE_ERRORS`) is the one exception the vehicle counts per frame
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

__all__ = ["FIELD_VALUE_ERRORS", "ExternalSetpoint", "VehicleServices"]

#: What converting a hostile but well-formed frame's field values may raise (NaN or inf to int,
#: bytes that are not text): the vehicle counts such a frame as unapplicable and drops it.
FIELD_VALUE_ERRORS: tuple[type[Exception], ...] = (ValueError, OverflowError)

MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_FRAME_LOCAL_NED = 1
# SET_POSITION_TARGET_LOCAL_NED type_mask: bits 6-8 clear = acceleration used.
_ACCEL_IGNORE_BITS = 0b111 << 6
#: An external acceleration setpoint stays in force this long (simulation seconds).
SETPOINT_TIMEOUT_S = 0.5


@dataclass(frozen=True)
class ExternalSetpoint:
    """An acceleration setpoint from SET_POSITION_TARGET_LOCAL_NED, in the paper plane."""

    u_mps2: tuple[float, float]
    received_t_s: float


@dataclass
class VehicleServices:
    """Stream intervals and external setpoint of one vehicle."""

    system_id: int
    reply_message: Callable[[str], tuple[str, dict] | None]
    intervals_s: dict[str, float] = field(default_factory=lambda: dict(STREAM_INTERVALS_S))
    setpoint: ExternalSetpoint | None = None
    rejected_setpoints: int = 0
    #: refused requests by kind
    rejected: dict[str, int] = field(default_factory=dict)

    def active_setpoint(self, now_s: float) -> ExternalSetpoint | None:
        """The external setpoint if it is recent enough to fly."""
        if self.setpoint is not None and now_s - self.setpoint.received_t_s <= SETPOINT_TIMEOUT_S:
            return self.setpoint
        return None

    def _for_us(self, msg: MavMessage) -> bool:
        target = getattr(msg, "target_system", 0)
        return target in (0, self.system_id)

    def handle(self, msg: MavMessage, now_s: float) -> list[tuple[str, dict]]:
        """Replies to one message (empty for messages this service does not own)."""
        kind = msg.get_type()
        if kind == "SET_POSITION_TARGET_LOCAL_NED" and self._for_us(msg):
            self._setpoint(msg, now_s)
        return []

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
