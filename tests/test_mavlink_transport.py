"""UDP transport over real sockets on 127.0.0.1 with ephemeral ports, and endpoint strings."""

from __future__ import annotations

import socket
import sys
import time

import pytest
from waits import scaled_s

from protocol.mavlink import EndpointError, LinkReport, MavCodec, SlotCommand, UdpEndpoint, UdpTransport, parse_endpoint


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("udpin:127.0.0.1:0", UdpEndpoint("udpin", "127.0.0.1", 0)),
        ("udpout:localhost:14550", UdpEndpoint("udpout", "localhost", 14550)),
        ("udpin:0.0.0.0:14551", UdpEndpoint("udpin", "0.0.0.0", 14551)),
        ("udpout:[::1]:5760", UdpEndpoint("udpout", "::1", 5760)),
    ],
)
def test_parse_endpoint(text: str, expected: UdpEndpoint) -> None:
    assert parse_endpoint(text) == expected
    assert parse_endpoint(str(expected)) == expected


@pytest.mark.parametrize(
    "text",
    [
        "tcp:127.0.0.1:5760",
        "udpin:127.0.0.1",
        "udpin::14550",
        "udpout:127.0.0.1:0",
        "udpin:host:99999",
        "udpin:h:x",
        "udpout:::1:5",
        "udpin:[::1]5",
    ],
)
def test_bad_endpoints_are_user_errors(text: str) -> None:
    with pytest.raises(EndpointError):
        parse_endpoint(text)


def _recv_within(transport: UdpTransport, n: int, timeout_s: float = 2.0) -> list[tuple[bytes, tuple[str, int]]]:
    got: list[tuple[bytes, tuple[str, int]]] = []
    deadline = time.monotonic() + scaled_s(timeout_s)  # bounds the wait only
    while len(got) < n and time.monotonic() < deadline:
        if transport.wait(deadline - time.monotonic()):
            got.extend(transport.recv_all())
    return got


def test_commands_and_reports_over_real_udp() -> None:
    gcs_codec, uas_codec = MavCodec(255, 190), MavCodec(1, 1)
    with UdpTransport.from_endpoint("udpin:127.0.0.1:0") as uas:
        port = uas.local_address[1]
        assert port != 0 and uas.recv_all() == []  # non-blocking: nothing waiting, no wait
        with UdpTransport.from_endpoint(f"udpout:127.0.0.1:{port}") as gcs:
            frames = [
                gcs_codec.encode_slot_command(SlotCommand(1, k, 0, 0.1, 0.2, 0.5, 1.7, 1e-3, 256)) for k in range(50)
            ]
            for f in frames:
                assert gcs.sendto(f)
            got = _recv_within(uas, len(frames))
            assert [d for d, _ in got] == frames  # loopback keeps order and loses nothing at this rate
            assert all(addr == gcs.local_address for _, addr in got)
            slots = [m.slot for d, _ in got for m in uas_codec.parse_datagram(d).messages]
            assert slots == list(range(50))
            # udpin replies to whoever sent last
            report = LinkReport(0, 0, 0, True, 12.0, 2.0**-13, 2.0**-20, 2.0**-17, 44000.0, 0.5)  # float32-exact values
            assert uas.peer == gcs.local_address and uas.sendto(uas_codec.encode_link_report(report))
            back = _recv_within(gcs, 1)
            assert LinkReport.from_message(gcs_codec.parse_datagram(back[0][0]).messages[0]) == report
            assert gcs.datagrams_sent == 50 and uas.datagrams_received == 50


def test_bind_conflict_and_missing_peer_are_user_errors() -> None:
    with UdpTransport(("127.0.0.1", 0)) as first:
        with pytest.raises(EndpointError):
            UdpTransport(first.local_address)
        with pytest.raises(EndpointError):
            first.sendto(b"x")  # udpin that has heard from nobody has no peer


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SO_RXQ_OVFL is Linux's")
def test_kernel_drops_at_a_full_receive_queue_are_counted() -> None:
    """Every datagram sent to a socket on loopback is either read or dropped by the kernel at
    the receive queue, and the transport counts the drops (SO_RXQ_OVFL): read + dropped = sent."""
    rx = UdpTransport(recv_buffer_bytes=4096)  # the kernel's minimum-ish buffer: a few datagrams fit
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            sent = 500
            for n in range(sent):
                tx.sendto(n.to_bytes(4, "little") * 25, rx.local_address)
            got = rx.recv_all()  # the few that fit; the count rides on the next datagram queued
            tx.sendto(b"last", rx.local_address)
            assert rx.wait(scaled_s(5))
            got += rx.recv_all()
        assert rx.kernel_dropped > 0
        assert len(got) + rx.kernel_dropped == sent + 1
    finally:
        rx.close()
