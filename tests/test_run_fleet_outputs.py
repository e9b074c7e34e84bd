"""``run -n K`` / ``--start`` / ``--goal`` and the listening ``--mavlink-out`` endpoints.

One real ``lawn-swipt run -n 2`` (lockstep at real time for 2 simulated seconds) with a
``tcpin:`` and a ``udpin:`` output: pymavlink reads both vehicles' heartbeats over TCP
(``mavutil.mavlink_connection("tcp:...")``) and over UDP after speaking first, and an unsigned
PARAM_REQUEST_READ sent over the TCP stream is answered there (a read-only request on a
telemetry output). The run directory holds exactly the two vehicles' logs. The fleet
resizing itself (first K, seeded extra UAS, positions, refusals) is checked in process.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from lawn_swipt.cli import main
from lawn_swipt.mavlink_router import parse_out_endpoint, split_frames
from lawn_swipt.ports import reserve_udp_port
from protocol.errors import ScenarioError
from protocol.mavlink import MavCodec
from protocol.scenario_fleet import resize_fleet
from protocol.scenario_load import load_scenario
from tests.waits import scaled_s

_ROOT = Path(__file__).resolve().parents[1]


def _heartbeats(conn: Any, systems: set[int], timeout_s: float) -> set[int]:
    seen: set[int] = set()
    deadline = time.monotonic() + scaled_s(timeout_s)
    while seen != systems and time.monotonic() < deadline:
        msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
        if msg is not None:
            seen.add(msg.get_srcSystem())
    return seen


def test_run_n_2_with_tcpin_and_udpin_outputs_read_by_pymavlink(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("MAVLINK20", "1")
    tcp, udp = reserve_udp_port(), reserve_udp_port()
    run_dir = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(_ROOT)}
    argv = [sys.executable, "-m", "lawn_swipt", "run", "-n", "2", "--duration", "2", "--speedup", "1",
            "--out", str(run_dir), "--mavlink-out", tcp.endpoint("tcpin"), "--mavlink-out", udp.endpoint("udpin")]  # fmt: skip
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    tool_tcp = tool_udp = None
    try:
        deadline = time.monotonic() + scaled_s(60)
        while tool_tcp is None:  # the launcher listens before it starts any process
            try:
                tool_tcp = mavutil.mavlink_connection(
                    f"tcp:127.0.0.1:{tcp.port}", source_system=254, autoreconnect=False
                )
            except OSError:
                assert proc.poll() is None and time.monotonic() < deadline, "tcpin never listened"
                time.sleep(0.1)
        tool_udp = mavutil.mavlink_connection(f"udpout:127.0.0.1:{udp.port}", source_system=253)
        tool_udp.mav.heartbeat_send(6, 8, 0, 0, 4)  # udpin answers the last sender: speak first
        assert _heartbeats(tool_tcp, {1, 2}, 60) == {1, 2}
        assert _heartbeats(tool_udp, {1, 2}, 30) == {1, 2}
        # an unsigned read over the TCP stream reaches the vehicles and is answered there
        answered = None
        deadline = time.monotonic() + scaled_s(10)
        while answered is None and time.monotonic() < deadline:
            tool_tcp.mav.param_request_read_send(2, 1, b"MAV_SYS_ID", -1)
            answered = tool_tcp.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        assert answered is not None and answered.get_srcSystem() == 2 and answered.param_value == 2.0
        _, err = proc.communicate(timeout=scaled_s(120))
        assert proc.returncode == 0, err
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.communicate(timeout=scaled_s(30))
        for conn in (tool_tcp, tool_udp):
            if conn is not None:
                conn.close()
        tcp.release()
        udp.release()
    assert sorted(p.name for p in run_dir.glob("uas*.mcap")) == ["uas1.mcap", "uas2.mcap"]
    assert [u.id for u in load_scenario(run_dir / "scenario.yaml").uas] == [1, 2]  # the scenario as flown


def test_resize_fleet_first_k_seeded_extras_and_positions() -> None:
    s = load_scenario()
    assert [u.id for u in resize_fleet(s, 2).uas] == [1, 2]
    five = resize_fleet(s, 5, seed=7)
    assert [u.id for u in five.uas] == [1, 2, 3, 4, 5] and five.uas[:3] == s.uas
    assert resize_fleet(s, 5, seed=7) == five  # the same seed: the same fleet
    assert resize_fleet(s, 5, seed=8).uas[3:] != five.uas[3:]
    for u in five.uas[3:]:
        assert s.airspace.contains(*u.start_m) and s.airspace.contains(*u.destination_m)
        assert (u.altitude_m, u.battery) == (s.uas[-1].altitude_m, s.uas[-1].battery)
    moved = resize_fleet(s, None, [(20.0, 30.0)], [(450.0, 400.0), (400.0, 450.0)])
    assert moved.uas[0].start_m == (20.0, 30.0) and moved.uas[1].destination_m == (400.0, 450.0)
    assert moved.uas[2] == s.uas[2]
    with pytest.raises(ScenarioError, match="outside the airspace"):
        resize_fleet(s, None, [(-5.0, 30.0)])
    with pytest.raises(ScenarioError, match="-n must be"):
        resize_fleet(s, 0)
    with pytest.raises(ScenarioError, match="2 --start positions for 1 UAS"):
        resize_fleet(s, 1, [(1.0, 2.0), (3.0, 4.0)])


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["-n", "0"], "-n must be 1..250"),
        (["--start", "1,2,3"], "--start '1,2,3': expected two finite numbers"),
        (["--goal", "nan,2"], "--goal 'nan,2'"),
        (["--mavlink-out", "tcp:127.0.0.1:5760"], "expected udpout:HOST:PORT, udpin:HOST:PORT or tcpin:HOST:PORT"),
        (["--mavlink-out", "tcpin:127.0.0.1:99999"], "port must be"),
    ],
)
def test_bad_fleet_and_output_options_get_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], expect: str
) -> None:
    status = main(["run", "--out", str(tmp_path / "run"), *args])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and expect in err, err
    assert not (tmp_path / "run").exists()


def test_out_endpoints_are_spelled_as_mavproxys_and_tcp_bytes_split_into_frames() -> None:
    assert str(parse_out_endpoint("udp:127.0.0.1:14550")) == "udpout:127.0.0.1:14550"  # MAVProxy --out udp:
    assert str(parse_out_endpoint("tcpin:0.0.0.0:5760")) == "tcpin:0.0.0.0:5760"
    assert str(parse_out_endpoint("udpin:[::1]:0")) == "udpin:[::1]:0"
    codec = MavCodec(255, 190)
    frames = [codec.encode("PING", time_usec=k, seq=k, target_system=0, target_component=0) for k in range(3)]
    v1 = codec.mavlink1_frame("HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4,
                             mavlink_version=3)  # fmt: skip
    stream = bytearray(b"\x00junk" + frames[0] + v1 + frames[1] + frames[2][:5])
    assert split_frames(stream) == [frames[0], v1, frames[1]]
    assert bytes(stream) == frames[2][:5]  # the partial frame waits for the rest
    stream += frames[2][5:]
    assert split_frames(stream) == [frames[2]] and not stream


def test_a_vehicle_refuses_a_listening_out_endpoint(capsys: pytest.CaptureFixture[str]) -> None:
    from uas_sim.main import main as vehicle_main

    assert vehicle_main(["--id", "1", "--gcs", "127.0.0.1:9", "--out", "udpin:127.0.0.1:5000"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "a vehicle sends to udpout:HOST:PORT" in err, err
