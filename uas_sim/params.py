"""The vehicle's parameter table: PX4-style names, bounds, units, validated writes.

Names follow PX4 (the vehicle speaks PX4's mode encoding): ``COM_DL_LOSS_T`` (GCS link-loss
time), ``NAV_DLL_ACT`` (what link loss does), ``NAV_ACC_RAD`` (waypoint acceptance radius),
``MPC_XY_CRUISE`` / ``MPC_XY_VEL_MAX`` / ``MPC_ACC_HOR_MAX`` (the vehicle's own guidance: cruise
speed, speed cap, acceleration cap), ``MAV_SYS_ID``; what PX4 has no name for carries the
project's ``LAWN_`` prefix (``LAWN_FENCE``, the stream rates ``LAWN_SR_*`` in Hz, the
scenario's read-only link and airframe facts). Every name is at most 16 characters (PARAM_VALUE's
``param_id``) and every value is a REAL32 on the wire (integers and enumerations too, as
ArduPilot sends them), so no tool has to guess an integer encoding.

Defaults come from the scenario and the vehicle's command line (:func:`vehicle_param_specs`);
a default outside its own bounds is a user error. A write (:meth:`ParamTable.set`) is checked
against type, bounds, whole-number and enumeration rules and whether the parameter is writable;
a refused write changes nothing and says why (a MAV_PARAM_ERROR code), an accepted one calls
the table's ``on_change`` so the vehicle applies it at once.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from protocol.scenario import Scenario
from uas_sim.errors import UasSimUserError

__all__ = [
    "FAILSAFE_ACTION_CODES",
    "FENCE_CODES",
    "MAV_PARAM_ERROR_DOES_NOT_EXIST",
    "MAV_PARAM_ERROR_READ_ONLY",
    "MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE",
    "MAV_PARAM_TYPE_REAL32",
    "STREAM_PARAMS",
    "ParamSpec",
    "ParamTable",
    "vehicle_param_specs",
]

MAV_PARAM_TYPE_REAL32 = 9
MAV_PARAM_ERROR_DOES_NOT_EXIST = 1
MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE = 2
MAV_PARAM_ERROR_READ_ONLY = 5
#: PX4's NAV_DLL_ACT values of the vehicle's failsafe actions (1 Hold, 2 Return, 3 Land).
FAILSAFE_ACTION_CODES: dict[str, int] = {"hold": 1, "rtl": 2, "land": 3}
#: LAWN_FENCE values of the geofence types (:data:`uas_sim.geofence.FENCE_TYPES`).
FENCE_CODES: dict[str, int] = {"off": 0, "nfz": 1, "all": 2}
#: The stream-rate parameter of each telemetry stream (rate in Hz; 0: not streamed).
STREAM_PARAMS: dict[str, str] = {
    "HEARTBEAT": "LAWN_SR_HB",
    "SYS_STATUS": "LAWN_SR_SYS",
    "BATTERY_STATUS": "LAWN_SR_BATT",
    "GPS_RAW_INT": "LAWN_SR_GPS",
    "EXTENDED_SYS_STATE": "LAWN_SR_EXTSTATE",
    "HOME_POSITION": "LAWN_SR_HOME",
    "ATTITUDE": "LAWN_SR_ATT",
    "LOCAL_POSITION_NED": "LAWN_SR_LPOS",
    "GLOBAL_POSITION_INT": "LAWN_SR_GPOS",
}


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its default, bounds, unit, rules and a one-line description."""

    name: str
    default: float
    low: float
    high: float
    units: str
    description: str
    writable: bool = True
    #: only whole numbers
    integer: bool = False
    #: the allowed values of an enumeration (empty: any value in [low, high])
    choices: tuple[float, ...] = ()
    param_type: int = MAV_PARAM_TYPE_REAL32

    def error(self, value: float, param_type: int) -> int | None:
        """The MAV_PARAM_ERROR code a write of ``value`` gets (None: acceptable)."""
        if param_type != self.param_type or not math.isfinite(value) or not self.low <= value <= self.high:
            return MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
        if (self.integer and value != round(value)) or (self.choices and value not in self.choices):
            return MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
        if not self.writable:
            return MAV_PARAM_ERROR_READ_ONLY
        return None


class ParamTable:
    """Values of a fixed set of parameters, in name order (the PARAM_VALUE index)."""

    def __init__(
        self,
        specs: Sequence[ParamSpec],
        on_change: Callable[[str, float], None] | None = None,
        live: Mapping[str, Callable[[], float]] | None = None,
    ) -> None:
        self.specs = {s.name: s for s in sorted(specs, key=lambda s: s.name)}
        if len(self.specs) != len(specs):
            raise ValueError("duplicate parameter names")
        for s in specs:
            if len(s.name) > 16:
                raise ValueError(f"parameter name {s.name!r} is longer than 16 characters")
            if not (s.low <= s.default <= s.high):
                raise UasSimUserError(f"{s.name} = {s.default:g} is outside its bounds [{s.low:g}, {s.high:g}]")
        self.names = tuple(self.specs)
        self._index = {name: i for i, name in enumerate(self.names)}
        self._values = {s.name: float(s.default) for s in specs}
        self._on_change = on_change
        #: parameters whose value is read from the vehicle's state (stream intervals changed by commands)
        self._live = dict(live or {})

    def __contains__(self, name: object) -> bool:
        return name in self.specs

    def __len__(self) -> int:
        return len(self.names)

    def get(self, name: str) -> float:
        """The current value (KeyError for an unknown name)."""
        live = self._live.get(name)
        return float(live()) if live is not None else self._values[name]

    def index(self, name: str) -> int:
        return self._index[name]

    def set(self, name: str, value: float, param_type: int = MAV_PARAM_TYPE_REAL32) -> int | None:
        """Write ``value`` if valid; the MAV_PARAM_ERROR code of a refusal (nothing changed) or None."""
        spec = self.specs.get(name)
        if spec is None:
            return MAV_PARAM_ERROR_DOES_NOT_EXIST
        error = spec.error(float(value), int(param_type))
        if error is not None:
            return error
        self._values[name] = float(value)
        if self._on_change is not None:
            self._on_change(name, float(value))
        return None


def vehicle_param_specs(
    scenario: Scenario,
    uas_id: int,
    *,
    failsafe_s: float,
    failsafe_action: str,
    fence: str,
    hold_accel_mps2: float,
    stream_intervals_s: Mapping[str, float],
) -> list[ParamSpec]:
    """The parameter table of vehicle ``uas_id``, its defaults from the scenario and the command line.

    Bounds: the link-loss time 0.1..300 s (PX4 allows 5..300 s; the paper's links are 10 Hz);
    speeds within the scenario's speed envelope (a setting never asks the airframe for more);
    accelerations up to the largest disc inside the scenario's actuator box (what the vehicle's
    own guidance may ask without the box clip changing the direction); stream rates 0..1/dt
    (telemetry leaves once a slot at most).
    """
    c, st = scenario.control, scenario.stream
    uas = scenario.uas_by_id(uas_id)
    a_box = min(abs(c.u_min_mps2[0]), abs(c.u_max_mps2[0]), abs(c.u_min_mps2[1]), abs(c.u_max_mps2[1]))
    slot_hz = 1.0 / c.dt_s
    specs = [
        ParamSpec("MAV_SYS_ID", float(uas_id), 1, 255, "", "MAVLink system id (= the scenario's UAS id)", False, True),
        ParamSpec("COM_DL_LOSS_T", failsafe_s, 0.1, 300.0, "s", "GCS link-loss time before the failsafe action"),
        ParamSpec(
            "NAV_DLL_ACT",
            float(FAILSAFE_ACTION_CODES[failsafe_action]),
            1,
            3,
            "",
            "link-loss action: 1 hold, 2 return (rtl), 3 land",
            integer=True,
            choices=tuple(float(v) for v in FAILSAFE_ACTION_CODES.values()),
        ),
        ParamSpec(
            "LAWN_FENCE",
            float(FENCE_CODES[fence]),
            0,
            2,
            "",
            "geofence keeps: 0 nothing, 1 the NFZs, 2 the NFZs and the airspace edge",
            integer=True,
        ),
        ParamSpec(
            "NAV_ACC_RAD",
            st.arrival_radius_m,
            0.1,
            1000.0,
            "m",
            "waypoint acceptance radius (a mission item's own radius, param2, wins)",
        ),
        ParamSpec(
            "MPC_XY_CRUISE",
            st.cruise_speed_mps,
            min(c.min_speed_mps, st.cruise_speed_mps),
            max(c.max_speed_mps, st.cruise_speed_mps),
            "m/s",
            "cruise speed of the vehicle's own guidance (missions, return)",
        ),
        ParamSpec(
            "MPC_XY_VEL_MAX",
            c.max_speed_mps,
            c.min_speed_mps,
            c.max_speed_mps,
            "m/s",
            "speed cap of the vehicle's own guidance",
        ),
        ParamSpec(
            "MPC_ACC_HOR_MAX",
            hold_accel_mps2,
            0.05,
            a_box,
            "m/s^2",
            "acceleration cap of the vehicle's own guidance (hold, return, missions)",
        ),
        ParamSpec("LAWN_ALT_M", uas.altitude_m, 0.0, 1.0e4, "m", "flight altitude (scenario)", False),
        ParamSpec("LAWN_EH_ETA", uas.eh_efficiency, 0.0, 1.0, "", "energy-harvesting efficiency (scenario)", False),
        ParamSpec("LAWN_DT_S", c.dt_s, 1.0e-3, 10.0, "s", "slot length (scenario)", False),
        ParamSpec(
            "LAWN_FAIL_POLICY",
            0.0 if scenario.link.decode_failure_policy == "hold" else 1.0,
            0,
            1,
            "",
            "on a failed decode: 0 keep the last input, 1 zero input (scenario)",
            False,
            True,
        ),
    ]
    for stream, name in STREAM_PARAMS.items():
        interval = stream_intervals_s[stream]
        rate = 0.0 if not math.isfinite(interval) else min(slot_hz, 1.0 / interval)
        specs.append(ParamSpec(name, rate, 0.0, slot_hz, "Hz", f"{stream} stream rate (0: off)"))
    return specs
