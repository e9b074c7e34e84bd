"""A run ends like a flight: the GCS's signed LAWN_END_OF_RUN lands and disarms every vehicle,
which finishes its log and exits 0 by itself; the summary counts the commanded slots only;
an unsigned end of run is refused under ``--signing required``; a hand-started GCS with
``lawn-swipt fleet`` summarises as ``lawn-swipt run`` does. (Signals to the launcher:
tests/test_errors.py.)"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lawn_swipt.kit import launch_sitl
from logs.reader import RunLog, open_run
from logs.records import CountersRecord, FailsafeRecord, LandedRecord, SummaryRecord, TruthRecord
from logs.summary import summarise_run
from protocol import load_scenario
from protocol.keys import generate_key, load_signing_key, signing_config, write_key_file
from protocol.mavlink import GCS_COMPONENT_ID, GCS_SYSTEM_ID, MavCodec, UdpTransport, load_dialect
from uas_sim import telemetry as tm
from uas_sim.vehicle import VehicleConfig, VehicleSim

ROOT = Path(__file__).resolve().parents[1]
#: generous bounds for a loaded 2-core machine (nothing asserts on how long it took)
PROCESS_WAIT_S = 60.0


def _last_tx(run: RunLog, uas_id: int) -> dict[str, object]:
    """The last message of each type a vehicle sent its GCS (from its own MCAP tx frames)."""
    last: dict[str, object] = {}
    for rec in run.messages([f"/uas{uas_id}/mavlink/tx/gcs"]):
        for msg in rec.value:
            last[msg.get_type()] = msg
    return last


def test_a_lockstep_run_ends_with_every_vehicle_landed_and_exited(tmp_path: Path) -> None:
    with launch_sitl(run_dir=tmp_path / "run", seed=7, duration_s=3.0, monitor=False) as sitl:
        assert sitl.wait_for_end(timeout_s=300) == 0
        vehicles = {k: p for k, p in sitl.processes.items() if k != "gcs"}
        # each vehicle ends by itself (landed): no signal is sent before these waits return
        statuses = {k: p.wait(timeout=PROCESS_WAIT_S) for k, p in vehicles.items()}
        key = sitl.key_file
    assert statuses == {"uas1": 0, "uas2": 0, "uas3": 0}
    run_dir = tmp_path / "run"
    assert not list(run_dir.glob("*.partial"))
    run = open_run(run_dir)
    assert all(f.finished and f.error is None for f in run.files), run.files
    station = run.records(SummaryRecord, "gcs")[-1]
    assert station.end_reason == "duration reached" and station.slots == 30
    assert station.end_acknowledged == (1, 2, 3)
    assert key is not None
    src = load_signing_key(str(key))
    assert src is not None
    # the GCS's end of run is signed with the run's key (a fresh verifier accepts it as signed)
    verifier = MavCodec(1, 1, signing=signing_config(src.key, "required", link_id=1, dialect=load_dialect()))
    ends = [
        rx
        for rec in run.messages(["/gcs/mavlink/tx/uas1"])
        for rx in verifier.parse_datagram(rec.data).received
        if rx.name == "LAWN_END_OF_RUN"
    ]
    assert ends and all(rx.signed for rx in ends) and ends[0].message.slot == 30
    summary = summarise_run(run_dir)
    for k in (1, 2, 3):
        last = _last_tx(run, k)
        hb, ext = last["HEARTBEAT"], last["EXTENDED_SYS_STATE"]
        assert hb.base_mode & tm.MAV_MODE_FLAG_SAFETY_ARMED == 0, hb  # type: ignore[attr-defined]
        assert hb.system_status == tm.MAV_STATE_STANDBY, hb  # type: ignore[attr-defined]
        assert ext.landed_state == tm.MAV_LANDED_STATE_ON_GROUND, ext  # type: ignore[attr-defined]
        assert last["LAWN_END_OF_RUN_ACK"].slot == 30  # type: ignore[attr-defined]
        assert run.records(LandedRecord, f"uas{k}") == [
            LandedRecord(30, 30, "duration reached", run.records(LandedRecord, f"uas{k}")[0].position_m)
        ]
        assert not run.records(FailsafeRecord, f"uas{k}")
        assert run.records(CountersRecord, f"uas{k}")[-1].failsafe_events == 0
        # no slot flown after the end: the last truth record is the final state at slot 30
        truth = run.records(TruthRecord, f"uas{k}")
        assert max(r.slot for r in truth) == 30 and truth[-1].final
        u = next(u for u in summary.uas if u.uas_id == k)
        assert u.slots == 31  # slots 0..29 flown and the state after the last one


def test_end_of_run_is_obeyed_only_signed_and_fresh_under_required(tmp_path: Path) -> None:
    key = generate_key()
    d = load_dialect()
    transport = UdpTransport()
    gcs = UdpTransport()
    try:
        config = VehicleConfig(
            load_scenario(),
            1,
            7,
            gcs.local_address,
            signing=signing_config(key, "required", link_id=1, dialect=d),
        )
        sim = VehicleSim(config, transport)
        sim.started = True  # flying (its clock set), as after a first command
        fields = {"target_system": 1, "target_component": 1, "slot": 12, "reason": 2}
        unsigned = MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID).encode("LAWN_END_OF_RUN", **fields)
        sim.handle_datagram(unsigned, gcs.local_address)
        assert not sim.landed and not sim.stop_requested
        assert sim.codec.stats.unsigned_rejected == 1
        other = MavCodec(
            GCS_SYSTEM_ID, GCS_COMPONENT_ID, signing=signing_config(generate_key(), "required", link_id=0, dialect=d)
        )
        sim.handle_datagram(other.encode("LAWN_END_OF_RUN", **fields), gcs.local_address)  # a wrong key
        assert not sim.landed and sim.codec.stats.bad_signature == 1
        signer = MavCodec(
            GCS_SYSTEM_ID, GCS_COMPONENT_ID, signing=signing_config(key, "required", link_id=0, dialect=d)
        )
        frame = signer.encode("LAWN_END_OF_RUN", **fields)
        sim.handle_datagram(frame, gcs.local_address)
        assert sim.landed and sim.stop_requested
        sim.handle_datagram(frame, gcs.local_address)  # the same frame again: a replay
        assert sim.codec.stats.replayed == 1
        assert gcs.wait(5.0)
        got = [rx for data, _ in gcs.recv_all() for rx in signer.parse_datagram(data).received]
        names = [rx.name for rx in got]
        assert names.count("LAWN_END_OF_RUN_ACK") == 1 and all(rx.signed for rx in got)
        hb = next(rx.message for rx in got if rx.name == "HEARTBEAT")
        assert hb.base_mode & tm.MAV_MODE_FLAG_SAFETY_ARMED == 0 and hb.system_status == tm.MAV_STATE_STANDBY
        sim.check_failsafe()  # landed: no failsafe however long the GCS is silent
        assert not sim.failsafe and sim.counters.failsafe_events == 0
    finally:
        transport.close()
        gcs.close()


@pytest.mark.slow
def test_hand_started_gcs_with_a_fleet_summarises_as_run(tmp_path: Path) -> None:
    """``python -m gcs_bs`` + ``lawn-swipt fleet`` for 3 s: the fleet ends by itself once the GCS
    ends the run (every vehicle landed), and the summary is the one of ``run --duration 3``."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)}
    key = write_key_file(tmp_path / "run.key", generate_key())
    hand = tmp_path / "hand"
    hand.mkdir()
    ready = tmp_path / "gcs.ready"
    gcs = subprocess.Popen(
        [sys.executable, "-m", "gcs_bs", "--seed", "7", "--duration", "3", "--run-dir", str(hand)]
        + ["--ready-file", str(ready), "--key-file", str(key)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    fleet = None
    try:
        for _ in range(int(PROCESS_WAIT_S / 0.05)):
            if ready.exists() or gcs.poll() is not None:
                break
            time.sleep(0.05)
        assert ready.exists(), gcs.communicate()
        port = json.loads(ready.read_text())["port"]
        fleet = subprocess.run(
            [sys.executable, "-m", "lawn_swipt", "fleet", "--gcs", f"127.0.0.1:{port}", "--out", str(hand)]
            + ["--seed", "7", "--key-file", str(key)],
            capture_output=True,
            text=True,
            env=env,
            timeout=300,
        )
        assert gcs.wait(timeout=PROCESS_WAIT_S) == 0
    finally:
        if gcs.poll() is None:
            gcs.kill()
            gcs.wait()
    assert fleet.returncode == 0, fleet.stderr
    launched = tmp_path / "launched"
    done = subprocess.run(
        [sys.executable, "-m", "lawn_swipt", "run", "--out", str(launched), "--seed", "7", "--duration", "3"]
        + ["--key-file", str(key)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    a, b = summarise_run(hand), summarise_run(launched)
    assert a.finished and b.finished and a.slots == b.slots == 30
    for ua, ub in zip(a.uas, b.uas, strict=True):
        # lockstep, the same seed and spawns: the same flight, so the same figures exactly
        assert (ua.slots, ua.rmse_m, ua.max_error_m) == (ub.slots, ub.rmse_m, ub.max_error_m)
    run = open_run(hand)
    assert all(run.records(LandedRecord, f"uas{k}") for k in (1, 2, 3))


def _state(pid: int) -> str | None:
    """The /proc state letter of a process, None once it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text[text.rindex(")") + 2]


_KIT_SCRIPT = """
import sys
from lawn_swipt.kit import launch_sitl
from lawn_swipt.signals import Terminated, exit_status

try:
    with launch_sitl(run_dir=sys.argv[1], vehicles=2, lockstep=False, duration_s=60, monitor=False) as sitl:
        print(" ".join(str(p.pid) for p in sitl.processes.values()), flush=True)
        sitl.wait_for_end(300)
except Terminated as exc:
    sys.exit(exit_status(exc))
"""


def test_sigterm_to_a_program_inside_launch_sitl_stops_its_run(tmp_path: Path) -> None:
    """The kit's context manager turns SIGTERM into a KeyboardInterrupt (``Terminated``): the
    block is left, every process stopped (the vehicles landed by the GCS), every log finished."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)}
    run_dir = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-c", _KIT_SCRIPT, str(run_dir)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert proc.stdout is not None
        pids = [int(p) for p in proc.stdout.readline().split()]
        assert len(pids) == 3, proc.communicate()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=PROCESS_WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 143, err
    for pid in pids:  # children of the program, waited for by it: gone (or at most a zombie being reaped)
        assert _state(pid) in (None, "Z"), pid
    assert not list(run_dir.glob("*.partial"))
    run = open_run(run_dir)
    assert all(f.finished for f in run.files) and len(run.files) == 3
    assert run.records(SummaryRecord, "gcs")[-1].end_acknowledged == (1, 2)
