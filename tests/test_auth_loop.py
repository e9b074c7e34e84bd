"""Authentication and range checks at both ends, one attack at a time, in process.

Each test drives a real :class:`~uas_sim.vehicle.VehicleSim` or :class:`~gcs_bs.station.Station`
(real UDP sockets on 127.0.0.1, signing ``required`` with a test key) with one attack of
issue 16's list and asserts that the state the attack targets is unchanged and that the
rejection is counted by its kind. The closed-loop version (a lockstep SITL run under all
of them, compared with a clean run record by record) is in ``test_security_signing.py``.
"""

from __future__ import annotations

import math
import socket
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from gcs_bs.station import Station, StationConfig
from logs.records import CountersRecord, JsonRecord, TruthRecord
from logs.summary import RunSummary, UasSummary, format_summary
from protocol.keys import signing_config
from protocol.mavlink import MavCodec, SigningConfig, SlotCommand, TxConfig, UdpTransport, load_dialect
from protocol.mavlink.signing import FUTURE_WINDOW_TICKS, SignatureVerdict, SignatureVerifier
from protocol.scenario_load import load_scenario
from uas_sim.vehicle import VehicleConfig, VehicleSim

KEY = bytes(range(32))
T0 = 10**12  # a fixed "now" for the verifier's clock (10 us ticks)
_NAN = float("nan")


class _Records:
    """A RecordSink that keeps the records (the vehicle's log, without a file)."""

    def __init__(self) -> None:
        self.records: list[JsonRecord] = []

    def write_mavlink(self, direction: str, peer: str, data: bytes, log_time_ns: int) -> None:
        pass

    def write_json(self, *args: Any, **kwargs: Any) -> None:
        pass

    def write_record(self, record: JsonRecord, log_time_ns: int) -> None:
        self.records.append(record)

    def maybe_flush(self) -> None:
        pass


def _cmd(target: int, slot: int, **kw: Any) -> SlotCommand:
    base: dict[str, Any] = dict(
        target_system=target,
        slot=slot,
        time_usec=0,
        u1_mps2=0.5,
        u2_mps2=-0.5,
        alpha=0.5,
        rate_bits_per_use=0.5,
        target_eps=1e-3,
        blocklength=976,
    )
    base.update(kw)
    return SlotCommand(**base)


def _required(link_id: int, base_ticks: int | None = None) -> SigningConfig:
    return signing_config(KEY, "required", link_id=link_id, dialect=load_dialect(), base_ticks=base_ticks)


@pytest.fixture
def vehicle() -> Iterator[tuple[VehicleSim, MavCodec, socket.socket, _Records]]:
    """A started vehicle 1 (its first signed command flown) and the GCS's signed codec and socket."""
    gcs_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs_sock.bind(("127.0.0.1", 0))
    gcs_sock.settimeout(0.5)
    transport = UdpTransport()
    log = _Records()
    config = VehicleConfig(load_scenario(), 1, 7, gcs_sock.getsockname(), signing=_required(1))
    sim = VehicleSim(config, transport, log)  # type: ignore[arg-type]
    gcs = MavCodec(255, 190, signing=_required(0))
    sim.handle_datagram(gcs.encode_slot_command(_cmd(1, 0)), gcs_sock.getsockname())
    assert sim.started and sim.next_slot == 1
    try:
        yield sim, gcs, gcs_sock, log
    finally:
        transport.close()
        gcs_sock.close()


def _replies(sock: socket.socket) -> list[str]:
    """The message names in every datagram waiting at ``sock``."""
    codec = MavCodec(255, 190)
    names: list[str] = []
    sock.settimeout(0.2)
    while True:
        try:
            data, _ = sock.recvfrom(65535)
        except TimeoutError:
            return names
        names += [r.name for r in codec.parse_datagram(data).received]


# ------------------------------------------------------------------------------ signing streams


def _frames(ticks: int, n: int, link_id: int = 0) -> list[bytes]:
    tx = MavCodec(255, 190, signing=SigningConfig(KEY, link_id=link_id, initial_timestamp_ticks=ticks))
    return [tx.encode_slot_command(_cmd(1, k)) for k in range(n)]


def _check(v: SignatureVerifier, frame: bytes) -> SignatureVerdict:
    return v.check(frame, True, 0, 255, 190)


def test_a_frame_beyond_the_future_window_is_refused_and_one_inside_it_locks_nothing_out() -> None:
    verifier = SignatureVerifier(_required(1), clock_ticks=lambda: T0)
    genuine = _frames(T0 - 30 * 100_000, 200)  # a lockstep counter stream: behind the clock
    assert _check(verifier, genuine[0]) is SignatureVerdict.ACCEPT_SIGNED
    # one frame stamped now + 55 s on the same stream: refused, counted as future
    assert _check(verifier, _frames(T0 + 55 * 100_000, 1)[0]) is SignatureVerdict.REJECT_FUTURE
    # one inside the window (now + 9 s) is authentic and accepted, but the genuine frames
    # after it (lower timestamps) still are too: it holds one place of the replay window
    poisoned = _frames(T0 + FUTURE_WINDOW_TICKS - 100_000, 1)[0]
    assert _check(verifier, poisoned) is SignatureVerdict.ACCEPT_SIGNED
    assert [_check(verifier, f) for f in genuine[1:]] == [SignatureVerdict.ACCEPT_SIGNED] * 199
    # and no frame is ever accepted twice: neither the poisoned one nor any genuine one
    assert _check(verifier, poisoned) is SignatureVerdict.REJECT_REPLAY
    assert {_check(verifier, f) for f in genuine} == {SignatureVerdict.REJECT_REPLAY}


def test_the_gcs_refuses_signed_frames_on_a_link_that_is_not_a_vehicles() -> None:
    cfg = signing_config(KEY, "required", link_id=0, dialect=load_dialect(), peer_link_ids=frozenset({1}))
    rx = MavCodec(255, 190, signing=cfg)
    assert rx.parse_datagram(_frames(T0, 1, link_id=9)[0]).stats.wrong_link == 1
    assert rx.parse_datagram(_frames(T0, 1, link_id=1)[0]).stats.frames == 1


# ------------------------------------------------------------------------------ the vehicle


def test_unsigned_set_message_interval_and_requests_change_nothing_and_get_no_reply(
    vehicle: tuple[VehicleSim, MavCodec, socket.socket, _Records],
) -> None:
    sim, _, gcs_sock, _ = vehicle
    before = dict(sim.services.intervals_s)
    _replies(gcs_sock)
    plain = MavCodec(255, 190)
    frames = [
        plain.encode(
            "COMMAND_LONG",
            target_system=1,
            target_component=1,
            command=511,
            confirmation=0,
            param1=32,
            param2=-1,
            param3=0,
            param4=0,
            param5=0,
            param6=0,
            param7=0,
        ),
        plain.encode("PARAM_REQUEST_LIST", target_system=1, target_component=1),
        plain.encode(
            "PARAM_SET", target_system=1, target_component=1, param_id="LAWN_DT_S", param_value=1.0, param_type=9
        ),
    ]
    for frame in frames:
        sim.handle_datagram(frame, gcs_sock.getsockname())
    assert sim.services.intervals_s == before
    assert _replies(gcs_sock) == []  # no unsigned request draws a reply
    assert sim.codec.stats.unsigned_rejected == 3
    heartbeat = plain.encode(
        "HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3
    )
    sim.handle_datagram(heartbeat, gcs_sock.getsockname())  # the allow-list: parsed, not acted on
    assert sim.counters_record().rejected == {"unsigned_not_applied": 1}


def test_a_tools_heartbeat_is_a_heard_peer_not_dropped_input(
    vehicle: tuple[VehicleSim, MavCodec, socket.socket, _Records],
) -> None:
    """MAVProxy, QGC and MAVSDK send unsigned HEARTBEATs to the outputs they read: counted as heard peers
    (``peer_heartbeats``), not as dropped input; the same unsigned frame from the BS's address still is."""
    sim, _, gcs_sock, _ = vehicle
    before = sim.counters_record().dropped()  # the fixture's first command flew without a side channel
    tool = MavCodec(255, 190)
    heartbeat = tool.encode("HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4,
                            mavlink_version=3)  # fmt: skip
    for _ in range(3):
        sim.handle_datagram(heartbeat, ("127.0.0.1", 9))  # a tool on a telemetry output
    counters = CountersRecord.from_record(sim.counters_record().to_record())
    assert counters.peer_heartbeats == 3 and counters.dropped() == before
    sim.handle_datagram(heartbeat, gcs_sock.getsockname())  # unsigned on the BS link: dropped
    assert sim.counters_record().dropped() == {**before, "unsigned_not_applied": 1}
    assert sim.counters_record().peer_heartbeats == 3
    uas = UasSummary(1, 10, 0.0, 0.0, 1.0, {}, True, 1.0, False, 10, 10, 0, 0.0, 0.0, 0.0, 1.0, {}, peer_heartbeats=3)
    text = format_summary(
        RunSummary("r", True, "duration reached", 10, (uas,), dict.fromkeys(("p50", "p90", "p99", "max"), 0.0))
    )
    assert "dropped input" not in text
    assert "tool heartbeats heard (MAVProxy, QGC, MAVSDK; not dropped): UAS 1 3" in text


@pytest.mark.parametrize("slot", [20_000, 2**32 - 1])
def test_a_far_future_slot_command_is_dropped_and_counted_not_flown(
    vehicle: tuple[VehicleSim, MavCodec, socket.socket, _Records], slot: int
) -> None:
    sim, gcs, gcs_sock, _ = vehicle
    state = sim.truth.state
    sim.handle_datagram(gcs.encode_slot_command(_cmd(1, slot)), gcs_sock.getsockname())
    assert sim.next_slot == 1 and np.array_equal(sim.truth.state, state)
    assert sim.counters_record().rejected == {"far_future_commands": 1}
    # the current slot still flies
    sim.handle_datagram(gcs.encode_slot_command(_cmd(1, 1)), gcs_sock.getsockname())
    assert sim.next_slot == 2


def test_of_commands_queued_while_frozen_only_the_newest_flies(
    vehicle: tuple[VehicleSim, MavCodec, socket.socket, _Records],
) -> None:
    sim, gcs, gcs_sock, _ = vehicle
    addr = sim.transport.local_address
    for n in range(1, 6):  # what a frozen vehicle finds queued when it resumes
        gcs_sock.sendto(gcs.encode_slot_command(_cmd(1, n)), addr)
    for _ in range(20):
        sim.poll(0.05)
        if sim.next_slot == 6:
            break
    c = sim.counters_record()
    assert sim.next_slot == 6 and c.rejected == {"superseded_commands": 4}
    assert c.decoded + c.failed_decodes == 2  # slot 0 and slot 5 were commanded; 1-4 flown as skipped
    assert c.skipped_slots == 4


def _tx_frames(gcs: MavCodec, slot: int, scale: complex) -> bytes:
    nt = 4
    w = np.full((1, nt), scale, dtype=complex)
    cfg = TxConfig(slot, 0, (1,), w, np.zeros((0, nt), dtype=complex), 1.0)  # the header total is not trusted
    return b"".join(gcs.encode_tx_config(cfg))


@pytest.mark.parametrize("bad", [3e38, _NAN, 10.0])
def test_bad_beams_ahead_are_refused_and_do_not_displace_the_genuine_ones(
    vehicle: tuple[VehicleSim, MavCodec, socket.socket, _Records], bad: float
) -> None:
    sim, gcs, gcs_sock, _ = vehicle
    pmax = sim.config.scenario.base_station.pmax_w
    sim.handle_datagram(_tx_frames(gcs, 3, complex(bad, 0.0)), gcs_sock.getsockname())
    assert 3 not in sim._tx
    assert sim.counters_record().rejected == {"bad_tx_config": 1}
    genuine = math.sqrt(pmax / 4) * 0.9
    sim.handle_datagram(_tx_frames(gcs, 3, complex(genuine, 0.0)), gcs_sock.getsockname())
    assert 3 in sim._tx and np.allclose(sim._tx[3].info_beams, genuine, rtol=1e-6)


@pytest.mark.parametrize(
    ("field", "value"),
    [("alpha", -0.1), ("alpha", 1.5), ("rate_bits_per_use", 0.0), ("rate_bits_per_use", 1e6), ("target_eps", 1.0),
     ("blocklength", 0), ("u1_mps2", _NAN)],
)  # fmt: skip
def test_out_of_range_command_fields_are_dropped_and_counted(
    vehicle: tuple[VehicleSim, MavCodec, socket.socket, _Records], field: str, value: float
) -> None:
    sim, gcs, gcs_sock, _ = vehicle
    sim.handle_datagram(gcs.encode_slot_command(_cmd(1, 1, **{field: value})), gcs_sock.getsockname())
    assert sim.next_slot == 1 and sim.counters.out_of_range_commands == 1


def test_a_huge_u_is_clipped_and_logged_as_applied(
    vehicle: tuple[VehicleSim, MavCodec, socket.socket, _Records],
) -> None:
    sim, gcs, gcs_sock, log = vehicle
    # an external acceleration setpoint of +-3.4e38 (finite: accepted), flown in slot 1
    setpoint = gcs.encode(
        "SET_POSITION_TARGET_LOCAL_NED", time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=1,
        type_mask=0b110000111111 & ~(0b111 << 6), x=0, y=0, z=0, vx=0, vy=0, vz=0,
        afx=-3.4e38, afy=3.4e38, afz=0, yaw=0, yaw_rate=0,
    )  # fmt: skip
    sim.handle_datagram(setpoint + gcs.encode_slot_command(_cmd(1, 1)), gcs_sock.getsockname())
    truth = [r for r in log.records if isinstance(r, TruthRecord) and r.slot == 1]
    c = sim.config.scenario.control
    assert truth[0].u_applied_mps2 == (c.u_max_mps2[0], c.u_min_mps2[1])  # (east, north) = (afy, afx), clipped


@pytest.mark.parametrize(
    ("pid", "value", "ptype", "kind"),
    [
        ("LAWN_DT_S", -3.4e38, 9, "param_set_out_of_range"),
        ("LAWN_DT_S", _NAN, 9, "param_set_out_of_range"),
        ("LAWN_DT_S", 0.1, 6, "param_set_out_of_range"),  # INT32: the wrong type
        ("MAV_SYS_ID", 0.0, 9, "param_set_out_of_range"),
        ("MAV_SYS_ID", 2.0, 9, "param_set_read_only"),
        ("NAV_DLL_ACT", 1.5, 9, "param_set_out_of_range"),  # an enumeration: 1, 2 or 3
        ("COM_DL_LOSS_T", 301.0, 9, "param_set_out_of_range"),
        ("NO_SUCH_PARAM", 1.0, 9, "param_set_unknown"),
    ],
)
def test_param_set_is_validated_and_answered_with_param_error(
    vehicle: tuple[VehicleSim, MavCodec, socket.socket, _Records], pid: str, value: float, ptype: int, kind: str
) -> None:
    sim, gcs, gcs_sock, _ = vehicle
    table = sim.link.params
    before = {name: table.get(name) for name in table.names}
    _replies(gcs_sock)
    frame = gcs.encode("PARAM_SET", target_system=1, target_component=1, param_id=pid, param_value=value,
                       param_type=ptype)  # fmt: skip
    sim.handle_datagram(frame, gcs_sock.getsockname())
    assert {name: table.get(name) for name in table.names} == before
    assert _replies(gcs_sock) == ["PARAM_ERROR"]  # never a PARAM_VALUE echoing what was not applied
    assert sim.counters_record().rejected == {kind: 1}


# ------------------------------------------------------------------------------ the GCS


@pytest.fixture(scope="module")
def station() -> Iterator[tuple[Station, UdpTransport]]:
    transport = UdpTransport()
    cfg = signing_config(KEY, "required", link_id=0, dialect=load_dialect(), peer_link_ids=frozenset({1}))
    st = Station(StationConfig(load_scenario(), 7, signing=cfg, controller_worker=False), transport)
    try:
        yield st, transport
    finally:
        transport.close()


def _deliver(st: Station, frames: list[bytes], sock: socket.socket) -> None:
    for f in frames:
        sock.sendto(f, st.transport.local_address)
    before = st.codec.stats.datagrams
    for _ in range(40):
        st.pump(0.05, 0.0)
        if st.codec.stats.datagrams >= before + len(frames):
            return


def test_unsigned_and_stripped_vehicle_frames_change_nothing_at_the_gcs(station: tuple[Station, UdpTransport]) -> None:
    st, _ = station
    with (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as genuine,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as attacker,
    ):
        genuine.bind(("127.0.0.1", 0))
        attacker.bind(("127.0.0.1", 0))
        vehicle = MavCodec(1, 1, signing=_required(1))
        pos = dict(time_boot_ms=0, x=10.0, y=20.0, z=-100.0, vx=1.0, vy=2.0, vz=0.0)
        _deliver(st, [vehicle.encode("LOCAL_POSITION_NED", **pos)], genuine)
        track = st.fleet.tracks[1]
        assert track.address == genuine.getsockname() and track.estimate is not None
        estimate, heard = track.estimate.copy(), track.last_heard_wall_s
        plain = MavCodec(1, 1)
        heartbeat = plain.encode(
            "HEARTBEAT", type=2, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3
        )
        nan_position = plain.encode("LOCAL_POSITION_NED", **{**pos, "x": _NAN, "y": _NAN})
        signed = vehicle.encode("LOCAL_POSITION_NED", **{**pos, "x": 400.0})
        stripped = plain.encode("LOCAL_POSITION_NED", **{**pos, "x": 400.0})  # its signature stripped: plain
        assert signed[: len(stripped) - 2][10:] == stripped[: len(stripped) - 2][10:]  # the same payload
        _deliver(st, [heartbeat, nan_position, stripped], attacker)
        assert track.address == genuine.getsockname()  # no hijack
        assert np.array_equal(track.estimate, estimate) and track.last_heard_wall_s == heard
        assert st.fleet.rejected.get("unsigned_not_applied") == 1  # the HEARTBEAT (allow-listed, not acted on)
        assert st.codec.stats.unsigned_rejected == 2
        # signed but out of range: refused by the tracker, counted
        _deliver(st, [vehicle.encode("LOCAL_POSITION_NED", **{**pos, "x": 3e38})], attacker)
        assert track.address == genuine.getsockname() and np.array_equal(track.estimate, estimate)
        assert st.fleet.rejected.get("bad_position") == 1
        assert st.summary_record().rejected == st.fleet.rejected


def test_link_reports_are_range_checked_and_shown_in_the_summary(station: tuple[Station, UdpTransport]) -> None:
    from protocol.mavlink import LinkReport

    st, _ = station
    st._commanded_slot = 2  # the newest slot this station has commanded
    vehicle = MavCodec(2, 1, signing=_required(1))
    good = LinkReport(2, 200_000, 2, True, 0.5, 1e-3, 1e-6, 1e-5, 4e4, 0.5)
    ahead = LinkReport(9, 900_000, 9, True, 0.5, 1e-3, 1e-6, 1e-5, 4e4, 0.5)  # a slot not yet commanded
    bad_eps = LinkReport(2, 200_000, 2, True, 0.5, 7.0, 1e-6, 1e-5, 4e4, 0.5)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        _deliver(st, [vehicle.encode_link_report(r) for r in (ahead, bad_eps)], sock)
        track = st.fleet.tracks[2]
        assert track.reports == {} and track.address is None
        assert st.fleet.rejected.get("bad_link_report") == 2
        _deliver(st, [vehicle.encode_link_report(good)], sock)
        assert set(track.reports) == {2} and track.address == sock.getsockname()
    assert st.summary_record().rejected["bad_link_report"] == 2


def test_a_vehicle_cut_off_rejoins_a_gcs_far_ahead_without_flying_the_passed_slots() -> None:
    """Frozen (SIGSTOP) for longer than its failsafe time, a vehicle whose GCS is now beyond the
    lead takes the newest queued command's slot as its clock, flying none of the slots that
    passed; in contact, the same far-future command (the attack) never moves its clock."""
    now = [0.0]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs_sock:
        gcs_sock.bind(("127.0.0.1", 0))
        transport = UdpTransport()
        try:
            config = VehicleConfig(load_scenario(), 1, 7, gcs_sock.getsockname(), signing=_required(1))
            sim = VehicleSim(config, transport, wall_s=lambda: now[0])
            gcs = MavCodec(255, 190, signing=_required(0))
            addr = gcs_sock.getsockname()
            sim.handle_datagram(gcs.encode_slot_command(_cmd(1, 0)), addr)
            now[0] = 0.5  # in contact: a command 100 slots ahead is dropped
            sim.handle_datagram(gcs.encode_slot_command(_cmd(1, 100)), addr)
            assert sim.next_slot == 1 and sim.rejected == {"far_future_commands": 1}
            heartbeat = gcs.encode(
                "HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3
            )
            for n in range(1, 41):  # frozen for 4 s: what the GCS sent meanwhile is queued, heartbeats too
                gcs_sock.sendto(heartbeat + gcs.encode_slot_command(_cmd(1, n + 100)), transport.local_address)
            now[0] = 4.5
            state = sim.truth.state
            sim.poll(0.5)
            assert sim.next_slot == 141 and sim.rejected["rejoin_skipped_slots"] == 139
            assert sim.rejected["superseded_commands"] == 39
            assert sim.counters.skipped_slots == 0  # no burst: one slot flown, from where it was
            # one slot flown: at most (max speed + wind) x dt; the 139 passed slots would be ~140 x that
            c, w = sim.config.scenario.control, sim.config.scenario.wind
            one_slot_m = (c.max_speed_mps + math.hypot(*w.mean_mps) + 4 * w.gust_sigma_mps) * sim.dt_s
            assert np.linalg.norm(sim.truth.state[:2] - state[:2]) <= one_slot_m
        finally:
            transport.close()
