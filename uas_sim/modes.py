"""Flight phases of a vehicle, as ground stations name them: PX4's custom-mode encoding.

A vehicle reports ``autopilot = MAV_AUTOPILOT_PX4`` and PX4's ``custom_mode`` (main mode in
bits 16-23, sub-mode in bits 24-31, ``px4_custom_mode.h``), which MAVSDK, MAVProxy (pymavlink's
``interpret_px4_mode``) and QGroundControl decode natively; ``base_mode`` carries the flags PX4
sets (custom mode enabled, auto/guided/stabilise for these modes, safety-armed when armed).

The phases and what each mode means here (:data:`MODES`):

=================  =======================================  ========================  ===========
mode               phase                                    landed state              armed
=================  =======================================  ========================  ===========
``AUTO.LOITER``    standby on the ground (disarmed) / hold  ON_GROUND / IN_AIR        no / yes
``AUTO.TAKEOFF``   climbing to the takeoff altitude         TAKEOFF                   yes
``OFFBOARD``       flown by the base station (slot commands) IN_AIR                   yes
                   or an operator's acceleration setpoints
``AUTO.MISSION``   flying the stored mission (no BS)        IN_AIR                    yes
``AUTO.RTL``       returning to the start, then landing     IN_AIR                    yes
``AUTO.LAND``      descending in place                      LANDING                   yes
=================  =======================================  ========================  ===========

Touching down disarms (PX4's auto-disarm) and returns to ``AUTO.LOITER`` on the ground.
``system_status`` is STANDBY when disarmed, CRITICAL only during a real failsafe (the base
station's link lost: :meth:`FlightPhase.enter_failsafe`), ACTIVE otherwise.

:class:`FlightPhase` is the state machine alone (no I/O): requests return a MAV_RESULT and the
STATUSTEXT lines to announce, the vehicle loop flies what the mode says.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = [
    "ARMED_AUTO_BASE_MODE",
    "CLIMB_RATE_MPS",
    "DESCENT_RATE_MPS",
    "MAV_LANDED_STATE_IN_AIR",
    "MAV_LANDED_STATE_LANDING",
    "MAV_LANDED_STATE_ON_GROUND",
    "MAV_LANDED_STATE_TAKEOFF",
    "MAV_RESULT_ACCEPTED",
    "MAV_RESULT_DENIED",
    "MAV_RESULT_TEMPORARILY_REJECTED",
    "MAV_RESULT_UNSUPPORTED",
    "MODES",
    "FlightMode",
    "FlightPhase",
    "mode_from_custom",
]

PX4_MAIN_AUTO = 4
PX4_MAIN_OFFBOARD = 6
PX4_SUB_READY, PX4_SUB_TAKEOFF, PX4_SUB_LOITER, PX4_SUB_MISSION, PX4_SUB_RTL, PX4_SUB_LAND = 1, 2, 3, 4, 5, 6

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_SAFETY_ARMED = 128
#: base_mode of an armed vehicle in any of these modes (as PX4 sets it for its auto and offboard modes)
ARMED_AUTO_BASE_MODE = (
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    | MAV_MODE_FLAG_AUTO_ENABLED
    | MAV_MODE_FLAG_GUIDED_ENABLED
    | MAV_MODE_FLAG_STABILIZE_ENABLED
    | MAV_MODE_FLAG_SAFETY_ARMED
)
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
MAV_STATE_CRITICAL = 5
MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2
MAV_LANDED_STATE_TAKEOFF = 3
MAV_LANDED_STATE_LANDING = 4
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3

#: Vertical speeds of the (telemetry-only) climb and descent: PX4's MPC_Z_VEL_MAX_UP and a
#: landing speed between its MPC_LAND_SPEED and MPC_Z_VEL_MAX_DN. The plane stays 2-D: a takeoff
#: climbs and a landing descends in place.
CLIMB_RATE_MPS = 3.0
DESCENT_RATE_MPS = 2.0


@dataclass(frozen=True)
class FlightMode:
    """One mode: its name (PX4's, as QGroundControl shows it) and its PX4 main and sub-mode."""

    name: str
    main_mode: int
    sub_mode: int = 0

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode: main mode in bits 16-23, sub-mode in bits 24-31."""
        return (self.main_mode << 16) | (self.sub_mode << 24)


MODES: dict[str, FlightMode] = {
    m.name: m
    for m in (
        FlightMode("AUTO.LOITER", PX4_MAIN_AUTO, PX4_SUB_LOITER),
        FlightMode("AUTO.TAKEOFF", PX4_MAIN_AUTO, PX4_SUB_TAKEOFF),
        FlightMode("OFFBOARD", PX4_MAIN_OFFBOARD),
        FlightMode("AUTO.MISSION", PX4_MAIN_AUTO, PX4_SUB_MISSION),
        FlightMode("AUTO.RTL", PX4_MAIN_AUTO, PX4_SUB_RTL),
        FlightMode("AUTO.LAND", PX4_MAIN_AUTO, PX4_SUB_LAND),
    )
}
LOITER, TAKEOFF, OFFBOARD = MODES["AUTO.LOITER"], MODES["AUTO.TAKEOFF"], MODES["OFFBOARD"]
MISSION, RTL, LAND = MODES["AUTO.MISSION"], MODES["AUTO.RTL"], MODES["AUTO.LAND"]
#: what each failsafe action (:data:`uas_sim.failsafe.FAILSAFE_ACTIONS`) shows
FAILSAFE_MODES = {"hold": LOITER, "land": LAND, "rtl": RTL}


def mode_from_custom(main_mode: int, sub_mode: int) -> FlightMode | None:
    """The mode DO_SET_MODE asks for (PX4: param2 main, param3 sub-mode), None if not one of ours."""
    for mode in MODES.values():
        if mode.main_mode == main_mode and (main_mode == PX4_MAIN_OFFBOARD or mode.sub_mode == sub_mode):
            return mode
    return None


@dataclass
class FlightPhase:
    """Mode, arming, landed state and altitude of one vehicle; requests answer a MAV_RESULT.

    ``texts`` collects the STATUSTEXT lines of the transitions (the vehicle sends and clears it).
    """

    mode: FlightMode
    armed: bool
    landed_state: int
    altitude_m: float
    cruise_altitude_m: float
    failsafe: bool = False
    target_altitude_m: float = 0.0
    texts: list[str] = field(default_factory=list)

    @classmethod
    def in_flight(cls, altitude_m: float) -> FlightPhase:
        """Armed in the air under the base station (how ``lawn-swipt run`` starts a vehicle)."""
        return cls(OFFBOARD, True, MAV_LANDED_STATE_IN_AIR, altitude_m, altitude_m)

    @classmethod
    def on_ground(cls, cruise_altitude_m: float) -> FlightPhase:
        """Disarmed on the ground, standing by (``python -m uas_sim --on-ground``)."""
        return cls(LOITER, False, MAV_LANDED_STATE_ON_GROUND, 0.0, cruise_altitude_m)

    # ------------------------------------------------------------------ what tools see
    @property
    def on_the_ground(self) -> bool:
        return self.landed_state == MAV_LANDED_STATE_ON_GROUND

    @property
    def airborne(self) -> bool:
        """In the air with the planar flight running (not climbing, descending or landed)."""
        return self.landed_state == MAV_LANDED_STATE_IN_AIR

    @property
    def vertical_speed_mps(self) -> float:
        """The modelled vertical speed, up positive: the climb rate in a takeoff, minus the descent
        rate in a landing, else 0 (the altitude :meth:`climb_or_descend` advances at that rate)."""
        if self.landed_state == MAV_LANDED_STATE_TAKEOFF:
            return CLIMB_RATE_MPS
        if self.landed_state == MAV_LANDED_STATE_LANDING:
            return -DESCENT_RATE_MPS
        return 0.0

    def base_mode(self) -> int:
        return ARMED_AUTO_BASE_MODE if self.armed else ARMED_AUTO_BASE_MODE & ~MAV_MODE_FLAG_SAFETY_ARMED

    def system_status(self) -> int:
        if not self.armed:
            return MAV_STATE_STANDBY
        return MAV_STATE_CRITICAL if self.failsafe else MAV_STATE_ACTIVE

    # ------------------------------------------------------------------ transitions
    def _set(self, mode: FlightMode, why: str = "") -> None:
        if mode != self.mode:
            self.mode = mode
            self.texts.append(f"Mode {mode.name}{': ' + why if why else ''}")

    def arm(self) -> int:
        if self.armed:
            return MAV_RESULT_ACCEPTED
        if not self.on_the_ground:
            return MAV_RESULT_DENIED
        self.armed = True
        self.texts.append("Armed")
        return MAV_RESULT_ACCEPTED

    def disarm(self, force: bool = False) -> int:
        """Disarm on the ground; in the air only forced (PX4's 21196), which here lands at once."""
        if not self.armed:
            return MAV_RESULT_ACCEPTED
        if not (self.on_the_ground or force):
            return MAV_RESULT_DENIED
        if not self.on_the_ground:
            self.touchdown("forced disarm")
            return MAV_RESULT_ACCEPTED
        self.armed = False
        self.texts.append("Disarmed")
        return MAV_RESULT_ACCEPTED

    def takeoff(self, altitude_m: float | None = None) -> int:
        """Climb (in place) to ``altitude_m`` (default: the cruise altitude), then hold."""
        if not self.armed or not self.on_the_ground:
            return MAV_RESULT_DENIED
        alt = altitude_m if altitude_m is not None and math.isfinite(altitude_m) and altitude_m > 0 else None
        self.target_altitude_m = min(alt if alt is not None else self.cruise_altitude_m, 1.0e3)
        self.landed_state = MAV_LANDED_STATE_TAKEOFF
        self._set(TAKEOFF, f"to {self.target_altitude_m:.0f} m")
        return MAV_RESULT_ACCEPTED

    def request_mode(self, mode: FlightMode, can_offboard: bool = False, can_mission: bool = False) -> int:
        """DO_SET_MODE: hold, RTL and land in the air; offboard with a setpoint source; mission with a
        mission; on the ground only hold (disarmed standby) or takeoff (armed)."""
        if mode == self.mode and not self.failsafe:
            return MAV_RESULT_ACCEPTED
        if mode == TAKEOFF:
            return self.takeoff()
        if self.on_the_ground:  # standing by in hold; "land" is done already
            return MAV_RESULT_ACCEPTED if mode in (LOITER, LAND) else MAV_RESULT_DENIED
        if (mode == OFFBOARD and not can_offboard) or (mode == MISSION and not can_mission):
            return MAV_RESULT_DENIED
        if mode == LAND:
            self.landed_state = MAV_LANDED_STATE_LANDING
        elif self.landed_state == MAV_LANDED_STATE_LANDING or self.landed_state == MAV_LANDED_STATE_TAKEOFF:
            self.landed_state = MAV_LANDED_STATE_IN_AIR  # a climb or descent stops where it is
            self.cruise_altitude_m = max(self.altitude_m, 1.0)
        self.failsafe = False
        self._set(mode, "commanded")
        return MAV_RESULT_ACCEPTED

    def enter_failsafe(self, action: str) -> None:
        """The base station's link is lost: the failsafe action's mode, MAV_STATE_CRITICAL."""
        self.failsafe = True
        self.texts.append(f"Failsafe: BS link lost, {action}")
        mode = FAILSAFE_MODES[action]
        self.mode = mode
        if mode == LAND:
            self.landed_state = MAV_LANDED_STATE_IN_AIR  # the failsafe land flies clear first
        self.texts.append(f"Mode {mode.name}")

    def leave_failsafe(self) -> None:
        """The base station is back: under its control again."""
        self.failsafe = False
        self.texts.append("Failsafe cleared: BS link regained")
        self._set(OFFBOARD, "BS control")

    def take_bs_control(self) -> None:
        """A slot command flies: the base station commands the vehicle (OFFBOARD)."""
        self._set(OFFBOARD, "BS control")

    def touchdown(self, why: str) -> None:
        """On the ground: disarmed (auto-disarm), standing by in hold."""
        self.altitude_m = 0.0
        self.landed_state = MAV_LANDED_STATE_ON_GROUND
        self.failsafe = False
        if self.armed:
            self.armed = False
            self.texts.append(f"Landed ({why}), disarmed")
        self._set(LOITER)

    def climb_or_descend(self, dt_s: float) -> None:
        """Advance a takeoff climb or a landing descent by ``dt_s``; a finished climb holds there."""
        if self.landed_state == MAV_LANDED_STATE_TAKEOFF:
            self.altitude_m = min(self.target_altitude_m, self.altitude_m + CLIMB_RATE_MPS * dt_s)
            if self.altitude_m >= self.target_altitude_m - 1e-9:
                self.landed_state = MAV_LANDED_STATE_IN_AIR
                self.cruise_altitude_m = self.target_altitude_m
                self.texts.append("Takeoff complete")
                self._set(LOITER)
        elif self.landed_state == MAV_LANDED_STATE_LANDING:
            self.altitude_m = max(0.0, self.altitude_m - DESCENT_RATE_MPS * dt_s)
            if self.altitude_m <= 0.0:
                self.touchdown("land")
