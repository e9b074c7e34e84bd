"""Typed values of this project's MAVLink messages, and their conversion to and from pymavlink.

:class:`SlotCommand` is LAWN_SLOT_COMMAND (BS -> UAS over the modelled radio link),
:class:`LinkReport` is LAWN_LINK_REPORT (UAS -> BS). The side-channel transmit
configuration is in :mod:`protocol.mavlink.txconfig`. Values are carried as float32 on
the wire, so a decoded value equals the sent one to float32 rounding (relative 2**-24).
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.mavlink.received import MavMessage

__all__ = [
    "END_OF_RUN",
    "END_OF_RUN_ACK",
    "END_REASONS",
    "END_REASON_NAMES",
    "END_REASON_STOPPED",
    "GCS_COMPONENT_ID",
    "GCS_SYSTEM_ID",
    "LINK_FLAG_DECODED",
    "LINK_FLAG_HOLDING",
    "LINK_FLAG_TX_CONFIG_MISSING",
    "LINK_REPORT",
    "MAV_COMP_ID_AUTOPILOT1",
    "SLOT_COMMAND",
    "TX_BEAM",
    "TX_CONFIG",
    "LinkReport",
    "SlotCommand",
]

SLOT_COMMAND = "LAWN_SLOT_COMMAND"
TX_CONFIG = "LAWN_TX_CONFIG"
TX_BEAM = "LAWN_TX_BEAM"
LINK_REPORT = "LAWN_LINK_REPORT"
END_OF_RUN = "LAWN_END_OF_RUN"
END_OF_RUN_ACK = "LAWN_END_OF_RUN_ACK"
#: LAWN_END_REASON of each station end reason (``StationResult.end_reason``); anything else is STOPPED.
END_REASONS: dict[str, int] = {"all arrived": 1, "all arrived or lost": 1, "duration reached": 2, "stopped": 3}
END_REASON_STOPPED = 3
#: The text of each LAWN_END_REASON value (the vehicle logs it).
END_REASON_NAMES: dict[int, str] = {1: "all arrived", 2: "duration reached", 3: "stopped"}
# Values of the XML's LAWN_LINK_FLAGS (tests check them against the generated dialect).
LINK_FLAG_DECODED = 1
LINK_FLAG_HOLDING = 2
LINK_FLAG_TX_CONFIG_MISSING = 4
MAV_COMP_ID_AUTOPILOT1 = 1
#: The base station's MAVLink system id: the GCS sends as it, the vehicles know their GCS by it.
GCS_SYSTEM_ID = 255
#: The base station's component id (MAV_COMP_ID_MISSIONPLANNER).
GCS_COMPONENT_ID = 190


@dataclass(frozen=True)
class SlotCommand:
    """The BS's command for one UAS in one slot (paper plane: u1 east, u2 north)."""

    target_system: int
    slot: int
    time_usec: int
    u1_mps2: float
    u2_mps2: float
    alpha: float
    rate_bits_per_use: float
    target_eps: float
    blocklength: int
    target_component: int = MAV_COMP_ID_AUTOPILOT1

    def fields(self) -> dict[str, int | float]:
        """Keyword arguments of the generated LAWN_SLOT_COMMAND message class."""
        return {
            "target_system": self.target_system,
            "target_component": self.target_component,
            "slot": self.slot,
            "time_usec": self.time_usec,
            "u1": self.u1_mps2,
            "u2": self.u2_mps2,
            "alpha": self.alpha,
            "rate": self.rate_bits_per_use,
            "target_eps": self.target_eps,
            "blocklength": self.blocklength,
        }

    @classmethod
    def from_message(cls, msg: MavMessage) -> SlotCommand:
        """From a decoded LAWN_SLOT_COMMAND."""
        return cls(
            target_system=int(msg.target_system),
            slot=int(msg.slot),
            time_usec=int(msg.time_usec),
            u1_mps2=float(msg.u1),
            u2_mps2=float(msg.u2),
            alpha=float(msg.alpha),
            rate_bits_per_use=float(msg.rate),
            target_eps=float(msg.target_eps),
            blocklength=int(msg.blocklength),
            target_component=int(msg.target_component),
        )


@dataclass(frozen=True)
class LinkReport:
    """A UAS's report of one slot: the link draw and its energy state."""

    slot: int
    time_usec: int
    command_slot: int
    decoded: bool
    sinr: float
    eps: float
    harvested_power_w: float
    harvested_energy_j: float
    battery_energy_j: float
    battery_soc: float
    holding: bool = False
    tx_config_missing: bool = False

    @property
    def flags(self) -> int:
        return (
            (LINK_FLAG_DECODED if self.decoded else 0)
            | (LINK_FLAG_HOLDING if self.holding else 0)
            | (LINK_FLAG_TX_CONFIG_MISSING if self.tx_config_missing else 0)
        )

    def fields(self) -> dict[str, int | float]:
        """Keyword arguments of the generated LAWN_LINK_REPORT message class."""
        return {
            "slot": self.slot,
            "time_usec": self.time_usec,
            "command_slot": self.command_slot,
            "sinr": self.sinr,
            "eps": self.eps,
            "harvested_power_w": self.harvested_power_w,
            "harvested_energy_j": self.harvested_energy_j,
            "battery_energy_j": self.battery_energy_j,
            "battery_soc": self.battery_soc,
            "flags": self.flags,
        }

    @classmethod
    def from_message(cls, msg: MavMessage) -> LinkReport:
        """From a decoded LAWN_LINK_REPORT."""
        flags = int(msg.flags)
        return cls(
            slot=int(msg.slot),
            time_usec=int(msg.time_usec),
            command_slot=int(msg.command_slot),
            decoded=bool(flags & LINK_FLAG_DECODED),
            sinr=float(msg.sinr),
            eps=float(msg.eps),
            harvested_power_w=float(msg.harvested_power_w),
            harvested_energy_j=float(msg.harvested_energy_j),
            battery_energy_j=float(msg.battery_energy_j),
            battery_soc=float(msg.battery_soc),
            holding=bool(flags & LINK_FLAG_HOLDING),
            tx_config_missing=bool(flags & LINK_FLAG_TX_CONFIG_MISSING),
        )
