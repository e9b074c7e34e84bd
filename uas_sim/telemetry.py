"""Standard MAVLink telemetry of a simulated vehicle, so any MAVLink tool sees a vehicle.

Each function returns ``(message name, fields)`` for :meth:`protocol.mavlink.MavCodec.encode`.
Frames per NOTES 7: paper x is east, y north; LOCAL_POSITION_NED is (north, east, down),
yaw is clockwise from north. Times are simulation time (deterministic in lockstep).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol.frames import GeodeticOrigin, theta_to_yaw_rad
from uas_sim import modes as md
from uas_sim.battery import BatteryState
from uas_sim.modes import (
    MAV_LANDED_STATE_IN_AIR,
    MAV_LANDED_STATE_ON_GROUND,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    MAV_STATE_STANDBY,
)

__all__ = [
    "MAV_LANDED_STATE_IN_AIR",
    "MAV_LANDED_STATE_ON_GROUND",
    "MAV_MODE_FLAG_SAFETY_ARMED",
    "MAV_STATE_ACTIVE",
    "MAV_STATE_CRITICAL",
    "MAV_STATE_STANDBY",
    "MESSAGE_IDS",
    "STREAM_INTERVALS_S",
    "VehicleSnapshot",
    "attitude",
    "autopilot_version",
    "battery_status",
    "extended_sys_state",
    "global_position_int",
    "gps_raw_int",
    "heartbeat",
    "home_position",
    "local_position_ned",
    "statustext",
    "sys_status",
]

# MAVLink enum values used here (common.xml / minimal.xml).
MAV_TYPE_QUADROTOR = 2
#: PX4's custom modes (:mod:`uas_sim.modes`), which MAVSDK, MAVProxy and QGroundControl decode
MAV_AUTOPILOT_PX4 = 12
MAV_BATTERY_FUNCTION_ALL = 1
MAV_BATTERY_TYPE_LIPO = 1
GPS_FIX_TYPE_3D_FIX = 3
#: HEARTBEAT.custom_mode of the failsafe hold and of flight under the base station
CUSTOM_MODE_HOLD = md.LOITER.custom_mode
CUSTOM_MODE_OFFBOARD = md.OFFBOARD.custom_mode

# SYS_STATUS sensor bits: gyro, accel, mag, abs pressure, GPS, angular rate control,
# attitude stabilisation, yaw position, xy position control, motor outputs, battery.
SENSORS_PRESENT = 1 | 2 | 4 | 8 | 32 | 1024 | 2048 | 4096 | 16384 | 32768 | 33554432
MAV_SYS_STATUS_SENSOR_RC_RECEIVER = 65536  # stands for "command link" health in hold
#: Disarmed on the ground, the controllers and motors are off: angular rate control, attitude
#: stabilisation, yaw position, xy position control, motor outputs (present, not enabled).
SENSORS_FLIGHT_CONTROL = 1024 | 2048 | 4096 | 16384 | 32768
MAV_SYS_STATUS_GEOFENCE = 1 << 20  # present and enabled always; unhealthy while in breach
#: MAVSDK's ``is_armable`` is this health bit: set while the vehicle could arm (or stay armed):
#: the BS link (or no BS yet), the fence and the battery are fine
MAV_SYS_STATUS_PREARM_CHECK = 1 << 28
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_CRITICAL = 2
MAV_SEVERITY_INFO = 6

#: Default stream intervals (simulation seconds); SET_MESSAGE_INTERVAL changes them.
STREAM_INTERVALS_S: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "BATTERY_STATUS": 1.0,
    "GPS_RAW_INT": 0.2,
    "EXTENDED_SYS_STATE": 1.0,
    "HOME_POSITION": 5.0,
    "ATTITUDE": 0.1,
    "LOCAL_POSITION_NED": 0.1,
    "GLOBAL_POSITION_INT": 0.1,
}
MESSAGE_IDS: dict[int, str] = {
    0: "HEARTBEAT",
    1: "SYS_STATUS",
    147: "BATTERY_STATUS",
    24: "GPS_RAW_INT",
    245: "EXTENDED_SYS_STATE",
    242: "HOME_POSITION",
    30: "ATTITUDE",
    32: "LOCAL_POSITION_NED",
    33: "GLOBAL_POSITION_INT",
    148: "AUTOPILOT_VERSION",
}

_CELLS = 3
_CELL_FULL_V, _CELL_EMPTY_V = 4.2, 3.3


@dataclass(frozen=True)
class VehicleSnapshot:
    """What telemetry reports at one instant (paper plane, SI units)."""

    t_s: float
    x_m: float
    y_m: float
    altitude_m: float
    heading_rad: float
    ground_velocity_mps: tuple[float, float]
    yaw_rate_rad_s: float
    battery: BatteryState
    command_link_ok: bool
    #: the flight phase (:class:`uas_sim.modes.FlightPhase`): HEARTBEAT's modes and status, landed state
    custom_mode: int = md.OFFBOARD.custom_mode
    base_mode: int = md.ARMED_AUTO_BASE_MODE
    system_status: int = MAV_STATE_ACTIVE
    landed_state: int = MAV_LANDED_STATE_IN_AIR
    geofence_ok: bool = True
    #: vertical speed, up positive (the takeoff climb and the landing descent, :mod:`uas_sim.modes`)
    vertical_speed_mps: float = 0.0

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def time_boot_ms(self) -> int:
        return int(round(self.t_s * 1000.0)) & 0xFFFFFFFF

    @property
    def time_usec(self) -> int:
        return int(round(self.t_s * 1e6))


def _voltage_v(soc: float) -> float:
    return _CELLS * (_CELL_EMPTY_V + (_CELL_FULL_V - _CELL_EMPTY_V) * soc)


def heartbeat(s: VehicleSnapshot) -> tuple[str, dict]:
    """PX4's custom mode and base-mode flags, MAV_STATE STANDBY / ACTIVE / CRITICAL (failsafe)."""
    return "HEARTBEAT", {
        "type": MAV_TYPE_QUADROTOR,
        "autopilot": MAV_AUTOPILOT_PX4,
        "base_mode": s.base_mode,
        "custom_mode": s.custom_mode,
        "system_status": s.system_status,
        "mavlink_version": 3,
    }


def sys_status(s: VehicleSnapshot) -> tuple[str, dict]:
    """Sensors present, enabled (the flight controllers and motors only while armed) and healthy
    (the command link unhealthy in failsafe, the fence in breach, the pre-arm check while either is)."""
    present = SENSORS_PRESENT | MAV_SYS_STATUS_SENSOR_RC_RECEIVER | MAV_SYS_STATUS_GEOFENCE
    present |= MAV_SYS_STATUS_PREARM_CHECK
    health = present if s.command_link_ok else present & ~MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    enabled = present if s.armed else present & ~SENSORS_FLIGHT_CONTROL
    if not s.geofence_ok:
        health &= ~MAV_SYS_STATUS_GEOFENCE
    if not (s.command_link_ok and s.geofence_ok and s.battery.soc > 0.0):
        health &= ~MAV_SYS_STATUS_PREARM_CHECK
    return "SYS_STATUS", {
        "onboard_control_sensors_present": present,
        "onboard_control_sensors_enabled": enabled,
        "onboard_control_sensors_health": health,
        "load": 0,
        "voltage_battery": int(round(_voltage_v(s.battery.soc) * 1000)),
        "current_battery": -1,
        "battery_remaining": int(round(100 * s.battery.soc)),
        "drop_rate_comm": 0,
        "errors_comm": 0,
        "errors_count1": 0,
        "errors_count2": 0,
        "errors_count3": 0,
        "errors_count4": 0,
    }


def statustext(text: str, severity: int = MAV_SEVERITY_WARNING) -> tuple[str, dict]:
    """A one-chunk STATUSTEXT (at most 50 characters)."""
    return "STATUSTEXT", {"severity": severity, "text": text[:50].encode(), "id": 0, "chunk_seq": 0}


def battery_status(s: VehicleSnapshot) -> tuple[str, dict]:
    cell_mv = int(round(_voltage_v(s.battery.soc) / _CELLS * 1000))
    return "BATTERY_STATUS", {
        "id": 0,
        "battery_function": MAV_BATTERY_FUNCTION_ALL,
        "type": MAV_BATTERY_TYPE_LIPO,
        "temperature": 32767,
        "voltages": [cell_mv] * _CELLS + [65535] * 7,
        "current_battery": -1,
        "current_consumed": -1,
        "energy_consumed": int(round((s.battery.consumed_j - s.battery.harvested_j) / 100.0)),
        "battery_remaining": int(round(100 * s.battery.soc)),
    }


def attitude(s: VehicleSnapshot) -> tuple[str, dict]:
    return "ATTITUDE", {
        "time_boot_ms": s.time_boot_ms,
        "roll": 0.0,
        "pitch": 0.0,
        "yaw": theta_to_yaw_rad(s.heading_rad),
        "rollspeed": 0.0,
        "pitchspeed": 0.0,
        "yawspeed": -s.yaw_rate_rad_s,
    }


def local_position_ned(s: VehicleSnapshot) -> tuple[str, dict]:
    vx, vy = s.ground_velocity_mps
    return "LOCAL_POSITION_NED", {
        "time_boot_ms": s.time_boot_ms,
        "x": s.y_m,
        "y": s.x_m,
        "z": -s.altitude_m,
        "vx": vy,
        "vy": vx,
        "vz": -s.vertical_speed_mps,  # NED: down positive
    }


def _course_cdeg(s: VehicleSnapshot) -> int:
    vx, vy = s.ground_velocity_mps
    return int(round(math.degrees(math.atan2(vx, vy)) * 100)) % 36000


def global_position_int(s: VehicleSnapshot, origin: GeodeticOrigin) -> tuple[str, dict]:
    lat, lon, alt = origin.to_geodetic(s.x_m, s.y_m, s.altitude_m)
    vx, vy = s.ground_velocity_mps
    hdg = int(round(math.degrees(theta_to_yaw_rad(s.heading_rad)) * 100)) % 36000
    return "GLOBAL_POSITION_INT", {
        "time_boot_ms": s.time_boot_ms,
        "lat": int(round(lat * 1e7)),
        "lon": int(round(lon * 1e7)),
        "alt": int(round(alt * 1000)),
        "relative_alt": int(round(s.altitude_m * 1000)),
        "vx": int(round(vy * 100)),
        "vy": int(round(vx * 100)),
        "vz": int(round(-s.vertical_speed_mps * 100)),  # cm/s, down positive
        "hdg": hdg,
    }


def gps_raw_int(s: VehicleSnapshot, origin: GeodeticOrigin) -> tuple[str, dict]:
    lat, lon, alt = origin.to_geodetic(s.x_m, s.y_m, s.altitude_m)
    speed = float(np.hypot(*s.ground_velocity_mps))
    return "GPS_RAW_INT", {
        "time_usec": s.time_usec,
        "fix_type": GPS_FIX_TYPE_3D_FIX,
        "lat": int(round(lat * 1e7)),
        "lon": int(round(lon * 1e7)),
        "alt": int(round(alt * 1000)),
        "eph": 80,
        "epv": 120,
        "vel": int(round(speed * 100)),
        "cog": _course_cdeg(s),
        "satellites_visible": 14,
    }


def home_position(origin: GeodeticOrigin, start_m: tuple[float, float]) -> tuple[str, dict]:
    lat, lon, alt = origin.to_geodetic(start_m[0], start_m[1], 0.0)
    return "HOME_POSITION", {
        "latitude": int(round(lat * 1e7)),
        "longitude": int(round(lon * 1e7)),
        "altitude": int(round(alt * 1000)),
        "x": start_m[1],
        "y": start_m[0],
        "z": 0.0,
        "q": [1.0, 0.0, 0.0, 0.0],
        "approach_x": 0.0,
        "approach_y": 0.0,
        "approach_z": 0.0,
    }


def extended_sys_state(landed_state: int = MAV_LANDED_STATE_IN_AIR) -> tuple[str, dict]:
    """MAV_LANDED_STATE: ON_GROUND, TAKEOFF, IN_AIR or LANDING (:mod:`uas_sim.modes`)."""
    return "EXTENDED_SYS_STATE", {"vtol_state": 0, "landed_state": landed_state}


def autopilot_version(system_id: int, version: tuple[int, int, int]) -> tuple[str, dict]:
    # MAVLINK2 | PARAM_FLOAT | SET_POSITION_TARGET_LOCAL_NED | COMMAND_INT | MISSION_INT
    caps = 8192 | 2 | 128 | 256 | 4
    major, minor, patch = version
    sw = (major << 24) | (minor << 16) | (patch << 8) | 255  # FIRMWARE_VERSION_TYPE_OFFICIAL
    return "AUTOPILOT_VERSION", {
        "capabilities": caps,
        "flight_sw_version": sw,
        "middleware_sw_version": sw,
        "os_sw_version": 0,
        "board_version": 0,
        "flight_custom_version": [0] * 8,
        "middleware_custom_version": [0] * 8,
        "os_custom_version": [0] * 8,
        "vendor_id": 0,
        "product_id": 0,
        "uid": 0x4C41574E00000000 | system_id,
    }
