"""``--mavlink-out`` endpoints that listen: ``udpin:`` and ``tcpin:``, served by the launcher for every vehicle.

Endpoints are spelled as MAVProxy's ``--out`` spells them (:func:`parse_out_endpoint`):

* ``udpout:HOST:PORT`` (or ``udp:HOST:PORT``, as MAVProxy's ``--out`` reads it): every vehicle
  sends its telemetry there itself (no router);
* ``udpin:HOST:PORT``: the launcher listens there and sends every vehicle's telemetry to the
  address that last sent it a datagram (as pymavlink's ``udpin``); nothing is sent before a
  tool has spoken;
* ``tcpin:HOST:PORT``: the launcher listens for TCP clients and writes every vehicle's frames to
  each (a MAVLink byte stream: frames back to back, as MAVProxy and QGroundControl read TCP).

:class:`MavlinkRouter` is that listener: one UDP *tap* socket that every vehicle streams to
(a ``udpout`` output of each vehicle, so each vehicle numbers the frames of that output itself
and a tool sees no false loss), forwarding each datagram unchanged to the listeners' peers;
what a tool sends back (UDP datagrams, or TCP bytes split into whole MAVLink 1 / 2 frames) goes
to every vehicle from the tap, so a vehicle sees it arrive from its telemetry output and
answers there (read-only requests unsigned, see :mod:`uas_sim.link_services`). A TCP client
that does not read is dropped once :data:`MAX_CLIENT_BACKLOG_BYTES` are queued for it (the
router never blocks a run on a tool). It runs in a daemon thread of the launcher;
:meth:`MavlinkRouter.close` ends it.
"""

from __future__ import annotations

import contextlib
import select
import socket
import threading
from dataclasses import dataclass, field
from typing import Literal

from lawn_swipt.errors import UsageError
from protocol.mavlink import Address, parse_endpoint

__all__ = [
    "MAX_CLIENT_BACKLOG_BYTES",
    "MavlinkRouter",
    "OutEndpoint",
    "parse_out_endpoint",
    "split_frames",
]

OutMode = Literal["udpout", "udpin", "tcpin"]
MAX_CLIENT_BACKLOG_BYTES = 1 << 20
_MAX_TCP_CLIENTS = 16
_V1, _V2 = 0xFE, 0xFD


@dataclass(frozen=True)
class OutEndpoint:
    """A parsed ``--mavlink-out`` endpoint."""

    mode: OutMode
    host: str
    port: int

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.mode}:{host}:{self.port}"


def parse_out_endpoint(text: str) -> OutEndpoint:
    """``udpout:`` / ``udp:`` / ``udpin:`` / ``tcpin:`` ``HOST:PORT`` -> :class:`OutEndpoint` (UsageError if not)."""
    mode, sep, rest = text.strip().partition(":")
    if not sep or mode not in ("udpout", "udp", "udpin", "tcpin"):
        raise UsageError(f"--mavlink-out {text!r}: expected udpout:HOST:PORT, udpin:HOST:PORT or tcpin:HOST:PORT")
    ep = parse_endpoint(f"{'udpin' if mode in ('udpin', 'tcpin') else 'udpout'}:{rest}")  # HOST:PORT rules
    return OutEndpoint("udpout" if mode == "udp" else mode, ep.host, ep.port)  # type: ignore[arg-type]


def split_frames(buf: bytearray) -> list[bytes]:
    """The whole MAVLink frames at the front of ``buf`` (removed from it); bytes before a start
    marker are dropped, a partial frame stays for the next read."""
    frames: list[bytes] = []
    while buf:
        starts = [i for i in (buf.find(bytes([_V2])), buf.find(bytes([_V1]))) if i >= 0]
        if not starts:
            buf.clear()
            break
        del buf[: min(starts)]
        if len(buf) < 3:
            break
        n = buf[1] + (12 + (13 if buf[2] & 0x01 else 0) if buf[0] == _V2 else 8)
        if len(buf) < n:
            break
        frames.append(bytes(buf[:n]))
        del buf[:n]
    return frames


@dataclass
class _Client:
    sock: socket.socket
    inbox: bytearray = field(default_factory=bytearray)
    outbox: bytearray = field(default_factory=bytearray)


def _family(host: str) -> socket.AddressFamily:
    return socket.AF_INET6 if ":" in host else socket.AF_INET


class MavlinkRouter:
    """The launcher's ``udpin:`` / ``tcpin:`` outputs (module doc)."""

    def __init__(self, endpoints: list[OutEndpoint], tap_host: str = "127.0.0.1") -> None:
        self._tap = socket.socket(_family(tap_host), socket.SOCK_DGRAM)
        self._udp: list[socket.socket] = []
        self._listeners: list[socket.socket] = []
        self._clients: list[_Client] = []
        self._last_sender: dict[socket.socket, Address] = {}
        self._vehicles: set[Address] = set()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        try:
            self._tap.bind((tap_host, 0))
            for ep in endpoints:
                if ep.mode == "udpin":
                    s = socket.socket(_family(ep.host), socket.SOCK_DGRAM)
                    self._udp.append(s)
                elif ep.mode == "tcpin":
                    s = socket.socket(_family(ep.host), socket.SOCK_STREAM)
                    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                    self._listeners.append(s)
                else:
                    continue
                try:
                    s.bind((ep.host, ep.port))
                except OSError as exc:
                    raise UsageError(f"--mavlink-out {ep}: cannot listen there: {exc.strerror or exc}") from None
                if ep.mode == "tcpin":
                    s.listen(_MAX_TCP_CLIENTS)
                s.setblocking(False)
        except BaseException:
            self.close()
            raise
        self._tap.setblocking(False)

    @property
    def tap_endpoint(self) -> str:
        """Where the vehicles send this router's telemetry (a ``udpout:`` output of each)."""
        host, port = self._tap.getsockname()[:2]
        return f"udpout:[{host}]:{port}" if ":" in host else f"udpout:{host}:{port}"

    @property
    def endpoints(self) -> list[str]:
        """The bound ``udpin:`` / ``tcpin:`` addresses (a port 0 resolved)."""
        out = []
        for mode, socks in (("udpin", self._udp), ("tcpin", self._listeners)):
            for s in socks:
                host, port = s.getsockname()[:2]
                out.append(str(OutEndpoint(mode, host, port)))  # type: ignore[arg-type]
        return out

    def start(self) -> None:
        self._thread = threading.Thread(target=self._serve, name="mavlink-out", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the thread and close every socket."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        for s in [self._tap, *self._udp, *self._listeners, *(c.sock for c in self._clients)]:
            with contextlib.suppress(OSError):
                s.close()
        self._clients.clear()

    # ------------------------------------------------------------------ the loop
    def _serve(self) -> None:
        while not self._stop.is_set():
            readers = [self._tap, *self._udp, *self._listeners, *(c.sock for c in self._clients)]
            writers = [c.sock for c in self._clients if c.outbox]
            try:
                readable, writable, _ = select.select(readers, writers, [], 0.1)
            except (OSError, ValueError):  # a socket closed under us: at close()
                return
            for s in readable:
                if s is self._tap:
                    self._from_vehicles()
                elif s in self._udp:
                    self._from_udp_tool(s)
                elif s in self._listeners:
                    self._accept(s)
                else:
                    self._from_tcp_tool(s)
            for c in [c for c in self._clients if c.sock in writable]:
                self._flush(c)

    def _from_vehicles(self) -> None:
        while True:
            try:
                data, addr = self._tap.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            self._vehicles.add(addr[:2])
            for s in self._udp:
                peer = self._last_sender.get(s)
                if peer is not None:
                    with contextlib.suppress(OSError):
                        s.sendto(data, peer)
            for c in list(self._clients):
                c.outbox += data
                if len(c.outbox) > MAX_CLIENT_BACKLOG_BYTES:
                    self._drop(c)
                else:
                    self._flush(c)

    def _to_vehicles(self, data: bytes) -> None:
        for addr in self._vehicles:
            with contextlib.suppress(OSError):
                self._tap.sendto(data, addr)

    def _from_udp_tool(self, s: socket.socket) -> None:
        while True:
            try:
                data, addr = s.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            self._last_sender[s] = addr[:2]
            self._to_vehicles(data)

    def _accept(self, listener: socket.socket) -> None:
        try:
            sock, _ = listener.accept()
        except OSError:
            return
        if len(self._clients) >= _MAX_TCP_CLIENTS:
            sock.close()
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._clients.append(_Client(sock))

    def _from_tcp_tool(self, s: socket.socket) -> None:
        client = next((c for c in self._clients if c.sock is s), None)
        if client is None:
            return
        try:
            data = s.recv(65535)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._drop(client)
            return
        client.inbox += data
        frames = split_frames(client.inbox)
        if frames:
            self._to_vehicles(b"".join(frames))

    def _flush(self, c: _Client) -> None:
        try:
            sent = c.sock.send(c.outbox)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(c)
            return
        del c.outbox[:sent]

    def _drop(self, c: _Client) -> None:
        with contextlib.suppress(OSError):
            c.sock.close()
        if c in self._clients:
            self._clients.remove(c)
