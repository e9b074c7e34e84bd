"""The examples under ``examples/`` run as tests, each as its own process (as a user runs them)
against a SITL started by the ``lawn_sitl`` fixture or by the Python API:

* ``watch_fleet.py``: plain pymavlink sees every vehicle, at the positions the truth logs hold;
* ``external_controller.py``: one vehicle flown by SET_POSITION_TARGET_LOCAL_NED setpoints
  (signed), the others by the BS;
* ``mavproxy_router.py``: MAVProxy between the GCS and each vehicle changes nothing of the
  flight (same truth as the direct run of the same seed).
"""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lawn_swipt.kit import SitlHandle, launch_sitl
from logs.reader import open_run
from protocol.frames import GeodeticOrigin

pytestmark = pytest.mark.slow

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _example(name: str, *args: str, timeout_s: float = 120.0) -> dict[str, Any]:
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        stdin=subprocess.DEVNULL,
    )
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    return json.loads(proc.stdout)


def _port(endpoint: str) -> int:
    return int(endpoint.rsplit(":", 1)[1])


def _truth(run_dir: Path, k: int) -> dict[int, dict[str, Any]]:
    return {r.value["slot"]: r.value for r in open_run(run_dir).messages([f"/uas{k}/truth"])}


# Long lockstep runs that the test stops once the example is done: the vehicles must still
# be flying (streaming) when the example's process has started.
@pytest.mark.lawn_sitl(vehicles=3, seed=2, duration_s=60.0, mavlink_out=1)
def test_watch_fleet_sees_every_vehicle_where_it_is(lawn_sitl: SitlHandle) -> None:
    port = _port(lawn_sitl.mavlink_out[0])
    report = _example(
        "watch_fleet.py",
        "--connect",
        f"udpin:127.0.0.1:{port}",
        "--expect",
        "1,2,3",
        "--positions",
        "10",
        "--timeout",
        "60",
    )
    lawn_sitl.stop()
    assert report["complete"] and set(report["systems"]) == {"1", "2", "3"}
    assert report["unknown_frames"] == 0  # --mavlink-out carries common-dialect messages only (by default)
    s = lawn_sitl.scenario
    origin = GeodeticOrigin(s.origin.lat_deg, s.origin.lon_deg, s.origin.alt_m)
    for k in (1, 2, 3):
        seen = report["systems"][str(k)]
        assert seen["mav_type"] == 2 and seen["heartbeats"] >= 1  # MAV_TYPE_QUADROTOR
        assert {"GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "SYS_STATUS"} <= set(seen["types"])
        x, y, _ = origin.to_plane(seen["lat_deg"], seen["lon_deg"], 0.0)
        assert s.airspace.contains(x, y) and seen["relative_alt_m"] == pytest.approx(s.uas_by_id(k).altitude_m)
        # LOCAL_POSITION_NED at time_boot_ms = n * 100 is the state at the start of slot n,
        # the truth record of slot n: NED x = north = paper y, y = east = paper x. Only float32
        # rounding separates them (~3e-5 m at 500 m), allow 1e-3 m.
        ned = seen["local_ned"]
        slot = round(ned["time_boot_ms"] / (1000.0 * s.control.dt_s))
        truth = _truth(lawn_sitl.run_dir, k)[slot]
        assert (ned["x"], ned["y"], ned["z"]) == pytest.approx((truth["y_m"], truth["x_m"], -20.0), abs=1e-3)


@pytest.mark.lawn_sitl(vehicles=3, seed=4, duration_s=60.0, mavlink_out=1)
def test_external_controller_flies_one_vehicle_while_the_bs_flies_the_others(lawn_sitl: SitlHandle) -> None:
    assert lawn_sitl.key_file is not None  # signing is on: setpoints must be signed with the run's key
    goal = (250.0, 300.0)
    report = _example(
        "external_controller.py",
        "--connect",
        f"127.0.0.1:{_port(lawn_sitl.mavlink_out[0])}",
        "--uas",
        "2",
        "--goal",
        f"{goal[0]},{goal[1]}",
        "--seconds",
        "12",
        "--key-file",
        str(lawn_sitl.key_file),
        "--setpoints",
    )
    lawn_sitl.stop()
    sent = report["setpoints"]
    assert report["complete"] and len(sent) >= 100  # one per LOCAL_POSITION_NED: 10 Hz of sim time for 12 s
    # Velocity tracking at 10 m/s from ~250 m away: ~110 m closer in 12 s after a ~50 deg turn;
    # 70 m leaves room for the turn and for slots the BS's command filled in (below).
    assert report["first_distance_m"] - report["last_distance_m"] > 70.0, report
    truth = _truth(lawn_sitl.run_dir, 2)
    # a setpoint from LOCAL_POSITION_NED of time T (slot n's start) can be flown from slot n on;
    # the vehicle gets it as float32 (afx north, afy east) and flies u = (east, north)
    applied = {(float(np.float32(sp["afy"])), float(np.float32(sp["afx"]))) for sp in sent}
    first_slot = round(sent[0]["time_boot_ms"] / 100)
    last_slot = round(sent[-1]["time_boot_ms"] / 100)
    window = [truth[n] for n in range(first_slot + 1, last_slot + 1) if n in truth]
    external = [r for r in window if tuple(r["u_applied_mps2"]) in applied]
    # In lockstep a setpoint holds 0.5 s of sim time (5 slots): only a controller stalled for
    # 5 slots of the BS's pace lets the BS's command through; on a loaded 2-core machine
    # that is rare, require 80 % of the window.
    assert len(window) >= 100 and len(external) >= 0.8 * len(window), (len(external), len(window))
    summary = {u.uas_id: u for u in lawn_sitl.summary().uas}
    # The BS still tracks its references with 1 and 3 (sub-metre, as without the controller);
    # UAS 2 left its reference for the goal.
    assert summary[1].rmse_m < 2.0 and summary[3].rmse_m < 2.0, (summary[1].rmse_m, summary[3].rmse_m)
    assert summary[2].rmse_m > 10.0
    for k in (1, 3):  # nothing but the BS's commands moved the others
        assert not any(tuple(r["u_applied_mps2"]) in applied for r in _truth(lawn_sitl.run_dir, k).values())


@pytest.mark.skipif(
    importlib.util.find_spec("MAVProxy") is None, reason="MAVProxy is not installed (pip install MAVProxy)"
)
def test_mavproxy_between_gcs_and_vehicles_is_transparent(tmp_path: Path) -> None:
    report = _example(
        "mavproxy_router.py", "--vehicles", "2", "--duration", "3", "--seed", "4", "--run-dir", str(tmp_path / "via")
    )
    assert report["gcs_status"] == 0 and report["end_reason"] == "duration reached" and report["slots"] == 30
    assert all(report["mavproxy_alive_until_the_end"].values())
    for u in report["uas"]:
        assert not u["lost"] and u["commands_sent"] == u["commands_received"] == 30
    # The same seed flown directly: lockstep makes the flight a function of the seed and of
    # the bytes delivered, so a router that delivers every frame in order changes nothing.
    with launch_sitl(vehicles=2, seed=4, duration_s=3.0, run_dir=tmp_path / "direct") as direct:
        assert direct.wait_for_end(120) == 0
    # The flight is the 30 commanded slots and the state the last one ended in (slot 30's
    # record). After the GCS ends, a vehicle the launcher has not stopped yet enters failsafe
    # hold after 1 s of wall clock and flies more slots on its own clock: how many depends on
    # how fast the machine stops it, so they are not compared. Slot 30's record is such a hold
    # slot or the final state; only its state (not its input, wind or battery after the slot)
    # is the flight's.
    state = ("slot", "x_m", "y_m", "theta_rad", "v_mps")
    for k in (1, 2):
        via, ref = _truth(Path(report["run_dir"]), k), _truth(tmp_path / "direct", k)
        assert set(range(31)) <= via.keys() and set(range(31)) <= ref.keys(), k
        assert all(via[n] == ref[n] for n in range(30)), k
        assert [via[30][f] for f in state] == [ref[30][f] for f in state], k
        assert math.isfinite(via[30]["x_m"])
