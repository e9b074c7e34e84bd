"""A small non-blocking UDP transport shared by the GCS and the vehicle processes.

Endpoint strings follow MAVProxy/pymavlink: ``udpin:HOST:PORT`` binds and listens on
HOST:PORT (port 0 picks an ephemeral port; replies go to whoever sent last), and
``udpout:HOST:PORT`` binds an ephemeral local port and sends to HOST:PORT by default.
IPv6 hosts are written in brackets: ``udpin:[::1]:14550``.

:class:`Transport` is what the station and the vehicle need of a datagram link (a
``typing.Protocol``): :class:`UdpTransport` is the one the processes use.
"""

from __future__ import annotations

import select
import socket
import sys
from dataclasses import dataclass
from typing import Literal, Protocol

from protocol.mavlink.errors import EndpointError

__all__ = ["Address", "EndpointMode", "Transport", "UdpEndpoint", "UdpTransport", "parse_endpoint"]

EndpointMode = Literal["udpin", "udpout"]
Address = tuple[str, int]
_ANCILLARY_BYTES = socket.CMSG_SPACE(4)
_RECV_BYTES = 65535


class Transport(Protocol):
    """A non-blocking datagram link: what the station and the vehicle loops call."""

    def sendto(self, data: bytes, address: Address | None = None) -> bool:
        """Send one datagram (to the default peer when ``address`` is None); False if refused."""
        ...

    def recv_all(self, max_datagrams: int = 10_000) -> list[tuple[bytes, Address]]:
        """Every datagram waiting now, with its sender, without blocking."""
        ...

    def wait(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` until a datagram is waiting; True if one is."""
        ...

    @property
    def kernel_dropped(self) -> int:
        """Datagrams the operating system dropped before we read them (a full receive buffer)."""
        ...

    def fileno(self) -> int:
        """The descriptor to select on."""
        ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class UdpEndpoint:
    """A parsed endpoint string."""

    mode: EndpointMode
    host: str
    port: int

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.mode}:{host}:{self.port}"


def parse_endpoint(text: str) -> UdpEndpoint:
    """``udpin:HOST:PORT`` or ``udpout:HOST:PORT`` -> :class:`UdpEndpoint`."""
    mode, sep, rest = text.strip().partition(":")
    if not sep or mode not in ("udpin", "udpout"):
        raise EndpointError(f"endpoint {text!r}: expected udpin:HOST:PORT or udpout:HOST:PORT")
    if rest.startswith("["):
        host, bracket, port_text = rest[1:].partition("]")
        if not bracket or not port_text.startswith(":"):
            raise EndpointError(f"endpoint {text!r}: malformed [IPv6]:PORT")
        port_text = port_text[1:]
    else:
        host, sep, port_text = rest.rpartition(":")
        if not sep or ":" in host:
            raise EndpointError(f"endpoint {text!r}: expected HOST:PORT (IPv6 hosts in brackets)")
    if not host:
        raise EndpointError(f"endpoint {text!r}: empty host")
    try:
        port = int(port_text)
    except ValueError:
        raise EndpointError(f"endpoint {text!r}: port {port_text!r} is not an integer") from None
    if not 0 <= port <= 65535 or (mode == "udpout" and port == 0):
        raise EndpointError(f"endpoint {text!r}: port must be 1..65535 (0 allowed for udpin)")
    return UdpEndpoint(mode, host, port)  # type: ignore[arg-type]


#: Linux's SO_RXQ_OVFL (Python names it only on some builds): each datagram then carries the
#: socket's count of datagrams the kernel dropped for a full receive queue.
_SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)
#: The receive buffer asked for: a slot's traffic of 64 vehicles (side channel included) many
#: times over; the kernel caps it at net.core.rmem_max.
RECV_BUFFER_BYTES = 4 << 20


class UdpTransport:
    """A non-blocking UDP socket: ``sendto``, ``recv_all``, ``wait`` for readability.

    On Linux the kernel's drops at this socket (receive queue full) are measured with
    SO_RXQ_OVFL and exposed as :attr:`kernel_dropped`, so a flood that costs genuine frames is
    counted rather than silent."""

    def __init__(
        self,
        bind: Address = ("127.0.0.1", 0),
        default_peer: Address | None = None,
        recv_buffer_bytes: int = RECV_BUFFER_BYTES,
    ) -> None:
        family = socket.AF_INET6 if ":" in bind[0] else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, recv_buffer_bytes)
            self._sock.bind(bind)
        except OSError as exc:
            self._sock.close()
            raise EndpointError(f"cannot bind UDP {bind[0]}:{bind[1]}: {exc.strerror or exc}") from None
        self._sock.setblocking(False)
        self._drop_counter = sys.platform.startswith("linux")
        if self._drop_counter:
            try:
                self._sock.setsockopt(socket.SOL_SOCKET, _SO_RXQ_OVFL, 1)
            except OSError:
                self._drop_counter = False
        self._kernel_dropped = 0
        self._default_peer = default_peer
        self._last_peer: Address | None = None
        self.datagrams_sent = 0
        self.datagrams_received = 0
        self.send_errors = 0

    @classmethod
    def from_endpoint(cls, endpoint: UdpEndpoint | str) -> UdpTransport:
        """Open the socket an endpoint string describes."""
        ep = parse_endpoint(endpoint) if isinstance(endpoint, str) else endpoint
        if ep.mode == "udpin":
            return cls(bind=(ep.host, ep.port))
        local = "::1" if ":" in ep.host else "0.0.0.0"
        if ep.host in ("127.0.0.1", "localhost"):
            local = "127.0.0.1"
        return cls(bind=(local, 0), default_peer=(ep.host, ep.port))

    @property
    def local_address(self) -> Address:
        """(host, port) actually bound (the ephemeral port when 0 was asked)."""
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    @property
    def peer(self) -> Address | None:
        """Where ``sendto`` without an address goes: the default peer, else the last sender."""
        return self._default_peer if self._default_peer is not None else self._last_peer

    def fileno(self) -> int:
        return self._sock.fileno()

    def sendto(self, data: bytes, address: Address | None = None) -> bool:
        """Send one datagram; False (and counted) when the OS refuses it (UDP is lossy anyway)."""
        target = address if address is not None else self.peer
        if target is None:
            raise EndpointError("no peer to send to: give an address or receive from one first")
        try:
            self._sock.sendto(data, target)
        except (BlockingIOError, ConnectionRefusedError, OSError):
            self.send_errors += 1
            return False
        self.datagrams_sent += 1
        return True

    @property
    def kernel_dropped(self) -> int:
        """Datagrams the kernel dropped at this socket so far (full receive queue; Linux), as of
        the last datagram read."""
        return self._kernel_dropped

    def recv_all(self, max_datagrams: int = 10_000) -> list[tuple[bytes, Address]]:
        """Every datagram waiting now (up to ``max_datagrams``), without blocking."""
        out: list[tuple[bytes, Address]] = []
        while len(out) < max_datagrams:
            try:
                if self._drop_counter:
                    data, ancillary, _flags, addr = self._sock.recvmsg(_RECV_BYTES, _ANCILLARY_BYTES)
                    for level, kind, value in ancillary:
                        if level == socket.SOL_SOCKET and kind == _SO_RXQ_OVFL and len(value) >= 4:
                            self._kernel_dropped = max(self._kernel_dropped, int.from_bytes(value[:4], sys.byteorder))
                else:
                    data, addr = self._sock.recvfrom(_RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # ICMP port unreachable from an earlier send
                continue
            peer = (str(addr[0]), int(addr[1]))
            self._last_peer = peer
            out.append((data, peer))
        self.datagrams_received += len(out)
        return out

    def wait(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` until a datagram is waiting; True if one is."""
        readable, _, _ = select.select([self._sock], [], [], max(0.0, timeout_s))
        return bool(readable)

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> UdpTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
