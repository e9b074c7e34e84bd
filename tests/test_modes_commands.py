"""Flight phases and commands against a real vehicle process, with plain pymavlink as the tool.

One vehicle process per test, started on the ground (``--on-ground``) with an operator port,
on ephemeral ports; this test is the operator (system 42, component 77, unsigned) and, for the
BS-link test, an unsigned stranger on the signed link. Climb and descent run on the vehicle's
wall clock at 3 m/s and 2 m/s, so the scenario's altitude is 3 m (a 1 s climb, a 1.5 s descent).
"""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavcommon
from waits import scaled_s

from protocol.keys import generate_key
from protocol.scenario_load import dump_scenario, load_scenario, with_overrides
from uas_sim import modes as md

REPO = Path(__file__).resolve().parents[1]
ALTITUDE_M = 3.0
OPERATOR = (42, 77)


def _scenario_file(folder: Path) -> Path:
    s = load_scenario(None)
    s = with_overrides(s, {f"uas.{i}.altitude_m": ALTITUDE_M for i in range(len(s.uas))})
    path = folder / "low.yaml"
    path.write_text(dump_scenario(s))
    return path


@contextmanager
def _vehicle(tmp_path: Path, *extra: str) -> Iterator[tuple[dict, socket.socket]]:
    """A vehicle on the ground with an operator port; yields its ready info and the socket it streams
    to as its (silent) GCS."""
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(0.2)
    ready = tmp_path / "uas1.ready"
    err = open(tmp_path / "uas1.stderr", "w")  # noqa: SIM115 (closed in the finally below)
    cmd = [sys.executable, "-m", "uas_sim", "--id", "1", "--gcs", f"127.0.0.1:{gcs.getsockname()[1]}"]
    cmd += ["--scenario", str(_scenario_file(tmp_path)), "--ready-file", str(ready), "--on-ground"]
    cmd += ["--operator-port", "0", "--idle-exit-s", "60", *extra]
    proc = subprocess.Popen(cmd, cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err)
    try:
        deadline = time.monotonic() + scaled_s(30)
        while not ready.exists():
            assert proc.poll() is None, (tmp_path / "uas1.stderr").read_text()
            assert time.monotonic() < deadline, "vehicle not ready"
            time.sleep(0.02)
        yield json.loads(ready.read_text()), gcs
    finally:
        proc.terminate()
        proc.wait(timeout=scaled_s(10))
        err.close()
        gcs.close()
    assert "Traceback" not in (tmp_path / "uas1.stderr").read_text()


class _Tool:
    """A plain pymavlink operator on its own socket."""

    def __init__(self, target: tuple[str, int]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.target = target
        self.mav = mavcommon.MAVLink(None, srcSystem=OPERATOR[0], srcComponent=OPERATOR[1])
        self.rx = mavcommon.MAVLink(None)
        self.rx.robust_parsing = True
        self.seen: list[Any] = []
        self.pending: list[Any] = []

    def send(self, msg: Any) -> None:
        self.sock.sendto(msg.pack(self.mav), self.target)

    def until(self, match: Callable[[Any], bool], timeout_s: float = 5.0) -> Any | None:
        """The next message received that satisfies ``match`` (None after the bound)."""
        deadline = time.monotonic() + scaled_s(timeout_s)
        while True:
            while self.pending:
                m = self.pending.pop(0)
                self.seen.append(m)
                if match(m):
                    return m
            if time.monotonic() > deadline:
                return None
            try:
                data, _ = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            self.pending += [m for m in self.rx.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]

    def command(self, command: int, *params: float, as_int: bool = False) -> Any:
        """Send one command (COMMAND_INT or COMMAND_LONG); return its COMMAND_ACK."""
        p = [*params, *[0.0] * (7 - len(params))]
        if as_int:
            x, y = int(round(p[4] * 1e7)), int(round(p[5] * 1e7))
            msg = self.mav.command_int_encode(1, 1, mavcommon.MAV_FRAME_GLOBAL_INT, command, 0, 0, *p[:4], x, y, p[6])
        else:
            msg = self.mav.command_long_encode(1, 1, command, 0, *p)
        self.send(msg)
        ack = self.until(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command)
        assert ack is not None, f"no COMMAND_ACK for {command}"
        return ack

    def state(self, want: Callable[[Any, Any], bool], timeout_s: float = 10.0) -> tuple[Any, Any]:
        """Wait for a HEARTBEAT and the EXTENDED_SYS_STATE after it that satisfy ``want``."""
        deadline = time.monotonic() + scaled_s(timeout_s)
        hb = None
        while time.monotonic() < deadline:
            m = self.until(lambda m: m.get_type() in ("HEARTBEAT", "EXTENDED_SYS_STATE"), 1.0)
            if m is None:
                continue
            if m.get_type() == "HEARTBEAT":
                hb = m
            elif hb is not None and want(hb, m):
                return hb, m
        raise AssertionError(f"state not reached; last heartbeat {hb}")


def _mode(hb: Any) -> str:
    """The mode's name as MAVProxy shows it (pymavlink's PX4 decoding)."""
    return str(mavutil.mode_string_v10(hb))


def test_command_int_is_answered_with_the_requesters_ids_and_flies_the_phases(tmp_path: Path) -> None:
    with _vehicle(tmp_path, "--signing", "off") as (info, _gcs):
        tool = _Tool(("127.0.0.1", info["operator_port"]))
        tool.send(tool.mav.heartbeat_encode(mavcommon.MAV_TYPE_GCS, mavcommon.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        hb, ext = tool.state(lambda hb, ext: True)
        assert hb.autopilot == mavcommon.MAV_AUTOPILOT_PX4 and _mode(hb) == "LOITER"
        assert not hb.base_mode & mavcommon.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.system_status == mavcommon.MAV_STATE_STANDBY and ext.landed_state == md.MAV_LANDED_STATE_ON_GROUND

        # takeoff before arming makes no sense: DENIED, announced, never silence
        ack = tool.command(mavcommon.MAV_CMD_NAV_TAKEOFF, as_int=True)
        assert ack.result == mavcommon.MAV_RESULT_DENIED
        assert (ack.target_system, ack.target_component) == OPERATOR
        text = tool.until(lambda m: m.get_type() == "STATUSTEXT" and "rejected" in m.text)
        assert text is not None and text.severity == mavcommon.MAV_SEVERITY_WARNING
        ack = tool.command(31010, as_int=True)  # MAV_CMD_USER_1: not ours
        assert ack.result == mavcommon.MAV_RESULT_UNSUPPORTED and (ack.target_system, ack.target_component) == OPERATOR

        ack = tool.command(mavcommon.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, as_int=True)
        assert ack.result == mavcommon.MAV_RESULT_ACCEPTED and (ack.target_system, ack.target_component) == OPERATOR
        hb, ext = tool.state(lambda hb, ext: hb.base_mode & mavcommon.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb.system_status == mavcommon.MAV_STATE_ACTIVE and ext.landed_state == md.MAV_LANDED_STATE_ON_GROUND

        assert tool.command(mavcommon.MAV_CMD_NAV_TAKEOFF, as_int=True).result == mavcommon.MAV_RESULT_ACCEPTED
        # climbing (3 m at 3 m/s), then holding there
        hb, ext = tool.state(lambda hb, ext: ext.landed_state == md.MAV_LANDED_STATE_IN_AIR)
        assert _mode(hb) == "LOITER" and hb.system_status == mavcommon.MAV_STATE_ACTIVE
        pos = tool.until(lambda m: m.get_type() == "GLOBAL_POSITION_INT")
        assert pos is not None and math.isclose(pos.relative_alt, ALTITUDE_M * 1000, abs_tol=1)

        # DO_REPOSITION as COMMAND_INT (lat/lon in 1e-7 deg): accepted, holds there
        lat, lon = pos.lat / 1e7, pos.lon / 1e7
        ack = tool.command(
            mavcommon.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, lat + 1e-4, lon, ALTITUDE_M, as_int=True
        )
        assert ack.result == mavcommon.MAV_RESULT_ACCEPTED

        # DO_SET_MODE to PX4's AUTO.RTL, then land
        rtl = md.MODES["AUTO.RTL"]
        ack = tool.command(mavcommon.MAV_CMD_DO_SET_MODE, 1, rtl.main_mode, rtl.sub_mode)
        assert ack.result == mavcommon.MAV_RESULT_ACCEPTED
        hb, _ = tool.state(lambda hb, ext: _mode(hb) == "RTL")
        assert tool.command(mavcommon.MAV_CMD_NAV_LAND, as_int=True).result == mavcommon.MAV_RESULT_ACCEPTED
        hb, ext = tool.state(lambda hb, ext: ext.landed_state == md.MAV_LANDED_STATE_ON_GROUND)
        assert (
            not hb.base_mode & mavcommon.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == mavcommon.MAV_STATE_STANDBY
        )
        texts = [m.text for m in tool.seen + tool.pending if m.get_type() == "STATUSTEXT"]
        assert "Armed" in texts and "Takeoff complete" in texts and any(t.startswith("Landed") for t in texts), texts


def test_an_unsigned_command_on_the_bs_link_is_refused(tmp_path: Path) -> None:
    key = tmp_path / "key"
    key.write_text(generate_key().hex())
    key.chmod(0o600)
    with _vehicle(tmp_path, "--key-file", str(key)) as (info, gcs):
        stranger = _Tool((info["host"], info["port"]))  # the signed BS link, without the key
        for _ in range(3):
            stranger.send(
                stranger.mav.command_long_encode(1, 1, mavcommon.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            )
        assert stranger.until(lambda m: m.get_type() == "COMMAND_ACK", timeout_s=1.5) is None  # no reply at all
        # the vehicle stays disarmed: what it streams to its GCS says so
        rx = mavcommon.MAVLink(None)
        rx.robust_parsing = True
        deadline = time.monotonic() + scaled_s(5)
        beats: list[Any] = []
        while time.monotonic() < deadline and len(beats) < 2:
            try:
                data, _ = gcs.recvfrom(65535)
            except TimeoutError:
                continue
            beats += [m for m in rx.parse_buffer(data) or [] if m.get_type() == "HEARTBEAT"]
        assert beats and all(not b.base_mode & mavcommon.MAV_MODE_FLAG_SAFETY_ARMED for b in beats)
        # the same command on the operator port is accepted
        op = _Tool(("127.0.0.1", info["operator_port"]))
        assert op.command(mavcommon.MAV_CMD_COMPONENT_ARM_DISARM, 1.0).result == mavcommon.MAV_RESULT_ACCEPTED


def test_launch_sitl_opens_the_operator_port(tmp_path: Path) -> None:
    """``launch_sitl(operator_port=P)``, as ``run --operator-port``: the vehicle answers an unsigned
    pymavlink COMMAND_LONG on P (its BS link stays signed), to the requester's ids."""
    from lawn_swipt.kit import launch_sitl
    from lawn_swipt.ports import reserve_udp_port

    with (
        reserve_udp_port() as port,
        launch_sitl(vehicles=1, duration_s=20.0, run_dir=tmp_path / "run", operator_port=port.port) as sitl,
    ):
        assert sitl.operator_addresses == {1: ("127.0.0.1", port.port)}
        tool = _Tool(sitl.operator_addresses[1])
        try:
            ack = tool.command(mavcommon.MAV_CMD_REQUEST_MESSAGE, mavcommon.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            assert ack.result == mavcommon.MAV_RESULT_ACCEPTED
            assert (ack.target_system, ack.target_component) == OPERATOR
            assert tool.until(lambda m: m.get_type() == "AUTOPILOT_VERSION") is not None
        finally:
            tool.sock.close()
