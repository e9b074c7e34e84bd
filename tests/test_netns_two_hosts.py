"""The GCS and the vehicles on two "hosts": two network namespaces joined by a veth pair.

The test makes both namespaces and the pair itself, gives the ends 10.254.213.1/30 (GCS)
and 10.254.213.2/30 (vehicles) -- a private /30 that exists only inside these namespaces, the
host's own interfaces are not touched -- runs the GCS in one and every vehicle in the other
(``ip netns exec`` as the command prefix; nothing on loopback can join them), and compares
the run with the loopback run of the same seed: the same summary and the same truth. The
namespaces (and with them the pair) are deleted in a ``finally``. Without the rights to make
namespaces (not root, no CAP_SYS_ADMIN, no ``ip``) the test is skipped and says why.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from lawn_swipt.kit import launch_sitl
from logs.reader import open_run
from logs.summary import summarise_run

pytestmark = pytest.mark.slow

GCS_IP, VEHICLE_IP, PREFIX_LEN = "10.254.213.1", "10.254.213.2", 30
SEED, DURATION_S = 6, 4.0
#: a truth record's state at the start of its slot (its input, wind and battery are of the slot)
_STATE = ("slot", "x_m", "y_m", "theta_rad", "v_mps")


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20)


@pytest.fixture(scope="module")
def two_hosts() -> Iterator[tuple[str, str]]:
    """Namespaces (gcs, vehicles) joined by a veth pair; skipped where they cannot be made."""
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command (iproute2): cannot make network namespaces")
    tag = str(os.getpid())
    gcs_ns, veh_ns = f"lawn-gcs-{tag}", f"lawn-veh-{tag}"
    gcs_if, veh_if = f"lwg{tag}"[:15], f"lwv{tag}"[:15]
    made: list[str] = []
    try:
        for ns in (gcs_ns, veh_ns):
            r = _ip("netns", "add", ns)
            if r.returncode != 0:
                pytest.skip(
                    f"cannot create a network namespace here (`ip netns add` needs root or "
                    f"CAP_SYS_ADMIN): {r.stderr.strip()}"
                )
            made.append(ns)
        steps = [
            ("link", "add", gcs_if, "type", "veth", "peer", "name", veh_if),
            ("link", "set", gcs_if, "netns", gcs_ns),
            ("link", "set", veh_if, "netns", veh_ns),
            ("-n", gcs_ns, "addr", "add", f"{GCS_IP}/{PREFIX_LEN}", "dev", gcs_if),
            ("-n", veh_ns, "addr", "add", f"{VEHICLE_IP}/{PREFIX_LEN}", "dev", veh_if),
            ("-n", gcs_ns, "link", "set", gcs_if, "up"),
            ("-n", veh_ns, "link", "set", veh_if, "up"),
            ("-n", gcs_ns, "link", "set", "lo", "up"),
            ("-n", veh_ns, "link", "set", "lo", "up"),
        ]
        for step in steps:
            r = _ip(*step)
            if r.returncode != 0:
                _ip("link", "del", gcs_if)  # if it never left this namespace
                pytest.skip(f"cannot set up the veth pair (`ip {' '.join(step)}`): {r.stderr.strip()}")
        yield gcs_ns, veh_ns
    finally:
        for ns in made:  # deleting a namespace deletes its end of the pair, and so the pair
            _ip("netns", "del", ns)


#: the summary's figures that measure the machine, not the flight (wall and CPU time per slot)
TIMING = ("slot_time_s", "slot_cpu_s", "cpu_over_dt")


def _netns_inode(pid: int) -> int:
    return os.stat(f"/proc/{pid}/ns/net").st_ino


def _comparable(summary: Any) -> dict[str, Any]:
    """The summary without what depends on the wall clock, the CPU or the directory: slot
    compute times (wall and CPU, and the count of slots whose CPU exceeded dt), and per-file
    message counts (a vehicle says hello every 0.2 s of wall time until the GCS first commands
    it, so how many hello datagrams each file holds is timing, not flight)."""
    d = summary.as_dict()
    for key in ("run_dir", *TIMING):
        d.pop(key, None)
    d["files"] = {name: {k: v for k, v in f.items() if k != "messages"} for name, f in d["files"].items()}
    return d


@pytest.fixture(scope="module")
def loopback_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The reference: the same seed and duration, every process on 127.0.0.1."""
    run_dir = tmp_path_factory.mktemp("loopback") / "run"
    with launch_sitl(vehicles=3, seed=SEED, duration_s=DURATION_S, run_dir=run_dir, monitor=False) as loop:
        assert loop.wait_for_end(120) == 0
    return run_dir


def _same_flight(a_dir: Path, b_dir: Path) -> None:
    """Same summary, and the flight itself record by record (lockstep: a function of the seed alone)."""
    a, b = summarise_run(a_dir), summarise_run(b_dir)
    assert a.finished and a.end_reason == "duration reached" and a.slots == round(DURATION_S / 0.1)
    assert _comparable(a) == _comparable(b)
    ra, rb = open_run(a_dir), open_run(b_dir)
    for topic in ("/gcs/decision", "/uas1/link"):
        va = [r.value for r in ra.messages([topic])]
        assert va and va == [r.value for r in rb.messages([topic])], topic
    # the truth while the GCS flew it and the state its last slot ended in: after the run a
    # vehicle the launcher has not stopped yet may fly failsafe hold slots (wall-clock timing)
    n = round(DURATION_S / 0.1)
    for k in (1, 2, 3):
        ta, tb = ([r.value for r in run.messages([f"/uas{k}/truth"]) if r.value["slot"] <= n] for run in (ra, rb))
        assert len(ta) == len(tb) == n + 1, k
        assert ta[:n] == tb[:n] and [ta[n][f] for f in _STATE] == [tb[n][f] for f in _STATE], k


def test_gcs_and_vehicles_in_two_namespaces_fly_the_loopback_flight(
    two_hosts: tuple[str, str], loopback_run: Path, tmp_path: Path
) -> None:
    gcs_ns, veh_ns = two_hosts
    with launch_sitl(
        vehicles=3,
        seed=SEED,
        duration_s=DURATION_S,
        run_dir=tmp_path / "netns",
        monitor=False,
        gcs_bind=f"{GCS_IP}:0",
        vehicle_bind_host=VEHICLE_IP,
        gcs_command_prefix=("ip", "netns", "exec", gcs_ns),
        vehicle_command_prefix=("ip", "netns", "exec", veh_ns),
    ) as split:
        ep = split.endpoints
        assert ep.gcs[0] == GCS_IP and {a[0] for a in ep.vehicles.values()} == {VEHICLE_IP}
        procs = split.processes
        # each process really lives in its namespace (the pid is the Python process: `ip netns
        # exec` execs it, so SIGTERM reaches it and every log is finished)
        assert _netns_inode(procs["gcs"].pid) == os.stat(f"/run/netns/{gcs_ns}").st_ino
        assert all(_netns_inode(procs[f"uas{k}"].pid) == os.stat(f"/run/netns/{veh_ns}").st_ino for k in (1, 2, 3))
        assert _netns_inode(os.getpid()) not in {os.stat(f"/run/netns/{n}").st_ino for n in (gcs_ns, veh_ns)}
        assert split.wait_for_end(120) == 0
    _same_flight(tmp_path / "netns", loopback_run)


def test_cli_gcs_on_one_host_and_fleet_on_the_other(
    two_hosts: tuple[str, str], loopback_run: Path, tmp_path: Path
) -> None:
    """As two machines would run it: ``python -m gcs_bs`` on one, ``lawn-swipt fleet`` on the
    other, each with its own run directory; the logs merged afterwards fly the loopback flight."""
    from protocol.keys import generate_key, write_key_file
    from protocol.scenario_load import dump_scenario, load_scenario

    gcs_ns, veh_ns = two_hosts
    key = write_key_file(tmp_path / "run.key", generate_key())
    scenario = tmp_path / "three.yaml"
    base = load_scenario(None)
    scenario.write_text(dump_scenario(base), "utf-8")
    port = 14600  # the GCS namespace is fresh: nothing else can hold a port in it
    gcs_dir, fleet_dir, merged = tmp_path / "gcs-host", tmp_path / "fleet-host", tmp_path / "merged"
    gcs_dir.mkdir()
    with open(gcs_dir / "gcs.stderr", "w") as err:
        gcs = subprocess.Popen(
            [
                "ip",
                "netns",
                "exec",
                gcs_ns,
                sys.executable,
                "-m",
                "gcs_bs",
                "--scenario",
                str(scenario),
                "--seed",
                str(SEED),
                "--duration",
                str(DURATION_S),
                "--bind",
                f"{GCS_IP}:{port}",
                "--run-dir",
                str(gcs_dir),
                "--key-file",
                str(key),
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=err,
        )
    try:
        fleet = subprocess.run(
            [
                "ip",
                "netns",
                "exec",
                veh_ns,
                sys.executable,
                "-m",
                "lawn_swipt.cli",
                "fleet",
                str(scenario),
                "--gcs",
                f"{GCS_IP}:{port}",
                "--bind",
                VEHICLE_IP,
                "--out",
                str(fleet_dir),
                "--seed",
                str(SEED),
                "--key-file",
                str(key),
                "--idle-exit",
                "2",
            ],
            capture_output=True,
            text=True,
            timeout=120,
            stdin=subprocess.DEVNULL,
        )
        assert gcs.wait(timeout=60) == 0, (gcs_dir / "gcs.stderr").read_text()
    finally:
        if gcs.poll() is None:
            gcs.kill()
            gcs.wait()
    assert fleet.returncode == 0, fleet.stderr
    lines = fleet.stdout.splitlines()
    assert [ln.split()[1] for ln in lines] == ["1", "2", "3"] and all(f"on {VEHICLE_IP}:" in ln for ln in lines)
    merged.mkdir()
    for f in [gcs_dir / "gcs.mcap", *(fleet_dir / f"uas{k}.mcap" for k in (1, 2, 3))]:
        shutil.copy(f, merged / f.name)
    # Under the launcher the vehicles are stopped when the GCS ends; a standalone fleet flies on in
    # failsafe hold until --idle-exit. So the flight is compared while the GCS flew it: every
    # decision, every draw, and the truth up to the state the last commanded slot ended in.
    ra, rb = open_run(merged), open_run(loopback_run)
    assert ra.finished
    n = round(DURATION_S / 0.1)
    assert [r.value for r in ra.messages(["/gcs/decision"])] == [r.value for r in rb.messages(["/gcs/decision"])]
    # the station's own summary, less wall-clock slot times and the parser's byte counts (the
    # vehicles' hellos before the first command come every 0.2 s of wall time, see _comparable)
    sa, sb = ([r.value for r in run.messages(["/gcs/summary"])][-1] for run in (ra, rb))
    timing = (*TIMING, "parser")
    assert {k: v for k, v in sa.items() if k not in timing} == {k: v for k, v in sb.items() if k not in timing}
    for k in (1, 2, 3):
        ta, tb = ([r.value for r in run.messages([f"/uas{k}/truth"]) if r.value["slot"] <= n] for run in (ra, rb))
        assert len(ta) == len(tb) == n + 1
        assert ta[:n] == tb[:n] and [ta[n][f] for f in _STATE] == [tb[n][f] for f in _STATE], k
        la = [r.value for r in ra.messages([f"/uas{k}/link"]) if r.value["slot"] < n]
        assert la == [r.value for r in rb.messages([f"/uas{k}/link"])], k
