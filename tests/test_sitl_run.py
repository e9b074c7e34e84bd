"""SITL acceptance: ``lawn-swipt run`` with real processes, real UDP on 127.0.0.1 and real MCAP.

Runs in this file (all lockstep, all on ephemeral ports):

* one default run of the paper scenario, shared by the module (``default_run``);
* one 20 s run of the scenario with a 5 % block-error target (``lossy_run``), for the decode
  statistics, and two 8 s runs of it with the same seed, for determinism;
* one short run whose telemetry is also forwarded to a plain pymavlink listener;
* one default run in which UAS 2's process is SIGKILLed mid-flight;
* one bare vehicle process that this test talks to as a third-party GCS;
* one run whose GCS is frozen (SIGSTOP), for ``SitlRun.wait``'s timeout.

pymavlink is used here directly, as an outside MAVLink tool would use it (its own ``common``
dialect, which knows nothing of our LAWN_* messages), next to the project's own codec.
"""

from __future__ import annotations

import json
import math
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from flight_records import commanded_records, first_seen_ns, lost_to_a_kill_s
from pymavlink.dialects.v20 import common as mavcommon
from waits import scaled_s

from lawn_swipt.cli import main as cli_main
from lawn_swipt.launch import LaunchError, RunOptions, SitlRun
from logs.reader import open_run
from logs.recorder import MAVLINK_ENCODING
from logs.records import DecisionRecord, LinkDrawRecord
from logs.summary import summarise_run
from protocol.frames import GeodeticOrigin
from protocol.mavlink import MESSAGE_ID_RANGE, load_dialect
from protocol.scenario_load import dump_scenario, load_scenario, with_overrides

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
LOSSY_EPS = 0.05
#: a truth record's state at the start of its slot (its input, wind and battery are of the slot)
_STATE = ("slot", "x_m", "y_m", "theta_rad", "v_mps")


def _cli_run(out: Path, *extra: str) -> int:
    return cli_main(["run", "--out", str(out), *extra])


def _lossy_scenario_file(folder: Path) -> Path:
    """The paper scenario with a 5 % error target and no SE floor: R_req = D/l sets g_min, eps ~ 5 %."""
    scenario = with_overrides(load_scenario(None), {"link.target_eps": LOSSY_EPS, "link.se_threshold_bps_hz": 0.0})
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "lossy.yaml"
    path.write_text(dump_scenario(scenario), "utf-8")
    return path


def _values(run: Any, topic: str) -> list[tuple[int, Any]]:
    return [(r.log_time_ns, r.value) for r in run.messages([topic])]


def _udp_listener() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.1)
    return sock


def _parse_common(data: bytes, parser: Any) -> list[Any]:
    """The messages of one datagram as plain pymavlink (common.xml) sees them (ours: ``UNKNOWN_<id>``)."""
    out = []
    for msg in parser.parse_buffer(data) or []:
        if msg.get_type() != "BAD_DATA":
            out.append(msg)
    return out


# ---------------------------------------------------------------------------------------- runs


@pytest.fixture(scope="module")
def default_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("default") / "run"
    assert _cli_run(out) == 0
    return out


@pytest.fixture(scope="module")
def lossy_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("lossy")


@pytest.fixture(scope="module")
def lossy_run(lossy_dir: Path) -> Path:
    out = lossy_dir / "run"
    assert _cli_run(out, str(_lossy_scenario_file(lossy_dir)), "--duration", "20") == 0
    return out


# ---------------------------------------------------------------------------------------- 1


def test_default_run_arrives_clear_of_every_nfz_with_finished_logs(default_run: Path) -> None:
    summary = summarise_run(default_run)
    scenario = load_scenario(None)
    assert summary.finished and summary.end_reason == "all arrived"
    assert set(summary.files) == {"gcs", *(f"uas{u.id}" for u in scenario.uas)}
    assert all(f["finished"] and f["error"] is None for f in summary.files.values()), summary.files
    assert [u.uas_id for u in summary.uas] == [u.id for u in scenario.uas]
    for u in summary.uas:
        assert u.arrived and not u.lost, u
        assert u.min_clearance_m >= 0.0, (u.uas_id, u.clearance_m)
        assert u.commands_sent > 0 and u.commands_decoded > 0
    assert not list(default_run.glob("*.partial"))


def test_default_run_mavlink_frames_decode_with_pymavlink(default_run: Path) -> None:
    run = open_run(default_run)
    ours = load_dialect()  # the project's dialect module, pymavlink's generated code
    plain = mavcommon.MAVLink(None)
    plain.robust_parsing = True  # an outside tool: skip what common.xml does not define
    lo, hi = MESSAGE_ID_RANGE
    datagrams = frames = standard = 0
    kinds: dict[str, set[str]] = {}
    for f in run.files:
        assert not f.dialect_mismatch and f.mavlink_stats.rejected == 0, (f.process, f.mavlink_stats)
    for rec in run.messages():
        if rec.message_encoding != MAVLINK_ENCODING:
            continue
        datagrams += 1
        parser = ours.MAVLink(None)  # one parser per datagram: a datagram holds whole frames
        msgs = parser.parse_buffer(rec.data) or []
        assert msgs and parser.buf_len() == 0, rec.topic  # every byte consumed by complete frames
        assert all(m.get_type() != "BAD_DATA" for m in msgs), rec.topic
        assert [m.get_type() for m in msgs] == [m.get_type() for m in rec.value]  # same as the project codec
        frames += len(msgs)
        kinds.setdefault(rec.process, set()).update(m.get_type() for m in msgs)
        for m in _parse_common(rec.data, plain):  # common.xml: ours come out as UNKNOWN_<id>, the rest decode
            unknown = m.get_type().startswith("UNKNOWN_")
            msg_id = int(m.get_type()[len("UNKNOWN_") :]) if unknown else m.get_msgId()
            assert unknown == (lo <= msg_id <= hi), m.get_type()
            standard += not unknown
    assert frames >= datagrams > 1000
    assert standard > 0
    for k in (1, 2, 3):
        assert {"HEARTBEAT", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "LAWN_LINK_REPORT"} <= kinds[f"uas{k}"]
    assert {"HEARTBEAT", "LAWN_SLOT_COMMAND", "LAWN_LINK_REPORT"} <= kinds["gcs"]


# ---------------------------------------------------------------------------------------- 2


def test_decode_failures_match_the_true_error_probability(lossy_run: Path) -> None:
    run = open_run(lossy_run)
    summary = summarise_run(lossy_run)
    assert summary.finished
    draws = [r.value for k in (1, 2, 3) for r in run.messages([f"/uas{k}/link"])]
    assert all(not d["tx_config_missing"] for d in draws)
    eps = np.array([d["eps"] for d in draws])
    failures = sum(1 for d in draws if not d["decoded"])
    assert len(draws) == 3 * 200
    # The draw: decoded iff U >= eps with U ~ U(0,1) independent per (seed, UAS, slot), so the
    # failure count is Poisson-binomial with mean sum(eps) and variance sum(eps (1 - eps)).
    # Its normal approximation (~30 expected failures) makes |obs - mean| >= 4 sigma a 6e-5
    # event: a false alarm essentially never, while a biased draw shows up.
    mean, sigma = float(eps.sum()), float(np.sqrt(np.sum(eps * (1.0 - eps))))
    assert 20.0 < mean < 40.0  # the override really puts eps near 5 %
    assert abs(failures - mean) < 4.0 * sigma, (failures, mean, sigma)
    # and each failure is exactly the draw rule
    assert all(d["decoded"] == (d["uniform"] >= d["eps"]) for d in draws)
    assert sum(u.decode_failures for u in summary.uas) == failures


def test_gcs_predicted_eps_agrees_with_the_vehicles_true_eps(lossy_run: Path) -> None:
    run = open_run(lossy_run)
    predicted = {(d.slot, u.id): u for d in run.records(DecisionRecord, "gcs") for u in d.uas}
    n = 0
    for k in (1, 2, 3):
        for d in run.records(LinkDrawRecord, f"uas{k}"):
            p = predicted[(d.slot, k)]
            # Same formulas on both ends; the vehicle evaluates them at its true position and
            # with the beams as sent, the GCS at LOCAL_POSITION_NED's float32 position and its
            # float64 beams: inputs agree to float32 rounding (2^-24 ~ 6e-8 relative). The SINR
            # is a smooth ratio of beam-gain sums, allow 1e-5 relative (~170 float32 ulps, for
            # cancellation in the interference sums). eps = Q(x), x = (ln(1+g) - R ln 2) sqrt(l/V):
            # d ln eps / d ln g = (phi/Q)(x) * g sqrt(l/V)/(1+g) ~ 2.1 * 12 ~ 25 at eps 5 %, l 1024,
            # so 1e-5 on g is <= 2.5e-4 on eps; allow 1e-3.
            assert d.sinr == pytest.approx(p.sinr, rel=1e-5), (k, d.slot)
            assert d.eps == pytest.approx(p.eps, rel=1e-3), (k, d.slot)
            assert d.eps == pytest.approx(LOSSY_EPS, rel=0.05)  # the optimiser meets the target, g = g_min
            n += 1
    assert n == 600


# ---------------------------------------------------------------------------------------- 3


def test_same_seed_gives_identical_decisions_and_draws(lossy_dir: Path) -> None:
    scenario = _lossy_scenario_file(lossy_dir)
    runs = []
    for name in ("seed_a", "seed_b"):
        out = lossy_dir / name
        assert _cli_run(out, str(scenario), "--duration", "8", "--seed", "11") == 0
        runs.append(open_run(out))
    a, b = runs
    decisions = _values(a, "/gcs/decision")
    assert len(decisions) == 80
    assert decisions == _values(b, "/gcs/decision")
    failures = 0
    for k in (1, 2, 3):
        draws = _values(a, f"/uas{k}/link")
        assert len(draws) == 80
        assert draws == _values(b, f"/uas{k}/link")
        # the truth of the 80 commanded slots, and the state the last ended in: a vehicle not yet
        # stopped when the GCS ends flies failsafe hold slots (wall-clock timing, not the flight)
        ta, tb = (commanded_records(r, f"/uas{k}/truth", 8.0) for r in (a, b))
        assert len(ta) == 80 and ta == tb
        ends = [next(v for _, v in _values(r, f"/uas{k}/truth") if v["slot"] == 80) for r in (a, b)]
        assert [ends[0][f] for f in _STATE] == [ends[1][f] for f in _STATE], k
        failures += sum(1 for _, d in draws if not d["decoded"])
    # ~12 failures expected (240 draws at 5 %; P(none) = 0.95^240 ~ 5e-6): the failure path
    # (hold, controller reset) is part of what repeats
    assert failures > 0


# ---------------------------------------------------------------------------------------- 4


def test_plain_pymavlink_listener_sees_every_vehicle(tmp_path: Path) -> None:
    scenario = load_scenario(None)
    origin = GeodeticOrigin(scenario.origin.lat_deg, scenario.origin.lon_deg, scenario.origin.alt_m)
    sock = _udp_listener()
    port = sock.getsockname()[1]
    parser = mavcommon.MAVLink(None)
    parser.robust_parsing = True
    got: list[tuple[float, Any]] = []  # (wall time, message) in arrival order
    stop = threading.Event()

    def listen() -> None:
        while not stop.is_set():
            try:
                data, _ = sock.recvfrom(65535)
            except TimeoutError:
                continue
            got.extend((time.monotonic(), m) for m in _parse_common(data, parser))

    thread = threading.Thread(target=listen, daemon=True)
    thread.start()
    try:
        with SitlRun(
            scenario, tmp_path / "run", RunOptions(duration_s=5.0, mavlink_out=(f"udpout:127.0.0.1:{port}",))
        ) as run:
            spawns = dict(run.spawns)
            assert run.wait(timeout_s=scaled_s(60)) == 0
    finally:
        stop.set()
        thread.join(5)
        sock.close()
    log = open_run(tmp_path / "run")
    truth = {k: next(r.value for r in log.messages([f"/uas{k}/truth"]) if r.value["slot"] == 0) for k in (1, 2, 3)}
    first: dict[tuple[int, str], tuple[int, Any]] = {}
    for i, (_, m) in enumerate(got):
        first.setdefault((m.get_srcSystem(), m.get_type()), (i, m))
    for k in (1, 2, 3):
        for kind in ("HEARTBEAT", "GLOBAL_POSITION_INT"):
            assert (k, kind) in first, (k, kind, sorted(first))
        # streamed from the first poll, before any slot is flown (no GCS needed to be seen): the
        # first HEARTBEAT and position arrive before anything of simulated time after 0 (one
        # sender's datagrams keep their order on loopback)
        assert first[(k, "GLOBAL_POSITION_INT")][1].time_boot_ms == 0
        flown = next(i for i, (_, m) in enumerate(got) if m.get_srcSystem() == k and getattr(m, "time_boot_ms", 0) > 0)
        assert first[(k, "HEARTBEAT")][0] < flown and first[(k, "GLOBAL_POSITION_INT")][0] < flown, k
    # only the vehicles are forwarded, not the GCS, and only common-dialect messages (no UNKNOWN_<id>)
    assert {m.get_srcSystem() for _, m in got} == {1, 2, 3}
    assert not any(m.get_type().startswith("UNKNOWN_") for _, m in got)
    by_sys: dict[int, dict[str, list[Any]]] = {}
    for _, m in got:
        by_sys.setdefault(m.get_srcSystem(), {}).setdefault(m.get_type(), []).append(m)
    for u in scenario.uas:
        msgs = by_sys[u.id]
        # GLOBAL_POSITION_INT: inside the 500 m airspace around the origin (1e-7 deg ~ 1 cm), at
        # the UAS's altitude but for the last, sent on touchdown at the end of the run
        *flying, landed = msgs["GLOBAL_POSITION_INT"]
        for g in msgs["GLOBAL_POSITION_INT"]:
            x, y, alt = origin.to_plane(g.lat * 1e-7, g.lon * 1e-7, g.alt * 1e-3)
            assert -1.0 <= x <= 501.0 and -1.0 <= y <= 501.0, (u.id, x, y)
        for g in flying:
            _, _, alt = origin.to_plane(g.lat * 1e-7, g.lon * 1e-7, g.alt * 1e-3)
            assert alt == pytest.approx(u.altitude_m, abs=0.01) and g.relative_alt == round(u.altitude_m * 1000)
        assert (landed.relative_alt, landed.vx, landed.vy) == (0, 0, 0), landed
        # NOTES 7: LOCAL_POSITION_NED x = north = paper y, y = east = paper x, z = -altitude
        lpn = msgs["LOCAL_POSITION_NED"][0]  # sent before the first slot: the spawn state
        x0, y0, theta0, v0 = spawns[u.id]  # the launcher spawns each UAS on its reference's first state
        assert (x0, y0) == pytest.approx(u.start_m, abs=1e-6)
        assert lpn.x == pytest.approx(y0, abs=1e-3) and lpn.y == pytest.approx(x0, abs=1e-3)  # float32 of ~500 m
        assert lpn.z == pytest.approx(-u.altitude_m)
        spawn = truth[u.id]  # the vehicle's own truth record of slot 0: state and wind at spawn
        assert (spawn["x_m"], spawn["y_m"], spawn["theta_rad"], spawn["v_mps"]) == (x0, y0, theta0, v0)
        ground_east = v0 * math.cos(theta0) + spawn["wind_mps"][0]
        ground_north = v0 * math.sin(theta0) + spawn["wind_mps"][1]
        assert (lpn.vx, lpn.vy) == pytest.approx((ground_north, ground_east), abs=1e-4)  # float32 of ~10 m/s
        att = msgs["ATTITUDE"][0]  # yaw clockwise from north, theta counter-clockwise from east
        assert math.remainder(att.yaw - (math.pi / 2 - theta0), 2 * math.pi) == pytest.approx(0.0, abs=1e-6)
        # and every LOCAL_POSITION_NED matches the GLOBAL_POSITION_INT of the same instant
        glob = {g.time_boot_ms: g for g in msgs["GLOBAL_POSITION_INT"]}
        matched = 0
        for p in msgs["LOCAL_POSITION_NED"]:
            g = glob.get(p.time_boot_ms)
            if g is None:
                continue
            x, y, _ = origin.to_plane(g.lat * 1e-7, g.lon * 1e-7, g.alt * 1e-3)
            assert (x, y) == pytest.approx((p.y, p.x), abs=0.02)  # lat/lon quantised to ~1.1 cm
            matched += 1
        assert matched >= 10


# ---------------------------------------------------------------------------------------- 5


def test_killed_vehicle_is_lost_and_the_others_arrive(tmp_path: Path) -> None:
    scenario = load_scenario(None)
    run_dir = tmp_path / "run"
    killed_at: list[int] = []
    with SitlRun(scenario, run_dir, RunOptions()) as run:

        def progress(n: int, total: int) -> None:
            if n >= 150 and not killed_at:  # 15 s of flight, well before UAS 2 arrives (~53 s)
                run.kill_vehicle(2)
                killed_at.append(n)

        status = run.wait(progress, timeout_s=scaled_s(120))
        assert run.vehicles[2].returncode == -signal.SIGKILL
    assert status == 0 and killed_at
    summary = summarise_run(run_dir)
    by_id = {u.uas_id: u for u in summary.uas}
    assert by_id[2].lost and not by_id[2].arrived
    for k in (1, 3):
        assert by_id[k].arrived and not by_id[k].lost, by_id[k]
        assert by_id[k].min_clearance_m >= 0.0
    assert summary.end_reason == "all arrived or lost"
    assert summary.files["gcs"]["finished"] and summary.files["uas1"]["finished"] and summary.files["uas3"]["finished"]
    assert not summary.files["uas2"]["finished"]  # SIGKILLed: its .partial file is still readable
    run_log = open_run(run_dir)
    commanded = [(r.value["slot"], [u["id"] for u in r.value["uas"]]) for r in run_log.messages(["/gcs/decision"])]
    kill = killed_at[0]
    dropped = next(slot for slot, ids in commanded if 2 not in ids)  # first slot without UAS 2
    assert dropped >= kill  # it was commanded until it was killed ...
    after = [ids for slot, ids in commanded if slot >= dropped]
    assert after and all(2 not in ids for ids in after)  # ... never after it was marked lost ...
    assert sum(1 in ids for ids in after) > 100 and sum(3 in ids for ids in after) > 100  # ... the others were
    # The GCS waits report_timeout_s = 2 s per slot for a silent vehicle and marks it lost after
    # lost_after_s = 3 s of silence: the second unanswered slot, so at most 2 slots are commanded
    # after the last report the GCS received from UAS 2.
    reports = [
        m.slot
        for r in run_log.messages(["/gcs/mavlink/rx/uas2"])
        for m in r.value
        if m.get_type() == "LAWN_LINK_REPORT"
    ]
    assert reports == list(range(len(reports))) and dropped - reports[-1] <= 3, (dropped, reports[-1])
    # UAS 2's own .partial file misses at most the last flush interval (0.5 s of wall time),
    # as the GCS saw it answer (see lost_to_a_kill_s: orderings of logged instants, not speed)
    uas2 = [r.value["slot"] for r in run_log.messages(["/uas2/link"])]
    assert uas2 == list(range(len(uas2)))
    seen = first_seen_ns(run_log.messages(["/gcs/mavlink/rx/uas2"]), "LAWN_LINK_REPORT")
    assert lost_to_a_kill_s(uas2[-1], seen) <= 0.0, (uas2[-1], max(seen))


# ---------------------------------------------------------------------------------------- 6


def _last(messages: list[Any], kind: str) -> Any:
    """The last message of type ``kind``."""
    return [m for m in messages if m.get_type() == kind][-1]


def _recv_until(
    sock: socket.socket, parser: Any, want: str, timeout_s: float = 5.0, match: Any = lambda m: True
) -> list[Any]:
    """Every message received until a datagram brings one of type ``want`` satisfying ``match``."""
    out: list[Any] = []
    deadline = time.monotonic() + scaled_s(timeout_s)
    while time.monotonic() < deadline:
        try:
            data, _ = sock.recvfrom(65535)
        except TimeoutError:
            continue
        batch = _parse_common(data, parser)  # a datagram may carry several frames: keep them all
        out.extend(batch)
        if any(m.get_type() == want and match(m) for m in batch):
            return out
    raise AssertionError(f"no {want} within {scaled_s(timeout_s):.0f} s; got {[m.get_type() for m in out]}")


def test_vehicle_answers_a_third_party_gcs(tmp_path: Path) -> None:
    sock = _udp_listener()
    port = sock.getsockname()[1]
    ready, stderr = tmp_path / "uas1.ready", tmp_path / "uas1.stderr"
    with open(stderr, "w") as err:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "uas_sim",
                "--id",
                "1",
                "--gcs",
                f"127.0.0.1:{port}",
                "--ready-file",
                str(ready),
                "--idle-exit-s",
                "30",
                "--signing",
                "off",  # under `required` no unsigned request is answered
            ],
            cwd=REPO,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=err,
        )
    try:
        deadline = time.monotonic() + scaled_s(30)
        while not ready.exists():
            assert proc.poll() is None, stderr.read_text()
            assert time.monotonic() < deadline
            time.sleep(0.02)
        info = json.loads(ready.read_text())
        vehicle = (info["host"], int(info["port"]))
        gcs = mavcommon.MAVLink(None, srcSystem=255, srcComponent=190)
        gcs.robust_parsing = True
        rx = mavcommon.MAVLink(None)
        rx.robust_parsing = True

        def send(msg: Any) -> None:
            sock.sendto(msg.pack(gcs), vehicle)

        hello = _recv_until(sock, rx, "HEARTBEAT")  # the vehicle streams to --gcs before any GCS speaks
        beat = _last(hello, "HEARTBEAT")
        assert beat.get_srcSystem() == 1 and beat.type == mavcommon.MAV_TYPE_QUADROTOR

        send(
            gcs.command_long_encode(
                1, 1, mavcommon.MAV_CMD_REQUEST_MESSAGE, 0, mavcommon.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0
            )
        )
        got = _recv_until(sock, rx, "AUTOPILOT_VERSION")
        acks = [m for m in got if m.get_type() == "COMMAND_ACK" and m.command == mavcommon.MAV_CMD_REQUEST_MESSAGE]
        assert [a.result for a in acks] == [mavcommon.MAV_RESULT_ACCEPTED]
        assert _last(got, "AUTOPILOT_VERSION").capabilities & mavcommon.MAV_PROTOCOL_CAPABILITY_MAVLINK2

        unknown = 31010  # MAV_CMD_USER_1: not a command this vehicle implements
        send(gcs.command_long_encode(1, 1, unknown, 0, 0, 0, 0, 0, 0, 0, 0))
        got = _recv_until(sock, rx, "COMMAND_ACK", match=lambda m: m.command == unknown)
        ack = [m for m in got if m.get_type() == "COMMAND_ACK" and m.command == unknown]
        assert [a.result for a in ack] == [mavcommon.MAV_RESULT_UNSUPPORTED] and mavcommon.MAV_RESULT_UNSUPPORTED == 3

        send(gcs.param_request_list_encode(1, 1))
        params: dict[str, Any] = {}
        deadline = time.monotonic() + scaled_s(5)
        while time.monotonic() < deadline and (not params or len(params) < next(iter(params.values())).param_count):
            for m in _recv_until(sock, rx, "PARAM_VALUE"):
                if m.get_type() == "PARAM_VALUE":
                    params[m.param_id] = m
        assert params and len(params) == next(iter(params.values())).param_count
        assert sorted(p.param_index for p in params.values()) == list(range(len(params)))
        assert params["MAV_SYS_ID"].param_value == 1.0

        send(gcs.mission_request_list_encode(1, 1))
        got = _recv_until(sock, rx, "MISSION_COUNT")
        count = _last(got, "MISSION_COUNT")
        assert count.count == 0 and count.target_system == 255 and count.get_srcSystem() == 1
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        sock.close()
    assert proc.returncode == 0, stderr.read_text()


# ---------------------------------------------------------------------------------------- launcher


def test_wait_timeout_holds_for_a_silent_gcs(tmp_path: Path) -> None:
    """A wedged GCS (alive, printing nothing) must not block ``SitlRun.wait`` past its timeout."""
    with SitlRun(load_scenario(None), tmp_path / "run", RunOptions(duration_s=30.0)) as run:
        assert run.gcs is not None
        run.gcs.send_signal(signal.SIGSTOP)
        t0 = time.monotonic()
        with pytest.raises(LaunchError, match="did not finish within 1 s"):
            run.wait(timeout_s=1.0)
        # killed by the watchdog; the bound only says wait() did not hang on the silent GCS
        assert time.monotonic() - t0 < 1.0 + scaled_s(9.0) and run.gcs.poll() is not None


def test_run_refuses_an_out_that_is_a_file_or_an_earlier_run(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """A bad --out is a one-line user error (exit 2) naming the path; nothing is launched or overwritten."""
    a_file = tmp_path / "notes.txt"
    a_file.write_text("mine")
    assert _cli_run(a_file) == 2
    err = capsys.readouterr().err
    assert "is a file" in err and str(a_file) in err and "Traceback" not in err
    assert a_file.read_text() == "mine"
    earlier = tmp_path / "earlier"
    earlier.mkdir()
    (earlier / "gcs.mcap").write_bytes(b"x")
    assert _cli_run(earlier) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert sorted(p.name for p in earlier.iterdir()) == ["gcs.mcap"]
