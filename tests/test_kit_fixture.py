"""The ``lawn_sitl`` fixture and the Python API: 20 start/teardown cycles with nothing left
behind (checked on /proc, not on the handle's word), options from markers and indirect
parameters, kill/restart of one vehicle, teardown when the test body raises, and port
reservations that never collide.
"""

from __future__ import annotations

import math
import os
import signal
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest
from waits import scaled_s

from lawn_swipt.kit import SitlHandle, launch_sitl
from lawn_swipt.launch import LaunchError
from lawn_swipt.ports import ephemeral_port_range, reserve_udp_port
from logs.reader import open_run

pytestmark = pytest.mark.slow

CYCLES = 20


# ------------------------------------------------------------------------------ /proc probes


def _udp_sockets() -> dict[int, int]:
    """Socket inode -> local port of every UDP socket of this network namespace (/proc/net/udp, udp6)."""
    out = {}
    for name in ("udp", "udp6"):
        path = Path("/proc/net") / name
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            cols = line.split()
            out[int(cols[9])] = int(cols[1].rsplit(":", 1)[1], 16)
    return out


def _udp_ports_held(pids: set[int]) -> set[int]:
    """Local UDP ports of the sockets that processes ``pids`` hold open (their /proc/<pid>/fd).

    Only sockets of this test process or of a process it started can be a leak: a port freed
    by our run and bound again meanwhile by someone else (a parallel xdist worker) is not."""
    inodes = set()
    for pid in pids:
        try:
            fds = list(Path(f"/proc/{pid}/fd").iterdir())
        except OSError:
            continue
        for fd in fds:
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(int(target[8:-1]))
    sockets = _udp_sockets()
    return {sockets[i] for i in inodes if i in sockets}


def _our_children() -> list[tuple[int, str]]:
    """Live (non-zombie) children of this test process that are lawn-swipt processes."""
    me, out = os.getpid(), []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        state, ppid = fields[0], int(fields[1])
        if ppid == me and state != "Z" and ("gcs_bs" in cmd or "uas_sim" in cmd):
            out.append((int(entry.name), cmd))
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] != "Z"


def _ports_of(handle: SitlHandle) -> set[int]:
    ep = handle.endpoints
    ports = {ep.gcs[1], *(a[1] for a in ep.vehicles.values())}
    ports |= {int(e.rsplit(":", 1)[1]) for e in handle._run.options.mavlink_tap}  # the tap's port too
    return ports


@pytest.fixture
def leak_check() -> Iterator[list[SitlHandle]]:
    """Requested before ``lawn_sitl`` so its teardown runs after the SITL's: then nothing of it may remain."""
    handles: list[SitlHandle] = []
    yield handles
    for h in handles:
        assert h.pids and not [p for p in h.pids if _alive(p)], h.pids
        holders = {os.getpid(), *h.pids, *(pid for pid, _ in _our_children())}
        assert not (_ports_of(h) & _udp_ports_held(holders)), _ports_of(h)
        assert not list(h.run_dir.glob("*.partial"))  # every log finished
        assert all(p.returncode == 0 for p in h.processes.values()), {k: p.returncode for k, p in h.processes.items()}
    assert not _our_children()


# ------------------------------------------------------------------------------ 20 cycles


@pytest.mark.lawn_sitl(vehicles=1, duration_s=2.0, seed=5)
@pytest.mark.parametrize("cycle", range(CYCLES))
def test_fixture_starts_and_tears_down_cleanly(cycle: int, leak_check: list[SitlHandle], lawn_sitl: SitlHandle) -> None:
    leak_check.append(lawn_sitl)
    assert lawn_sitl.system_ids == (1,) and lawn_sitl.seed == 5
    assert set(lawn_sitl.endpoints.vehicles) == {1}
    assert all(p.poll() is None for p in lawn_sitl.processes.values())
    # the probe sees them while they run, held by the run's processes and this one (the tap)
    assert _ports_of(lawn_sitl) <= _udp_ports_held({os.getpid(), *lawn_sitl.pids})
    lawn_sitl.wait_for_slot(3, timeout_s=60)
    assert lawn_sitl.vehicle(1).slot >= 3


# ------------------------------------------------------------------------------ options


@pytest.mark.lawn_sitl(vehicles=3, seed=1)  # overridden by the indirect parameter below
@pytest.mark.parametrize(
    "lawn_sitl",
    [{"vehicles": 2, "seed": 9, "duration_s": 1.5, "mavlink_out": 1, "signing_key": bytes(range(32))}],
    indirect=True,
)
def test_indirect_parameters_override_the_marker(leak_check: list[SitlHandle], lawn_sitl: SitlHandle) -> None:
    leak_check.append(lawn_sitl)
    assert lawn_sitl.system_ids == (1, 2) and lawn_sitl.seed == 9
    assert lawn_sitl.key_file is not None and lawn_sitl.key_file.read_text().strip() == bytes(range(32)).hex()
    (out,) = lawn_sitl.mavlink_out
    port = int(out.rsplit(":", 1)[1])
    assert out.startswith("udpout:127.0.0.1:") and port < ephemeral_port_range()[0]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:  # the reserved port is ours to bind
        sock.bind(("127.0.0.1", port))
        sock.settimeout(scaled_s(30))  # bounds the wait only
        data, _ = sock.recvfrom(65535)  # the vehicles stream there
        assert data[0] == 0xFD  # MAVLink 2 magic
    assert lawn_sitl.wait_for_end(60) == 0
    lawn_sitl.stop()
    summary = lawn_sitl.summary()
    assert summary.end_reason == "duration reached"
    assert all(u.commands_decoded > 0 for u in summary.uas)  # signed with the given key, accepted


def test_kill_and_restart_one_vehicle_and_the_gcs(tmp_path: Path) -> None:
    with launch_sitl(vehicles=2, duration_s=60.0, run_dir=tmp_path / "run") as sitl:  # stopped long before
        sitl.wait_for_slot(5)
        first = sitl.processes["uas2"].pid
        sitl.kill_vehicle(2)
        assert sitl.processes["uas2"].returncode == -signal.SIGKILL
        sitl.wait_for_slot(10, uas_id=1)  # the BS keeps flying the other one
        address = sitl.restart_vehicle(2)
        assert sitl.processes["uas2"].pid != first and address == sitl.endpoints.vehicles[2]
        sitl.wait_for_slot(sitl.vehicle(1).slot + 5, uas_id=2)  # the new process is commanded again
        gcs_pid = sitl.processes["gcs"].pid
        assert sitl.restart_gcs() == sitl.endpoints.gcs  # a crashed GCS, restarted on the same address
        assert sitl.processes["gcs"].pid != gcs_pid and sitl.gcs_status is None
        resume = min(v.slot for v in (sitl.vehicle(1), sitl.vehicle(2)))
        sitl.wait_for_slot(resume + 10)  # the new GCS resumes both vehicles
        pids = set(sitl.pids)
    assert len(pids) == 5 and not [p for p in pids if _alive(p)]
    kept = sorted(p.name for p in (tmp_path / "run" / "restarts").iterdir())
    assert {"uas2-1.mcap.partial", "gcs-1.mcap.partial"} <= set(kept)  # the SIGKILLed processes' logs, kept apart
    run = open_run(tmp_path / "run")
    assert {f.process for f in run.files} == {"gcs", "uas1", "uas2"} and run.finished


def test_wait_for_arrival_by_telemetry_then_for_the_end(tmp_path: Path) -> None:
    with launch_sitl(vehicles=1, run_dir=tmp_path / "run") as sitl:  # the whole flight (~55 s of sim time)
        sitl.wait_for_arrival(1, timeout_s=120)
        v = sitl.vehicle(1)
        dest, radius = sitl.scenario.uas[0].destination_m, sitl.scenario.stream.arrival_radius_m
        assert math.hypot(v.x_m - dest[0], v.y_m - dest[1]) <= radius
        sitl.wait_for_arrival(timeout_s=120)  # and the GCS ended the run because it arrived
        assert sitl.gcs_status == 0
    (u,) = sitl.summary().uas
    # telemetry after slot n is the state the truth logs as slot n + 1
    assert u.arrived and u.arrival_time_s <= (v.slot + 1) * sitl.scenario.control.dt_s + 1e-9


def test_leaving_the_block_on_an_exception_stops_everything(tmp_path: Path) -> None:
    pids: set[int] = set()
    with (
        pytest.raises(RuntimeError, match="test body failed"),
        launch_sitl(vehicles=1, duration_s=30.0, run_dir=tmp_path / "run") as sitl,
    ):
        pids = set(sitl.pids)
        sitl.wait_for_slot(2)
        raise RuntimeError("test body failed")
    assert pids and not [p for p in pids if _alive(p)]
    assert not _our_children()
    summary = sitl.summary()
    assert summary.finished and summary.end_reason == "stopped"  # SIGTERM: the GCS finished its log


def test_user_errors_are_launch_errors(tmp_path: Path) -> None:
    with pytest.raises(LaunchError, match="vehicles=7"), launch_sitl(vehicles=7, run_dir=tmp_path / "a"):
        pass
    with pytest.raises(LaunchError, match="signing"), launch_sitl(signing="sometimes", run_dir=tmp_path / "b"):
        pass
    assert not _our_children()


def test_port_reservations_are_exclusive_and_released() -> None:
    held = [reserve_udp_port() for _ in range(20)]
    try:
        ports = [r.port for r in held]
        lo, _ = ephemeral_port_range()
        assert len(set(ports)) == len(ports) and all(p < lo for p in ports)
        assert all(r.lock_path.read_text() == str(os.getpid()) for r in held)
    finally:
        for r in held:
            r.release()
    assert not any(r.lock_path.exists() for r in held)


def test_a_stale_reservation_of_a_dead_process_is_reclaimed(tmp_path: Path) -> None:
    r = reserve_udp_port()
    r.lock_path.write_text("999999999")  # no such pid (above pid_max)
    try:
        again = reserve_udp_port(start=r.port + 1)  # scan from exactly that port
        assert again.port == r.port and again.lock_path.read_text() == str(os.getpid())
    finally:
        r.release()
