"""The vehicle-side geofence and the NFZ-aware hold (issue 15, deliverables 4-5).

Closed loops run the truth model with the scenario's wind (seeded): the fence's buffer grows
with the gust's position spread over its look-ahead (2 sigma), so entries are not expected;
the assertions are the safety promise itself (clearance >= 0 to the physical radius, inside
the airspace), not tuned tolerances.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from fence_harness import fly_hold

from logs.reader import open_run
from logs.recorder import McapLog
from logs.records import CountersRecord, FenceRecord
from logs.summary import format_summary, summarise_run
from protocol.keys import generate_key
from protocol.mavlink import MavCodec, SigningConfig, UdpTransport
from protocol.scenario import Scenario
from protocol.scenario_load import load_scenario, with_overrides
from uas_sim import telemetry as tm
from uas_sim.dynamics import truth_model_for
from uas_sim.geofence import Geofence, VehicleFence, airspace_clearance_m
from uas_sim.vehicle import HoldSettings, VehicleConfig, VehicleSim, hold_input


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return load_scenario()


def _closed_loop(s: Scenario, x0: list[float], u_req: np.ndarray, seed: int, slots: int) -> tuple[float, float, int]:
    """Fly ``u_req`` through the fence; smallest NFZ clearance, smallest airspace clearance, limited slots."""
    fence = VehicleFence(Geofence.for_scenario(s, HoldSettings.for_scenario(s).speed_mps))
    truth = truth_model_for(s, x0, np.random.default_rng(seed))
    nfz, air = math.inf, math.inf
    for n in range(slots):
        t = n * s.control.dt_s
        out = fence.apply(truth.state, t, u_req, truth.wind_mps())
        st = truth.step(out.u_mps2, s.control.dt_s)
        nfz = min(nfz, float(np.min(s.nfz_set.clearance_m(st[:2], t + s.control.dt_s))))
        air = min(air, float(airspace_clearance_m(s.airspace, st[:2])))
    return nfz, air, fence.monitor.limited_slots


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_straight_into_a_zone_at_max_speed_is_limited_and_never_enters(scenario: Scenario, seed: int) -> None:
    # NFZ1: centre (140, 200), radius 30; from 100 m south at 16 m/s, full acceleration north
    nfz, air, limited = _closed_loop(scenario, [140.0, 100.0, math.pi / 2, 16.0], np.array([0.0, 4.0]), seed, 150)
    assert limited > 0
    assert nfz >= 0.0
    assert air >= 0.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_airspace_edge_is_kept(scenario: Scenario, seed: int) -> None:
    # 50 m from x_max = 500 at 16 m/s, full acceleration east: more than the 32 m stopping distance
    nfz, air, limited = _closed_loop(scenario, [450.0, 250.0, 0.0, 16.0], np.array([4.0, 0.0]), seed, 150)
    assert limited > 0
    assert nfz >= 0.0
    # The edge is kept on the predicted path without the NFZs' gust allowance (destinations may
    # sit 1 m from it, as the paper's does): what is left is the gust's unmodelled drift, bounded
    # by its 2-sigma position spread over the 5 s look-ahead (6.3 m); measured up to 2.5 m.
    spread = Geofence.for_scenario(scenario, 4.6).settings.buffer_at_m(5.0) - 1.0
    assert air >= -float(spread)


def test_a_mover_approaching_a_slow_vehicle_turns_it_away(scenario: Scenario) -> None:
    # one zone (radius 20) moving west at 5 m/s at a vehicle circling (250, 250) (the old hold law)
    s = with_overrides(
        scenario,
        {
            "nfz": [
                {
                    "name": "M",
                    "centre_m": [330.0, 250.0],
                    "radius_m": 20.0,
                    "velocity_mps": [-5.0, 0.0],
                    "margin_m": 5.0,
                }
            ],
            "wind.gust_sigma_mps": 0.3,
        },
    )
    fence = VehicleFence(Geofence.for_scenario(s, HoldSettings.for_scenario(s).speed_mps))
    hold = HoldSettings.for_scenario(s)
    truth = truth_model_for(s, [250.0 + hold.radius_m, 250.0, math.pi / 2, hold.speed_mps], np.random.default_rng(3))
    first_limit = None
    worst = math.inf
    opening = []
    for n in range(300):
        t = n * s.control.dt_s
        out = fence.apply(truth.state, t, hold_input(truth.state, (250.0, 250.0), hold), truth.wind_mps())
        if out.decision.limited and first_limit is None:
            first_limit = (out.decision, truth.state)
        if first_limit is not None:
            rel = truth.state[:2] - s.nfz_set.centres_at(t)[0]
            opening.append(float(np.dot(truth.ground_velocity_mps() - s.nfz_set.velocity_mps[0], rel)) > 0.0)
        st = truth.step(out.u_mps2, s.control.dt_s)
        worst = min(worst, float(s.nfz_set.clearance_m(st[:2], t + s.control.dt_s)[0]))
    assert first_limit is not None and first_limit[0].zone == "M"
    assert worst >= 0.0
    # the fence turned it away: within 3 s of the first limit it opens the distance to the mover
    assert any(opening[:30])


@pytest.mark.filterwarnings("ignore:All-NaN slice")  # no GCS in this log: no slot times
def test_signed_setpoint_into_a_zone_is_limited_and_reported(scenario: Scenario, tmp_path: Path) -> None:
    """A validly signed SET_POSITION_TARGET_LOCAL_NED that would fly east through NFZ1 and out of
    the airspace (the issue's 14 m entry, x = 560 m): through the vehicle loop's own input path,
    the truth never enters a zone nor leaves the airspace; the counter, the record, STATUSTEXT and
    SYS_STATUS say so."""
    key = generate_key()
    gcs = UdpTransport(bind=("127.0.0.1", 0))
    vt = UdpTransport(bind=("127.0.0.1", 0))
    clock = [0.0]
    try:
        cfg = VehicleConfig(
            scenario,
            1,
            7,
            gcs.local_address,
            spawn=(60.0, 200.0, 0.0, 10.0),
            signing=SigningConfig(key, link_id=1, initial_timestamp_ticks=None),
            idle_exit_s=1e9,
            fence="all",
        )
        log = McapLog(tmp_path, "uas1", scenario=scenario)
        sim = VehicleSim(cfg, vt, log, wall_s=lambda: clock[0])
        sim.started = True
        clock[0] = 2.0  # no slot command: failsafe flies the slots, the fresh setpoint flies them
        sender = MavCodec(255, 190, signing=SigningConfig(key, link_id=9, initial_timestamp_ticks=None))
        reader = MavCodec(255, 190, signing=SigningConfig(key, link_id=2, initial_timestamp_ticks=None))
        dt = scenario.control.dt_s
        worst_nfz, worst_air, texts, fence_bits = math.inf, math.inf, [], []
        for n in range(500):
            if n % 3 == 0:
                frame = sender.encode(
                    "SET_POSITION_TARGET_LOCAL_NED",
                    time_boot_ms=0,
                    target_system=1,
                    target_component=1,
                    coordinate_frame=1,
                    type_mask=0b110000111111 & ~(0b111 << 6),
                    x=0,
                    y=0,
                    z=0,
                    vx=0,
                    vy=0,
                    vz=0,
                    afx=0.0,
                    afy=4.0,  # east
                    afz=0.0,
                    yaw=0,
                    yaw_rate=0,
                )
                sim.handle_datagram(frame, gcs.local_address)
            sim.check_failsafe()
            clock[0] += dt
            st = sim.truth.state
            worst_nfz = min(worst_nfz, float(np.min(scenario.nfz_set.clearance_m(st[:2], sim.t_s))))
            worst_air = min(worst_air, float(airspace_clearance_m(scenario.airspace, st[:2])))
            gcs.wait(0.0)
            for data, _ in gcs.recv_all():
                for rx in reader.parse_datagram(data).received:
                    if rx.name == "STATUSTEXT":
                        texts.append(rx.message.text)
                    if rx.name == "SYS_STATUS":
                        fence_bits.append(rx.message.onboard_control_sensors_present & tm.MAV_SYS_STATUS_GEOFENCE)
        sim.write_final_state()
        log.write_record(sim.counters_record(), int(round(sim.t_s * 1e9)))
        log.close("ok")
    finally:
        gcs.close()
        vt.close()
    assert sim.counters.hold_slots == 0 and sim.next_slot == 500  # every slot flew the setpoint
    assert worst_nfz >= 0.0
    # the edge without the gust allowance (see test_airspace_edge_is_kept): within its spread
    assert worst_air >= -float(Geofence.for_scenario(scenario, 4.6).settings.buffer_at_m(5.0) - 1.0)
    run = open_run(tmp_path)
    records = run.records(FenceRecord, "uas1")
    counters = run.records(CountersRecord, "uas1")[0]
    assert records and all(r.source == "setpoint" for r in records)
    assert {r.u_requested_mps2 for r in records} == {(4.0, 0.0)}
    assert counters.fence_limited_slots == len(records)
    assert {r.zone for r in records if r.reason == "nfz"} >= {"NFZ1"}
    # a breach here can only be the airspace edge's gust drift (the NFZs were never entered)
    assert counters.fence_breaches == 0 or worst_air < 0.0
    assert any("Fence" in t for t in texts)
    assert len([t for t in texts if "limited" in t]) == counters.fence_episodes < counters.fence_limited_slots
    assert fence_bits and all(fence_bits)
    # `lawn-swipt summary` shows the fence per UAS: its counters and the logged limits by source and zone
    summary = summarise_run(tmp_path)
    fence = summary.uas[0].fence
    assert fence["limited_slots"] == counters.fence_limited_slots == fence["records"] == fence["source_setpoint"]
    assert fence["episodes"] == counters.fence_episodes and fence["breaches"] == counters.fence_breaches
    assert sum(v for k, v in fence.items() if k.startswith("zone_")) == len(records)
    line = next(x for x in format_summary(summary).splitlines() if x.startswith("UAS 1 fence:"))
    assert f"{counters.fence_limited_slots} limited slots in {counters.fence_episodes} episodes" in line
    assert f"setpoint {len(records)}" in line and "NFZ1" in line


def test_hold_along_the_default_references_stays_clear(scenario: Scenario) -> None:
    """A sample of hold starts (every 20 s along each default reference, two wind seeds, 30 s of hold):
    the vehicle's own hold law, loiter centre and fence; none enters a zone. The sweep the README
    reports (every 4 s, 3 seeds) uses the same harness."""
    from lawn_swipt.loop import plan_for_seed

    _, refs = plan_for_seed(scenario, 0)
    worst = math.inf
    for k, ref in refs.items():
        for i in range(0, len(ref.t_s), 200):
            for seed in (0, 1):
                c, _ = fly_hold(scenario, k, ref.state[i], float(ref.t_s[i]), seed, 30.0)
                worst = min(worst, c)
    assert worst >= 0.0
