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


def test_vertical_speed_is_the_modelled_climb_and_descent_rate() -> None:
    """LOCAL_POSITION_NED and GLOBAL_POSITION_INT report the climb (3 m/s) and descent (2 m/s) that
    the altitude they report follows (NED: down positive), and 0 on the ground and in level flight."""
    import socket

    from protocol.mavlink import UdpTransport
    from protocol.scenario_load import load_scenario
    from uas_sim import telemetry as tm
    from uas_sim.vehicle import VehicleConfig, VehicleSim

    s = load_scenario()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
        gcs.bind(("127.0.0.1", 0))
        transport = UdpTransport()
        try:
            sim = VehicleSim(VehicleConfig(s, 1, 7, gcs.getsockname(), on_ground=True), transport)

            def vz() -> tuple[float, int, float]:
                snap = sim.snapshot()
                local, glob = tm.local_position_ned(snap)[1], tm.global_position_int(snap, s.origin)[1]
                assert local["z"] == -snap.altitude_m and glob["relative_alt"] == round(snap.altitude_m * 1000)
                return local["vz"], glob["vz"], snap.altitude_m

            assert vz() == (0.0, 0, 0.0)  # standing by
            ph = sim.phase
            assert ph.arm() == md.MAV_RESULT_ACCEPTED and ph.takeoff() == md.MAV_RESULT_ACCEPTED
            local_vz, global_vz, alt0 = vz()
            ph.climb_or_descend(0.5)
            assert (local_vz, global_vz) == (-md.CLIMB_RATE_MPS, -300)
            assert vz()[2] - alt0 == pytest.approx(-local_vz * 0.5)  # the altitude follows the rate reported
            ph.climb_or_descend(1e3)  # at the cruise altitude: level
            assert ph.airborne and vz()[:2] == (0.0, 0)
            assert ph.request_mode(md.LAND) == md.MAV_RESULT_ACCEPTED
            local_vz, global_vz, alt0 = vz()
            ph.climb_or_descend(0.5)
            assert (local_vz, global_vz) == (md.DESCENT_RATE_MPS, 200)
            assert alt0 - vz()[2] == pytest.approx(local_vz * 0.5)
            ph.climb_or_descend(1e3)
            assert ph.on_the_ground and vz() == (0.0, 0, 0.0)
        finally:
            transport.close()
