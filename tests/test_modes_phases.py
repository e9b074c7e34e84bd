"""The flight-phase state machine (uas_sim.modes) in process: PX4's encoding as pymavlink names it,
and the transitions and refusals of each phase."""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavcommon

from uas_sim import modes as md

#: what MAVProxy (pymavlink's interpret_px4_mode) calls each of our modes
MAVPROXY_NAMES = {
    "AUTO.LOITER": "LOITER",
    "AUTO.TAKEOFF": "TAKEOFF",
    "OFFBOARD": "OFFBOARD",
    "AUTO.MISSION": "MISSION",
    "AUTO.RTL": "RTL",
    "AUTO.LAND": "LAND",
}


@pytest.mark.parametrize("name", sorted(md.MODES))
def test_each_mode_is_named_by_pymavlink_and_round_trips_through_do_set_mode(name: str) -> None:
    mode = md.MODES[name]
    hb = mavcommon.MAVLink_heartbeat_message(
        mavcommon.MAV_TYPE_QUADROTOR, mavcommon.MAV_AUTOPILOT_PX4, md.ARMED_AUTO_BASE_MODE, mode.custom_mode, 4, 3
    )
    assert mavutil.mode_string_v10(hb) == MAVPROXY_NAMES[name]
    assert mode.custom_mode >> 16 & 0xFF == mode.main_mode and mode.custom_mode >> 24 == mode.sub_mode
    assert md.mode_from_custom(mode.main_mode, mode.sub_mode) == mode


def test_the_phases_from_standby_to_touchdown() -> None:
    ph = md.FlightPhase.on_ground(cruise_altitude_m=6.0)
    assert (ph.mode, ph.armed, ph.landed_state, ph.system_status()) == (
        md.LOITER,
        False,
        md.MAV_LANDED_STATE_ON_GROUND,
        md.MAV_STATE_STANDBY,
    )
    assert not ph.base_mode() & md.MAV_MODE_FLAG_SAFETY_ARMED
    assert ph.takeoff() == md.MAV_RESULT_DENIED  # not armed
    assert ph.request_mode(md.RTL) == md.MAV_RESULT_DENIED  # on the ground
    assert ph.arm() == md.MAV_RESULT_ACCEPTED and ph.system_status() == md.MAV_STATE_ACTIVE
    assert ph.takeoff(math.nan) == md.MAV_RESULT_ACCEPTED  # NaN: the cruise altitude
    assert (ph.mode, ph.landed_state, ph.target_altitude_m) == (md.TAKEOFF, md.MAV_LANDED_STATE_TAKEOFF, 6.0)
    ph.climb_or_descend(1.0)  # 3 m/s
    assert ph.altitude_m == pytest.approx(3.0) and ph.landed_state == md.MAV_LANDED_STATE_TAKEOFF
    ph.climb_or_descend(1.5)
    assert (ph.altitude_m, ph.landed_state, ph.mode) == (6.0, md.MAV_LANDED_STATE_IN_AIR, md.LOITER)
    assert ph.disarm() == md.MAV_RESULT_DENIED and ph.armed  # in the air, not forced
    assert ph.request_mode(md.OFFBOARD, can_offboard=False) == md.MAV_RESULT_DENIED
    assert ph.request_mode(md.MISSION, can_mission=False) == md.MAV_RESULT_DENIED
    assert ph.request_mode(md.OFFBOARD, can_offboard=True) == md.MAV_RESULT_ACCEPTED
    ph.enter_failsafe("rtl")
    assert (ph.mode, ph.system_status()) == (md.RTL, md.MAV_STATE_CRITICAL)
    ph.leave_failsafe()
    assert (ph.mode, ph.system_status()) == (md.OFFBOARD, md.MAV_STATE_ACTIVE)
    assert ph.request_mode(md.LAND) == md.MAV_RESULT_ACCEPTED and ph.landed_state == md.MAV_LANDED_STATE_LANDING
    ph.climb_or_descend(2.0)  # 2 m/s: 2 m left
    assert ph.altitude_m == pytest.approx(2.0) and ph.armed
    ph.climb_or_descend(5.0)
    assert (ph.altitude_m, ph.landed_state, ph.armed, ph.mode) == (0.0, md.MAV_LANDED_STATE_ON_GROUND, False, md.LOITER)
    assert ph.system_status() == md.MAV_STATE_STANDBY
    assert ph.request_mode(md.LAND) == md.MAV_RESULT_ACCEPTED  # landed already: nothing to do
    texts = ph.texts
    assert (
        texts[0] == "Armed"
        and "Takeoff complete" in texts
        and texts[-2:] == ["Landed (land), disarmed", "Mode AUTO.LOITER"]
    )
    assert any(t.startswith("Failsafe: BS link lost") for t in texts)


def test_a_forced_disarm_in_the_air_lands_at_once() -> None:
    ph = md.FlightPhase.in_flight(20.0)
    assert ph.disarm(force=True) == md.MAV_RESULT_ACCEPTED
    assert (ph.armed, ph.landed_state, ph.altitude_m) == (False, md.MAV_LANDED_STATE_ON_GROUND, 0.0)
