"""A bounded, seeded MAVLink fuzzer for the UDP ports of a run (issue 16, deliverable 6).

:class:`PortFuzzer` makes hostile datagrams for one port: the GCS's (whose genuine peers are
the vehicles, link id 1) or a vehicle's (whose genuine peer is the GCS, system 255 /
component 190, link id 0). Every draw comes from the numpy Generator passed in. The kinds
(:data:`KINDS`):

* ``random``: random bytes, 0 to 65,507 long (log-uniform, so most are short, a few full-size);
* ``bitflip`` / ``truncated``: a captured genuine frame with 1 to 3 bits flipped / cut short;
* ``unsigned``: an unsigned frame of a message either end handles (:data:`HANDLED_MESSAGES`),
  fields NaN, inf, +-3.4e38, integer extremes or random, from spoofed system ids;
* ``stripped``: a captured signed frame without its signature (flag cleared, CRC recomputed);
* ``wrong_key``: the genuine peer's identity and link, signed with a random key;
* ``replay``: a captured genuine frame verbatim (signed with the run's key: a replay);
* ``far_past`` / ``far_future``: the run's key and the peer's stream, stamped a day or more
  before / 10 min to 30 days after the time they are made;
* ``mavlink1``: MAVLink 1 frames (start byte 0xFE) of handled messages;
* ``flood``: short random datagrams sent in bursts from one source (the rate limit's case).

"Captured" frames are genuine frames of an earlier run with the same key (a clean run of the
same seed, read from its log by :func:`captured_frames`). :class:`FuzzCampaign` sends the
kinds at a run's ports, each kind from a socket of its own (so each has its own per-source
budget at the receivers), and counts what it sent by port, kind and message.
"""

from __future__ import annotations

import math
import socket
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from logs.reader import open_run
from protocol.keys import PROTECTED_MESSAGES, UNSIGNED_ALLOWED_MESSAGES
from protocol.mavlink import GCS_COMPONENT_ID, GCS_SYSTEM_ID, Address, MavCodec, MavlinkError, SigningConfig
from protocol.mavlink.codec import CRC_LEN_BYTES, HEADER_LEN_BYTES, MAX_DATAGRAM_BYTES
from protocol.mavlink.signing import SIGNATURE_LEN_BYTES, wall_clock_ticks

__all__ = [
    "GCS_APPLIED_MESSAGES",
    "HANDLED_MESSAGES",
    "KINDS",
    "FuzzCampaign",
    "FuzzDatagram",
    "PortFuzzer",
    "PortRole",
    "captured_frames",
    "split_frames",
]

KINDS = (
    "random",
    "bitflip",
    "truncated",
    "unsigned",
    "stripped",
    "wrong_key",
    "replay",
    "far_past",
    "far_future",
    "mavlink1",
    "flood",
)
#: what the GCS acts on (the other ids it receives are CRC-checked and ignored)
GCS_APPLIED_MESSAGES = ("HEARTBEAT", "LOCAL_POSITION_NED", "LAWN_LINK_REPORT")
#: every message id either end handles: the protected ones, the unsigned allow-list, requests
HANDLED_MESSAGES = tuple(
    sorted(
        PROTECTED_MESSAGES
        | UNSIGNED_ALLOWED_MESSAGES
        | set(GCS_APPLIED_MESSAGES)
        | {"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "MISSION_REQUEST_LIST", "REQUEST_DATA_STREAM"}
    )
)
#: handled messages with an id < 256, which MAVLink 1 can carry
_MAVLINK1_MESSAGES = ("COMMAND_LONG", "HEARTBEAT", "LOCAL_POSITION_NED", "PARAM_REQUEST_LIST", "PARAM_SET",
                      "RADIO_STATUS", "SET_POSITION_TARGET_LOCAL_NED", "SET_MODE")  # fmt: skip
_HUGE_F32 = 3.4e38
_FLOATS = (math.nan, math.inf, -math.inf, _HUGE_F32, -_HUGE_F32, 1e-45, 0.0, -0.0)
_INT_RANGES = {
    "int8_t": (-(1 << 7), (1 << 7) - 1),
    "uint8_t": (0, (1 << 8) - 1),
    "int16_t": (-(1 << 15), (1 << 15) - 1),
    "uint16_t": (0, (1 << 16) - 1),
    "int32_t": (-(1 << 31), (1 << 31) - 1),
    "uint32_t": (0, (1 << 32) - 1),
    "int64_t": (-(1 << 63), (1 << 63) - 1),
    "uint64_t": (0, (1 << 64) - 1),
}
_DAY_TICKS = 86_400 * 100_000  # signing timestamps count 10 us
#: how far ahead far-future frames are stamped, from when they are made: at least 10 min, so a
#: round made before a run (of less than that) is still beyond the receivers' 10 s window when sent
_FUTURE_TICKS = (600 * 100_000, 3600 * 100_000, _DAY_TICKS, 30 * _DAY_TICKS)
#: system ids of no one in the scenario, which spoofed frames carry too
_STRANGERS = (0, 42, 254)
#: the component ids spoofed frames carry (an autopilot, the GCS's, broadcast, another)
_COMPONENTS = (1, 190, 0, 250)


@dataclass(frozen=True)
class PortRole:
    """Who listens at a port and who its genuine peer is (the identity the fuzzer spoofs)."""

    name: str  # "gcs" or "uas<k>"
    system_id: int  # the listener's system id
    peer_systems: tuple[int, ...]  # the genuine senders' system ids
    peer_component: int
    peer_link_id: int

    @classmethod
    def gcs(cls, uas_ids: Sequence[int]) -> PortRole:
        return cls("gcs", GCS_SYSTEM_ID, tuple(uas_ids), 1, 1)

    @classmethod
    def vehicle(cls, uas_id: int) -> PortRole:
        return cls(f"uas{uas_id}", uas_id, (GCS_SYSTEM_ID,), GCS_COMPONENT_ID, 0)


@dataclass(frozen=True)
class FuzzDatagram:
    """One hostile datagram: its kind, the message it carries (or ""), and its bytes."""

    kind: str
    message: str
    data: bytes


def split_frames(datagram: bytes) -> list[bytes]:
    """The MAVLink 2 frames of a genuine datagram, by their headers' lengths."""
    out, i = [], 0
    while i + HEADER_LEN_BYTES + CRC_LEN_BYTES <= len(datagram) and datagram[i] == 0xFD:
        n = HEADER_LEN_BYTES + datagram[i + 1] + CRC_LEN_BYTES + (SIGNATURE_LEN_BYTES if datagram[i + 2] & 1 else 0)
        out.append(bytes(datagram[i : i + n]))
        i += n
    return out


def captured_frames(run_dir: str | Path, role: PortRole, limit: int = 2000) -> list[bytes]:
    """Up to ``limit`` genuine frames that ``role``'s port received in the run at ``run_dir``
    (what its peers logged as sent to it): the material for replays, bit flips and cuts."""
    log = open_run(run_dir)
    if role.name == "gcs":
        topics = [t for t in log.topics() if t.startswith("/uas") and t.endswith("/mavlink/tx/gcs")]
    else:
        topics = [f"/gcs/mavlink/tx/{role.name}"]
    frames: list[bytes] = []
    for rec in log.messages(topics):
        frames += split_frames(rec.data)
        if len(frames) >= limit:
            break
    return frames[:limit]


class PortFuzzer:
    """Hostile datagrams for one port (see the module docstring); ``captured``: genuine frames."""

    def __init__(self, rng: np.random.Generator, key: bytes, role: PortRole, captured: Sequence[bytes] = ()) -> None:
        self.rng = rng
        self.role = role
        self.captured = [f for f in captured if f[2] & 1]  # genuine frames are signed
        self._plain: dict[tuple[int, int], MavCodec] = {}
        self._strip = MavCodec(0, 0)
        now = wall_clock_ticks()
        wrong = rng.bytes(32)

        def signed(k: bytes, start: int) -> list[MavCodec]:
            cfg = SigningConfig(k, link_id=role.peer_link_id, initial_timestamp_ticks=start)
            return [
                MavCodec(sysid, role.peer_component, signing=cfg, dialect=self._strip.dialect)
                for sysid in role.peer_systems
            ]

        #: per kind, encoders on the genuine peers' streams (each advances its timestamp per frame)
        self._signed: dict[str, list[MavCodec]] = {
            "wrong_key": signed(wrong, now),
            "far_past": [c for days in (1, 30, 400) for c in signed(key, now - days * _DAY_TICKS)],
            "far_future": [c for ahead in _FUTURE_TICKS for c in signed(key, now + ahead)],
        }
        #: the messages signed kinds carry: at the GCS those it acts on (others are ignored unverified)
        self.signed_messages = GCS_APPLIED_MESSAGES if role.name == "gcs" else HANDLED_MESSAGES

    # ------------------------------------------------------------------ fields
    def _value(self, ftype: str) -> object:
        rng = self.rng
        if ftype in ("float", "double"):
            if rng.random() < 0.6:
                return _FLOATS[int(rng.integers(len(_FLOATS)))]
            return float(rng.normal() * 10.0 ** int(rng.integers(0, 6)))
        lo, hi = _INT_RANGES.get(ftype, (0, 255))
        pick = int(rng.integers(5))
        if pick < 3:
            return (lo, hi, 0)[pick]
        return lo + int(rng.integers(0, 1 << 62)) % (hi - lo + 1)

    def _fields(self, codec: MavCodec, name: str) -> dict[str, object]:
        out: dict[str, object] = {}
        for field, ftype, n in codec.field_specs(name):
            if ftype == "char":
                size = int(self.rng.integers(0, max(n, 1) + 1))
                out[field] = "".join(chr(int(c)) for c in self.rng.integers(32, 127, size))
            elif field == "target_system":
                spoofed = (self.role.system_id, 0, 255, int(self.rng.integers(1, 255)))
                out[field] = spoofed[int(self.rng.integers(len(spoofed)))]
            elif n:
                out[field] = [self._value(ftype) for _ in range(n)]
            else:
                out[field] = self._value(ftype)
        return out

    def _encode(self, codec: MavCodec, name: str) -> bytes:
        """A frame of ``name`` with hostile fields (a value the wire cannot carry is redrawn as 0)."""
        values = self._fields(codec, name)
        try:
            return codec.encode(name, **values)
        except MavlinkError:
            return codec.encode(name, **{k: (0 if isinstance(v, (int, float)) else v) for k, v in values.items()})

    def _plain_codec(self) -> MavCodec:
        """An unsigned encoder with a spoofed identity: a genuine peer's, the listener's own, or another."""
        systems = (*self.role.peer_systems, self.role.system_id, *_STRANGERS)
        key = (
            int(systems[int(self.rng.integers(len(systems)))]),
            _COMPONENTS[int(self.rng.integers(len(_COMPONENTS)))],
        )
        codec = self._plain.get(key)
        if codec is None:
            codec = self._plain[key] = MavCodec(*key, dialect=self._strip.dialect)
        return codec

    def _pick(self, names: Sequence[str]) -> str:
        return names[int(self.rng.integers(len(names)))]

    def _captured(self) -> bytes | None:
        return self.captured[int(self.rng.integers(len(self.captured)))] if self.captured else None

    def _name_of(self, frame: bytes) -> str:
        return self._strip.message_name(frame[7] | (frame[8] << 8) | (frame[9] << 16))

    # ------------------------------------------------------------------ kinds
    def make(self, kind: str) -> FuzzDatagram:
        """One datagram of ``kind`` (one of :data:`KINDS`)."""
        rng = self.rng
        if kind == "random":
            n = int(math.exp(rng.uniform(0.0, math.log(MAX_DATAGRAM_BYTES + 1)))) - 1
            return FuzzDatagram(kind, "", rng.bytes(min(max(n, 0), MAX_DATAGRAM_BYTES)))
        if kind == "flood":
            return FuzzDatagram(kind, "", rng.bytes(int(rng.integers(0, 64))))
        if kind in ("bitflip", "truncated", "replay", "stripped"):
            frame = self._captured()
            if frame is None:  # nothing captured: a frame of the peer's stream stamped in the past
                kind, frame = "far_past", b""
            else:
                return FuzzDatagram(kind, self._name_of(frame), self._mutate(kind, frame))
        if kind == "unsigned":
            name = self._pick(HANDLED_MESSAGES)
            return FuzzDatagram(kind, name, self._encode(self._plain_codec(), name))
        if kind == "mavlink1":
            name = self._pick(_MAVLINK1_MESSAGES)
            codec = self._plain_codec()
            values = self._fields(codec, name)
            try:
                return FuzzDatagram(kind, name, codec.mavlink1_frame(name, **values))
            except MavlinkError:
                zeros = {k: (0 if isinstance(v, (int, float)) else v) for k, v in values.items()}
                return FuzzDatagram(kind, name, codec.mavlink1_frame(name, **zeros))
        if kind in self._signed:
            codecs = self._signed[kind]
            codec = codecs[int(rng.integers(len(codecs)))]
            name = self._pick(self.signed_messages)
            return FuzzDatagram(kind, name, self._encode(codec, name))
        raise ValueError(f"unknown fuzz kind {kind!r}; kinds are {', '.join(KINDS)}")

    def _mutate(self, kind: str, frame: bytes) -> bytes:
        if kind == "replay":
            return frame
        if kind == "stripped":
            return self._strip.strip_signature(frame)
        if kind == "truncated":
            return frame[: int(self.rng.integers(1, len(frame)))]
        data = bytearray(frame)
        for bit in self.rng.choice(8 * len(data), size=int(self.rng.integers(1, 4)), replace=False):
            data[int(bit) // 8] ^= 1 << (int(bit) % 8)
        return bytes(data)


class FuzzCampaign:
    """Sends fuzz rounds at a run's ports, each kind from a socket of its own; counts what it sent.

    ``sent[port][kind][message]``: datagrams sent (message "" for the kinds without one)."""

    def __init__(
        self,
        rng: np.random.Generator,
        key: bytes,
        roles: Mapping[str, PortRole],
        captured: Mapping[str, Sequence[bytes]],
        ports: Mapping[str, Address] | None = None,
    ) -> None:
        #: where each port listens (set by :meth:`attach` once the run is up; rounds can be made before)
        self.ports: dict[str, Address] = dict(ports or {})
        self.fuzzers = {p: PortFuzzer(rng, key, role, captured.get(p, ())) for p, role in roles.items()}
        self.sent: dict[str, dict[str, dict[str, int]]] = {p: {} for p in self.fuzzers}
        #: (kind of the socket, sender, datagram) of everything that came back (see :meth:`replies`)
        self.reply_data: list[tuple[str, Address, bytes]] = []
        self._socks: dict[str, socket.socket] = {}
        for kind in KINDS:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 22)
            sock.bind(("127.0.0.1", 0))
            self._socks[kind] = sock

    def attach(self, ports: Mapping[str, Address]) -> None:
        """The addresses of the ports (one per role) to send to."""
        missing = set(self.fuzzers) - set(ports)
        if missing:
            raise ValueError(f"no address for port(s) {', '.join(sorted(missing))}")
        self.ports = {p: ports[p] for p in self.fuzzers}

    def prepare(self, counts: Mapping[str, int]) -> list[tuple[str, FuzzDatagram]]:
        """One round, made ahead of sending: ``counts[kind]`` datagrams of each kind for every port."""
        return [
            (port, fuzzer.make(kind))
            for port, fuzzer in self.fuzzers.items()
            for kind, n in counts.items()
            for _ in range(n)
        ]

    def send_prepared(self, batch: Sequence[tuple[str, FuzzDatagram]]) -> int:
        """Send a prepared round (each kind from its own socket); returns how many were sent."""
        for port, d in batch:
            self._socks[d.kind].sendto(d.data, self.ports[port])
            per = self.sent[port].setdefault(d.kind, {})
            per[d.message] = per.get(d.message, 0) + 1
        return len(batch)

    def send(self, counts: Mapping[str, int]) -> int:
        """Make and send one round (see :meth:`prepare`)."""
        return self.send_prepared(self.prepare(counts))

    def total(self, port: str, kind: str | None = None) -> int:
        """Datagrams sent at ``port`` (of ``kind``)."""
        kinds = self.sent[port] if kind is None else {kind: self.sent[port].get(kind, {})}
        return sum(sum(per.values()) for per in kinds.values())

    def replies(self) -> int:
        """Datagrams waiting at the fuzzer's sockets: what the run sent back to the attacker."""
        for kind, sock in self._socks.items():
            sock.setblocking(False)
            while True:
                try:
                    data, addr = sock.recvfrom(65535)
                except BlockingIOError:
                    break
                except ConnectionRefusedError:  # an ICMP error of an earlier send: not a reply
                    continue
                self.reply_data.append((kind, (str(addr[0]), int(addr[1])), data))
        return len(self.reply_data)

    def close(self) -> None:
        for sock in self._socks.values():
            sock.close()

    def __enter__(self) -> FuzzCampaign:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
