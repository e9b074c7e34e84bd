"""MAVSDK-Python (its C core in the wheel) against real vehicle processes.

* A vehicle on the ground with an operator port: MAVSDK discovers it, reads Hold / disarmed /
  on the ground / armable, arms, takes off, flies it offboard (acceleration setpoints), holds,
  returns and lands it through the operator link (the
  vehicle's BS link stays signed), reading flight mode, armed and landed state in each phase.
* A 2-UAS ``lawn-swipt run`` (lockstep, at most 2x real time) streaming to MAVSDK over
  ``--mavlink-out``: MAVSDK discovers both systems and sees each fly Offboard armed in the air,
  then, after its arrival, Land / landing, then Hold, disarmed on the ground.

Climb and descent run at 3 and 2 m/s on the vehicle's wall clock, so the scenarios fly at 2 m.
Every wait is bounded (tests/waits.py); no assertion is on wall-clock time.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from waits import scaled_s, wait_until

from protocol.keys import generate_key
from protocol.scenario_load import dump_scenario, load_scenario, parse_scenario, scenario_to_dict

pytestmark = pytest.mark.slow
mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.offboard import AccelerationNed, Offboard  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
ALTITUDE_M = 2.0


def _scenario(folder: Path, short: bool = False) -> Path:
    """The paper scenario at 2 m; ``short``: two UAS 39 m and 104 m from their destination."""
    data = scenario_to_dict(load_scenario(None))
    for uas in data["uas"]:
        uas["altitude_m"] = ALTITUDE_M
    if short:
        data["uas"] = data["uas"][:2]
        data["uas"][0]["start_m"] = [30.0, 25.0]
        data["uas"][1]["start_m"] = [70.0, 80.0]
    path = folder / "scenario.yaml"
    path.write_text(dump_scenario(parse_scenario(data)))
    return path


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def _mavsdk(url: str) -> Iterator[Any]:
    m = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    try:
        assert m.add_any_connection(url) == mavsdk.ConnectionResult.SUCCESS
        yield m
    finally:
        m.destroy()


def _eventually(read: Callable[[], Any], want: Callable[[Any], bool], what: str, timeout_s: float = 10.0) -> Any:
    wait_until(lambda: want(read()), timeout_s, what)
    return read()


def test_mavsdk_arms_takes_off_holds_and_lands_a_vehicle_through_the_operator_link(tmp_path: Path) -> None:
    key = tmp_path / "key"
    key.write_text(generate_key().hex())
    key.chmod(0o600)
    ready = tmp_path / "uas1.ready"
    with open(tmp_path / "uas1.stderr", "w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "uas_sim", "--id", "1", "--gcs", f"127.0.0.1:{_free_udp_port()}"]
            + ["--scenario", str(_scenario(tmp_path)), "--ready-file", str(ready), "--key-file", str(key)]
            + ["--on-ground", "--operator-port", "0"],
            cwd=REPO,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=err,
        )
    try:
        wait_until(lambda: ready.exists() or proc.poll() is not None, 30, "the vehicle's ready file")
        port = json.loads(ready.read_text())["operator_port"]
        with _mavsdk(f"udpout://127.0.0.1:{port}") as m:
            system = m.first_autopilot(scaled_s(15.0))
            assert system is not None and system.get_system_id() == 1
            tel, act = Telemetry(system), Action(system)
            mode, armed, landed = tel.flight_mode, tel.armed, tel.landed_state
            # standby on the ground: Hold, disarmed, on the ground, armable
            _eventually(landed, lambda s: s == LandedState.ON_GROUND, "on the ground")
            _eventually(lambda: tel.health().is_armable, bool, "armable")
            assert mode() == FlightMode.HOLD and not armed()
            act.arm()
            _eventually(armed, bool, "armed")
            assert landed() == LandedState.ON_GROUND
            act.takeoff()
            _eventually(landed, lambda s: s in (LandedState.TAKING_OFF, LandedState.IN_AIR), "taking off")
            assert mode() in (FlightMode.TAKEOFF, FlightMode.HOLD) and armed()
            _eventually(landed, lambda s: s == LandedState.IN_AIR, "in the air")
            _eventually(mode, lambda f: f == FlightMode.HOLD, "holding after the takeoff")
            # offboard: MAVSDK streams an acceleration setpoint, then switches the mode
            off = Offboard(system)
            off.set_acceleration_ned(AccelerationNed(0.5, 0.0, 0.0))
            off.start()
            _eventually(mode, lambda f: f == FlightMode.OFFBOARD, "offboard")
            assert off.is_active() and armed() and landed() == LandedState.IN_AIR
            off.stop()
            _eventually(mode, lambda f: f == FlightMode.HOLD, "holding after offboard")
            act.return_to_launch()
            _eventually(mode, lambda f: f == FlightMode.RETURN_TO_LAUNCH, "returning")
            act.hold()
            _eventually(mode, lambda f: f == FlightMode.HOLD, "holding")
            assert armed() and landed() == LandedState.IN_AIR
            act.land()
            _eventually(mode, lambda f: f in (FlightMode.LAND, FlightMode.HOLD), "landing")
            _eventually(landed, lambda s: s == LandedState.ON_GROUND, "landed")
            _eventually(armed, lambda a: not a, "disarmed after the touchdown")
            assert mode() == FlightMode.HOLD
    finally:
        proc.terminate()
        proc.wait(timeout=scaled_s(10))
    assert "Traceback" not in (tmp_path / "uas1.stderr").read_text()


class _Recorder:
    """Every distinct flight mode, armed and landed state MAVSDK reports for one system, in order."""

    def __init__(self, system: Any) -> None:
        self.tel = Telemetry(system)
        self.lock = threading.Lock()
        self.modes: list[FlightMode] = []
        self.armed: list[bool] = []
        self.landed: list[LandedState] = []
        self.tel.subscribe_flight_mode(lambda v, _: self._add(self.modes, FlightMode(v)))
        self.tel.subscribe_armed(lambda v, _: self._add(self.armed, bool(v)))
        self.tel.subscribe_landed_state(lambda v, _: self._add(self.landed, LandedState(v)))

    def _add(self, seq: list, value: Any) -> None:
        with self.lock:
            if not seq or seq[-1] != value:
                seq.append(value)


def _in_order(seq: list, *want: Any) -> bool:
    """``want`` appear in ``seq`` in this order (others may come between)."""
    it = iter(seq)
    return all(any(x == w for x in it) for w in want)


def test_mavsdk_discovers_the_fleet_of_a_run_and_reads_each_phase(tmp_path: Path) -> None:
    port = _free_udp_port()
    with _mavsdk(f"udpin://127.0.0.1:{port}") as m:
        with open(tmp_path / "run.stderr", "w") as err:
            run = subprocess.Popen(
                [sys.executable, "-m", "lawn_swipt", "run", str(_scenario(tmp_path, short=True))]
                + ["--out", str(tmp_path / "run"), "--speedup", "2", "--mavlink-out", f"udpout:127.0.0.1:{port}"],
                cwd=REPO,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=err,
            )
        try:
            recorders: dict[int, _Recorder] = {}

            def discovered() -> bool:
                for system in m.get_systems():
                    k = system.get_system_id()
                    if k not in recorders and system.has_autopilot():
                        recorders[k] = _Recorder(system)
                return len(recorders) == 2

            wait_until(discovered, 30, "MAVSDK to discover both vehicles")
            assert sorted(recorders) == [1, 2]
            assert run.wait(timeout=scaled_s(90)) == 0, (tmp_path / "run.stderr").read_text()
            time.sleep(0.2)  # the last telemetry's callbacks
        finally:
            if run.poll() is None:
                run.terminate()
                run.wait(timeout=scaled_s(15))
        for k, rec in recorders.items():
            with rec.lock:
                modes, armed, landed = list(rec.modes), list(rec.armed), list(rec.landed)
            assert _in_order(modes, FlightMode.OFFBOARD, FlightMode.LAND, FlightMode.HOLD), (k, modes)
            assert _in_order(armed, True, False) and armed[-1] is False, (k, armed)
            assert _in_order(landed, LandedState.IN_AIR, LandedState.LANDING, LandedState.ON_GROUND), (k, landed)
            assert FlightMode.UNKNOWN not in modes[1:], (k, modes)
