"""Missions, parameters, TIMESYNC and PING against a real vehicle process, through pymavlink.

One ``python -m uas_sim`` process (signing ``required``, no base station: its ``--gcs`` is a
pymavlink ``udpin`` connection that signs with the run's key, as a GCS would): a mission is
uploaded and downloaded with the mission protocol (MISSION_COUNT / MISSION_REQUEST_INT /
MISSION_ITEM_INT / MISSION_ACK) and compared item by item; PARAM_SET in bounds is answered
with PARAM_VALUE and out of bounds with PARAM_ERROR (the value unchanged); PING and TIMESYNC are
answered; then MAV_CMD_MISSION_START flies the mission on the vehicle's own clock (no base
station is commanding it): it reaches the first waypoint and cruises at the MPC_XY_CRUISE just
set, not the scenario's cruise speed (read back from its log's truth records, simulated time).
The unsigned-read rule (answered on a telemetry output only) is checked in process.
"""

from __future__ import annotations

import json
import math
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavcommon

from logs.reader import open_run
from logs.records import TruthRecord
from protocol.keys import signing_config, write_key_file
from protocol.mavlink import MavCodec, UdpTransport, load_dialect
from protocol.scenario_load import load_scenario
from tests.waits import scaled_s
from uas_sim.mission import MissionProtocol
from uas_sim.vehicle import VehicleConfig, VehicleSim

REPO = Path(__file__).resolve().parents[1]
KEY = bytes(range(1, 33))
CRUISE_SET_MPS = 6.0


def _recv(conn: Any, kind: str, timeout_s: float = 5.0, **match: Any) -> Any:
    """The next ``kind`` message whose fields equal ``match`` (fails after a scaled bound)."""
    deadline = time.monotonic() + scaled_s(timeout_s)
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.2)
        if msg is not None and all(getattr(msg, k) == v for k, v in match.items()):
            return msg
    raise AssertionError(f"no {kind} {match} within {scaled_s(timeout_s):.0f} s")


@pytest.fixture
def vehicle(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[Any, subprocess.Popen, Path]]:
    """A signing vehicle 1 whose GCS address is a signing pymavlink connection."""
    monkeypatch.setenv("MAVLINK20", "1")  # how pymavlink's mavutil picks MAVLink 2 (signing needs it)
    key_file = write_key_file(tmp_path / "key", KEY)
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190, dialect="common")
    conn.setup_signing(KEY, sign_outgoing=True)
    port = conn.port.getsockname()[1]
    ready = tmp_path / "uas1.ready"
    with open(tmp_path / "uas1.stderr", "w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "uas_sim", "--id", "1", "--gcs", f"127.0.0.1:{port}", "--run-dir", str(tmp_path),
             "--ready-file", str(ready), "--idle-exit-s", "60", "--key-file", str(key_file)],
            cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
        )  # fmt: skip
    try:
        deadline = time.monotonic() + scaled_s(30)
        while not ready.exists():
            assert proc.poll() is None, (tmp_path / "uas1.stderr").read_text()
            assert time.monotonic() < deadline, "the vehicle did not start"
            time.sleep(0.02)
        info = json.loads(ready.read_text())
        _recv(conn, "HEARTBEAT", 10)  # streamed to --gcs before anyone speaks
        conn.port.connect((info["host"], int(info["port"])))  # from now on: send to the vehicle
        conn.last_address = (info["host"], int(info["port"]))
        yield conn, proc, tmp_path
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=scaled_s(20))
        conn.close()


def _mission(origin: Any, start: tuple[float, float], heading: tuple[float, float]) -> list[tuple[int, int]]:
    """Two waypoints ahead of the spawn (25 m and 200 m along its heading), as (lat, lon) * 1e7."""
    out = []
    for d in (25.0, 200.0):
        lat, lon, _ = origin.to_geodetic(start[0] + d * heading[0], start[1] + d * heading[1], 0.0)
        out.append((int(round(lat * 1e7)), int(round(lon * 1e7))))
    return out


def test_mission_round_trip_params_timesync_ping_and_an_uncommanded_mission_flight(
    vehicle: tuple[Any, subprocess.Popen, Path],
) -> None:
    conn, proc, run_dir = vehicle
    mav = conn.mav
    s = load_scenario()
    uas = s.uas_by_id(1)
    dx, dy = uas.destination_m[0] - uas.start_m[0], uas.destination_m[1] - uas.start_m[1]
    norm = math.hypot(dx, dy)
    points = _mission(s.origin, uas.start_m, (dx / norm, dy / norm))
    frame = mavcommon.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT

    # upload: MISSION_COUNT, the vehicle requests each item, MISSION_ACK accepted
    mav.mission_count_send(1, 1, len(points), mavcommon.MAV_MISSION_TYPE_MISSION)
    for seq, (lat, lon) in enumerate(points):
        req = _recv(conn, "MISSION_REQUEST_INT", seq=seq)
        assert (req.target_system, req.target_component) == (255, 190)
        mav.mission_item_int_send(1, 1, seq, frame, mavcommon.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, lat, lon, 30.0,
                                  mavcommon.MAV_MISSION_TYPE_MISSION)  # fmt: skip
    ack = _recv(conn, "MISSION_ACK")
    assert ack.type == mavcommon.MAV_MISSION_ACCEPTED and (ack.target_system, ack.target_component) == (255, 190)

    # download: MISSION_REQUEST_LIST -> MISSION_COUNT, then each item as uploaded
    mav.mission_request_list_send(1, 1, mavcommon.MAV_MISSION_TYPE_MISSION)
    assert _recv(conn, "MISSION_COUNT").count == len(points)
    for seq, (lat, lon) in enumerate(points):
        mav.mission_request_int_send(1, 1, seq, mavcommon.MAV_MISSION_TYPE_MISSION)
        item = _recv(conn, "MISSION_ITEM_INT", seq=seq)
        assert (item.x, item.y, item.z, item.frame, item.command) == (lat, lon, 30.0, frame, 16)
    mav.mission_ack_send(1, 1, mavcommon.MAV_MISSION_ACCEPTED, mavcommon.MAV_MISSION_TYPE_MISSION)
    mav.mission_request_int_send(1, 1, len(points), mavcommon.MAV_MISSION_TYPE_MISSION)  # past the end
    assert _recv(conn, "MISSION_ACK").type == mavcommon.MAV_MISSION_INVALID_SEQUENCE

    # PARAM_SET: in bounds -> PARAM_VALUE with the new value; out of bounds -> PARAM_ERROR, unchanged
    real32 = mavcommon.MAV_PARAM_TYPE_REAL32
    mav.param_set_send(1, 1, b"MPC_XY_CRUISE", CRUISE_SET_MPS, real32)
    assert _recv(conn, "PARAM_VALUE", param_id="MPC_XY_CRUISE").param_value == CRUISE_SET_MPS
    mav.param_set_send(1, 1, b"MPC_XY_CRUISE", 1000.0, real32)
    err = _recv(conn, "PARAM_ERROR")
    assert (err.param_id, err.error) == ("MPC_XY_CRUISE", mavcommon.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
    mav.param_request_read_send(1, 1, b"MPC_XY_CRUISE", -1)
    assert _recv(conn, "PARAM_VALUE", param_id="MPC_XY_CRUISE").param_value == CRUISE_SET_MPS

    # PING and TIMESYNC requests are answered to their sender
    mav.ping_send(123_456, 7, 0, 0)
    pong = _recv(conn, "PING", seq=7)
    assert (pong.time_usec, pong.target_system, pong.target_component) == (123_456, 255, 190)
    mav.timesync_send(0, 987_654_321)
    sync = _recv(conn, "TIMESYNC", ts1=987_654_321)
    assert sync.tc1 > 0

    # fly it: no base station commands this vehicle, so the mission flies on the vehicle's clock
    mav.command_long_send(1, 1, mavcommon.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
    start_ack = _recv(conn, "COMMAND_ACK", command=mavcommon.MAV_CMD_MISSION_START)
    assert start_ack.result == mavcommon.MAV_RESULT_ACCEPTED
    assert _recv(conn, "MISSION_ITEM_REACHED", 20).seq == 0
    assert _recv(conn, "MISSION_CURRENT", 5).seq == 1
    _recv(conn, "LOCAL_POSITION_NED", 20, time_boot_ms=6000)  # 6 s of simulated flight
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=scaled_s(20)) == 0
    truth = [r for r in open_run(run_dir).records(TruthRecord, "uas1") if not r.final]
    assert truth and truth[-1].t_s >= 5.9
    # goto_input closes the speed error at gain 1/s inside the acceleration cap (4 m/s^2 box, a
    # 4 m/s drop needs 1 s): after 5 s at most 4 * e^-4 = 0.07 m/s remain; the scenario's
    # cruise (10 m/s) is 4 m/s away. Wind moves the position, not the airspeed.
    assert abs(truth[-1].v_mps - CRUISE_SET_MPS) < 0.1
    assert s.stream.cruise_speed_mps - CRUISE_SET_MPS > 3.0


def test_unsigned_reads_are_answered_only_on_a_telemetry_output_and_unsigned_writes_never() -> None:
    """In process: a signing vehicle with one ``--out``; unsigned requests from that output and from
    elsewhere."""
    with (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tool,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger,
    ):
        for sock in (gcs, tool, stranger):
            sock.bind(("127.0.0.1", 0))
            sock.settimeout(0.2)
        cfg = signing_config(KEY, "required", link_id=1, dialect=load_dialect())
        config = VehicleConfig(load_scenario(), 1, 7, gcs.getsockname(), outputs=(tool.getsockname(),), signing=cfg)
        transport = UdpTransport()
        sim = VehicleSim(config, transport)
        plain = MavCodec(255, 190)
        read = plain.encode("PARAM_REQUEST_READ", target_system=1, target_component=1, param_id="COM_DL_LOSS_T",
                            param_index=-1)  # fmt: skip
        write = plain.encode("PARAM_SET", target_system=1, target_component=1, param_id="COM_DL_LOSS_T",
                             param_value=5.0, param_type=9)  # fmt: skip
        listing = plain.encode("MISSION_REQUEST_LIST", target_system=1, target_component=1, mission_type=0)
        try:

            def replies(sock: socket.socket) -> list[str]:
                names = []
                while True:
                    try:
                        data = sock.recv(65535)
                    except TimeoutError:
                        return names
                    names += [r.name for r in MavCodec(255, 190).parse_datagram(data).received]

            for frame in (read, write, listing):
                sim.handle_datagram(frame, tool.getsockname())
                sim.handle_datagram(frame, stranger.getsockname())
                sim.handle_datagram(frame, gcs.getsockname())  # the base-station link: signed only
            assert replies(tool) == ["PARAM_VALUE", "MISSION_COUNT"]
            assert replies(stranger) == [] and replies(gcs) == []
            assert sim.failsafe_s == 1.0  # the unsigned write changed nothing
            counters = sim.counters_record()
            assert counters.parser["unsigned_rejected"] == 3  # the write, from each source, refused by the parser
            assert counters.rejected == {"unsigned_not_applied": 4}  # the reads from elsewhere: parsed, not answered
        finally:
            transport.close()


def test_each_writable_parameter_changes_what_the_vehicle_does() -> None:
    """In process (signing off): PARAM_SET of the link-loss time and action, the fence, the guidance
    caps and a stream rate each reach the state the vehicle flies by; the list is throttled."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
        gcs.bind(("127.0.0.1", 0))
        gcs.settimeout(0.2)
        transport = UdpTransport()
        sim = VehicleSim(VehicleConfig(load_scenario(), 1, 7, gcs.getsockname()), transport)
        codec = MavCodec(255, 190)

        def param_set(name: str, value: float) -> None:
            frame = codec.encode("PARAM_SET", target_system=1, target_component=1, param_id=name,
                                 param_value=value, param_type=9)  # fmt: skip
            sim.handle_datagram(frame, gcs.getsockname())

        try:
            base_hold = sim.hold
            assert (sim.failsafe_s, sim.failsafe_action, sim.fence_type) == (1.0, "hold", "nfz")
            param_set("COM_DL_LOSS_T", 3.5)
            param_set("NAV_DLL_ACT", 2.0)
            param_set("LAWN_FENCE", 0.0)
            param_set("MPC_ACC_HOR_MAX", 1.0)
            param_set("MPC_XY_VEL_MAX", 5.0)
            param_set("LAWN_SR_ATT", 2.0)
            param_set("LAWN_SR_GPS", 0.0)
            assert (sim.failsafe_s, sim.failsafe_action, sim.fence_type) == (3.5, "rtl", "off")
            assert not sim.fence.fence.settings.enabled
            # the hold law under the caps: slower, gentler, and a wider circle (speed^2 / (a / 2))
            assert sim.hold.speed_mps == min(base_hold.speed_mps, 5.0) and sim.hold.max_accel_mps2 == 1.0
            assert sim.hold.radius_m == max(sim.hold.speed_mps**2 / 0.5, 10.0)
            assert sim.services.intervals_s["ATTITUDE"] == 0.5 and math.isinf(sim.services.intervals_s["GPS_RAW_INT"])
            assert sim.link.params.get("LAWN_SR_ATT") == 2.0  # read back from the stream state
            list_request = codec.encode("PARAM_REQUEST_LIST", target_system=1, target_component=1)
            sim.handle_datagram(list_request, gcs.getsockname())
            sim.handle_datagram(list_request, gcs.getsockname())  # within a second: not answered again
            assert sim.counters_record().rejected == {"param_list_throttled": 1}
        finally:
            transport.close()


def test_mission_protocol_edge_cases_keep_the_stored_mission_whole() -> None:
    """Pure protocol (no process): items out of turn are asked for again, a bad item ends the upload
    with its error and the old mission stays, a lost request is repeated, a repeated last item is
    acknowledged again, other mission types are refused, clear empties the store."""
    s = load_scenario()
    store = MissionProtocol(1, s.origin, s.airspace)
    tool, rx = MavCodec(255, 190), MavCodec(1, 1)
    addr = ("127.0.0.1", 9)

    def send(name: str, **fields: Any) -> list[tuple[str, dict]]:
        msg = rx.parse_datagram(tool.encode(name, target_system=1, target_component=1, **fields)).received[0].message
        return store.handle(msg, now[0], addr)

    def item(seq: int, north_m: float, east_m: float, command: int = 16) -> list[tuple[str, dict]]:
        return send("MISSION_ITEM_INT", seq=seq, frame=1, command=command, current=0, autocontinue=1, param1=0,
                    param2=0, param3=0, param4=0, x=int(north_m * 1e4), y=int(east_m * 1e4), z=0, mission_type=0)  # fmt: skip

    now = [0.0]
    assert send("MISSION_COUNT", count=2, mission_type=0) == [
        ("MISSION_REQUEST_INT", {"target_system": 255, "target_component": 190, "seq": 0, "mission_type": 0})
    ]
    assert item(1, 10, 10)[0][1]["seq"] == 0  # out of turn: item 0 again
    now[0] = 1.5
    ((again, to),) = store.retransmits(now[0])  # no item for 1.5 s: the request again
    assert again[1]["seq"] == 0 and to == addr
    assert item(0, 100, 200)[0][1]["seq"] == 1
    assert item(1, 300, 400)[0] == ("MISSION_ACK", {"target_system": 255, "target_component": 190, "type": 0,
                                                    "mission_type": 0})  # fmt: skip
    assert [(w.x_m, w.y_m) for w in store.mission.waypoints] == [(200.0, 100.0), (400.0, 300.0)]  # NED -> (east, north)
    assert item(1, 300, 400)[0][1]["type"] == 0  # our ACK was lost: the last item again is acknowledged again
    kept = store.mission
    send("MISSION_COUNT", count=2, mission_type=0)
    assert item(0, 100, 900)[0][1]["type"] == 11  # east 900 m: outside the 500 m airspace (INVALID_PARAM6_Y)
    send("MISSION_COUNT", count=1, mission_type=0)
    assert item(0, 100, 100, command=22)[0][1]["type"] == 3  # NAV_TAKEOFF: UNSUPPORTED
    assert store.mission == kept
    assert send("MISSION_COUNT", count=1, mission_type=1)[0][1]["type"] == 3  # a fence list: UNSUPPORTED
    assert send("MISSION_REQUEST_LIST", mission_type=2)[0][1]["count"] == 0  # rally: empty
    assert send("MISSION_CLEAR_ALL", mission_type=0)[0][1]["type"] == 0 and store.mission.items == ()
