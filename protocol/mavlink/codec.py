"""Encode our and the standard MAVLink 2 messages to frames, and parse datagrams robustly.

:class:`MavCodec` is one MAVLink endpoint's view of the wire: it owns the sequence number,
outgoing signing, and a :class:`~protocol.mavlink.signing.SignatureVerifier` for incoming
frames. Encoding and decoding are pymavlink's generated code; this module only frames
datagrams. :meth:`MavCodec.parse_datagram` never raises on garbage: it scans for the
MAVLink 2 start byte 0xFD, tries a frame there and, when that candidate is rejected,
resumes one byte later (so a corrupt frame never hides the good frames after it). Each
UDP datagram is parsed on its own: a frame cut by the end of the datagram is *truncated*,
never completed by the next one. MAVLink 1 frames (0xFE) are not accepted.

Frame length D: :func:`command_frame_bits` is the length of a LAWN_SLOT_COMMAND frame with
its whole 36-byte payload, 48 bytes = 384 bits (61 bytes = 488 bits signed). pymavlink
strips trailing zero bytes of a MAVLink 2 payload, so a frame can only be shorter than D
(by one byte when target_component is 0, which commands never use). D is the fixed
maximum, not the length of each encoded frame, because the rate requirement R >= D/l is
fixed before the frame content (which includes the rate) exists; the block carries D bits.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, fields
from types import ModuleType
from typing import Any

from protocol.mavlink.dialect import DialectInfo, load_dialect
from protocol.mavlink.errors import MavlinkError
from protocol.mavlink.messages import LINK_REPORT, SLOT_COMMAND, LinkReport, SlotCommand
from protocol.mavlink.received import MavMessage, Received
from protocol.mavlink.signing import (
    SIGNATURE_LEN_BYTES,
    SignatureVerdict,
    SignatureVerifier,
    SigningConfig,
    wall_clock_ticks,
)
from protocol.mavlink.txconfig import (
    BEAM_CHUNK_ENTRIES,
    MAX_TX_ANTENNAS,
    MAX_TX_UAS,
    TxConfig,
    tx_config_message_fields,
)

__all__ = [
    "CRC_LEN_BYTES",
    "HEADER_LEN_BYTES",
    "MAVLINK2_MAGIC",
    "MAX_DATAGRAM_BYTES",
    "MavCodec",
    "ParseResult",
    "ParseStats",
    "command_frame_bits",
    "frame_bits",
    "message_to_dict",
    "side_channel_datagram_bytes",
]

MAVLINK2_MAGIC = 0xFD
HEADER_LEN_BYTES = 10
CRC_LEN_BYTES = 2
#: Largest UDP payload over IPv4; larger datagrams are refused whole.
MAX_DATAGRAM_BYTES = 65507
_IFLAG_SIGNED = 0x01


@dataclass(frozen=True)
class ParseStats:
    """Counts of one or more parsed datagrams. Rejections count frame *candidates*."""

    datagrams: int = 0
    bytes: int = 0
    frames: int = 0  # accepted and returned
    signed_frames: int = 0  # of the accepted, how many carried a verified (or unchecked) signature
    garbage_bytes: int = 0  # bytes skipped while looking for a start byte
    truncated: int = 0  # a frame candidate ran past the end of the datagram
    bad_header: int = 0  # unknown incompatibility flags
    bad_crc: int = 0
    unknown_id: int = 0  # well-formed frame of a message id not in the dialect (skipped whole)
    oversized: int = 0  # payload longer than the message's definition (CRC valid; skipped)
    oversized_datagrams: int = 0
    malformed: int = 0  # CRC valid but pymavlink could not decode it
    ignored: int = 0  # CRC valid, of a message id the caller does not apply (not decoded, not verified)
    unsigned_rejected: int = 0
    bad_signature: int = 0
    replayed: int = 0
    future: int = 0  # signed with a timestamp beyond the receiver's clock + its future window
    wrong_link: int = 0  # signed on a link id the receiver does not expect from its peers
    streams_full: int = 0  # would open a signing stream beyond the verifier's bound

    def __add__(self, other: ParseStats) -> ParseStats:
        return ParseStats(**{f.name: getattr(self, f.name) + getattr(other, f.name) for f in fields(self)})

    @property
    def rejected(self) -> int:
        """Frame candidates rejected for any reason (garbage bytes not included)."""
        return (
            self.truncated
            + self.bad_header
            + self.bad_crc
            + self.unknown_id
            + self.oversized
            + self.malformed
            + self.unsigned_rejected
            + self.bad_signature
            + self.replayed
            + self.future
            + self.wrong_link
            + self.streams_full
        )

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class ParseResult:
    """Accepted frames of one datagram, in wire order, with what was rejected."""

    received: tuple[Received, ...]
    stats: ParseStats
    #: the source system id of each ignored frame (see ``parse_datagram(apply_ids=...)``)
    ignored_systems: tuple[int, ...] = ()

    @property
    def messages(self) -> list[MavMessage]:
        """The accepted messages alone, for callers that need nothing of their frames."""
        return [r.message for r in self.received]


_REJECT_FIELD = {
    SignatureVerdict.REJECT_UNSIGNED: "unsigned_rejected",
    SignatureVerdict.REJECT_BAD_SIGNATURE: "bad_signature",
    SignatureVerdict.REJECT_REPLAY: "replayed",
    SignatureVerdict.REJECT_FUTURE: "future",
    SignatureVerdict.REJECT_WRONG_LINK: "wrong_link",
    SignatureVerdict.REJECT_STREAMS_FULL: "streams_full",
}


class MavCodec:
    """One MAVLink 2 endpoint (system id, component id): encode frames, parse datagrams."""

    def __init__(
        self,
        system_id: int,
        component_id: int,
        *,
        signing: SigningConfig | None = None,
        dialect: ModuleType | None = None,
    ) -> None:
        if not 0 <= system_id <= 255 or not 0 <= component_id <= 255:
            raise MavlinkError(f"system and component ids must be 0..255, got {system_id}, {component_id}")
        self._d = dialect if dialect is not None else load_dialect()
        self._tx = self._d.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._rx = self._d.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._by_name = {cls.msgname: cls for cls in self._d.mavlink_map.values()}
        #: the char[] fields of each message, which take text (encoded to bytes here)
        self._text_fields = {
            cls.msgname: tuple(f for f, t in zip(cls.fieldnames, cls.fieldtypes, strict=True) if t == "char")
            for cls in self._d.mavlink_map.values()
        }
        self._signing = signing
        self._verifier = SignatureVerifier(signing)
        self._stat_names = tuple(f.name for f in fields(ParseStats))
        self._totals = dict.fromkeys(self._stat_names, 0)
        if signing is not None and signing.signs_outgoing:
            self._tx.signing.secret_key = bytes(signing.secret_key)
            self._tx.signing.link_id = signing.link_id
            self._tx.signing.sign_outgoing = True
            start = signing.initial_timestamp_ticks
            self._tx.signing.timestamp = wall_clock_ticks() if start is None else start

    @property
    def dialect(self) -> ModuleType:
        """The generated pymavlink module."""
        return self._d

    @property
    def dialect_info(self) -> DialectInfo:
        return self._d.LAWN_DIALECT_INFO

    @property
    def system_id(self) -> int:
        return int(self._tx.srcSystem)

    @property
    def component_id(self) -> int:
        return int(self._tx.srcComponent)

    @property
    def signing(self) -> SigningConfig | None:
        return self._signing

    @property
    def stats(self) -> ParseStats:
        """Totals over every datagram parsed so far."""
        return ParseStats(**self._totals)

    @property
    def verifier(self) -> SignatureVerifier:
        return self._verifier

    # ------------------------------------------------------------------ encoding

    def message_ids(self, *names: str) -> frozenset[int]:
        """The message ids of ``names`` in this codec's dialect (e.g. for ``parse_datagram(apply_ids=...)``)."""
        missing = [n for n in names if n.upper() not in self._by_name]
        if missing:
            raise MavlinkError(f"no message {', '.join(missing)} in dialect {self.dialect_info.name}")
        return frozenset(int(self._by_name[n.upper()].id) for n in names)

    def message(self, name: str, **values: object) -> MavMessage:
        """A pymavlink message object of type ``name`` (e.g. "HEARTBEAT") from its fields."""
        cls = self._by_name.get(name.upper())
        if cls is None:
            raise MavlinkError(f"no message {name!r} in dialect {self.dialect_info.name}")
        for fname in self._text_fields[cls.msgname]:
            text = values.get(fname)
            if isinstance(text, str):
                values[fname] = text.encode("utf-8")
        try:
            msg: MavMessage = cls(**values)
        except TypeError as exc:
            raise MavlinkError(f"{name}: {exc}; fields are {', '.join(cls.fieldnames)}") from None
        return msg

    def encode(self, msg: MavMessage | str, **values: object) -> bytes:
        """One MAVLink 2 frame of ``msg`` (a message object, or a name plus its fields)."""
        if isinstance(msg, str):
            msg = self.message(msg, **values)
        elif values:
            raise MavlinkError("field values are only accepted with a message name")
        signing = self._tx.signing
        if signing.sign_outgoing and self._signing is not None and self._signing.initial_timestamp_ticks is None:
            signing.timestamp = max(signing.timestamp, wall_clock_ticks())
        try:
            frame = msg.pack(self._tx)
        except (struct.error, TypeError, ValueError, OverflowError) as exc:
            raise MavlinkError(f"cannot encode {msg.get_type()}: {exc}") from None
        self._tx.seq = (self._tx.seq + 1) % 256
        return bytes(frame)

    def message_name(self, msg_id: int) -> str:
        """The name of message id ``msg_id`` in this codec's dialect ("" if it has none)."""
        cls = self._d.mavlink_map.get(msg_id)
        return str(cls.msgname) if cls is not None else ""

    def field_specs(self, name: str) -> tuple[tuple[str, str, int], ...]:
        """(field, wire type such as ``float`` or ``uint8_t``, array length, 0 for a scalar) of
        message ``name``, in the order :meth:`message` takes them (e.g. for a fuzzer)."""
        cls = self._by_name.get(name.upper())
        if cls is None:
            raise MavlinkError(f"no message {name!r} in dialect {self.dialect_info.name}")
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
        return tuple((f, types[f], int(lengths.get(f, 0))) for f in cls.fieldnames)

    def strip_signature(self, frame: bytes) -> bytes:
        """``frame`` (one signed MAVLink 2 frame) without its signature: the incompatibility flag
        cleared and the CRC recomputed, so only the missing signature tells it from the original."""
        plen = frame[1]
        cls = self._d.mavlink_map.get(frame[7] | (frame[8] << 8) | (frame[9] << 16))
        if cls is None or len(frame) < HEADER_LEN_BYTES + plen + CRC_LEN_BYTES:
            raise MavlinkError("not a MAVLink 2 frame of this dialect")
        body = bytearray(frame[: HEADER_LEN_BYTES + plen])
        body[2] &= ~_IFLAG_SIGNED
        return bytes(body) + self._crc(bytes(body[1:]), cls)

    def mavlink1_frame(self, name: str, **values: object) -> bytes:
        """Message ``name`` (id < 256) framed as MAVLink 1 (start byte 0xFE, the whole payload
        unsigned): what a MAVLink 1 sender puts on the wire; this codec accepts none of it."""
        msg = self.message(name, **values)
        msg_id = int(msg.get_msgId())
        if msg_id > 255:
            raise MavlinkError(f"{name} has id {msg_id}: MAVLink 1 carries ids < 256")
        cls: Any = type(msg)
        frame = self.encode(msg)
        if frame[2] & _IFLAG_SIGNED:
            frame = self.strip_signature(frame)
        payload = frame[HEADER_LEN_BYTES : HEADER_LEN_BYTES + frame[1]].ljust(cls.unpacker.size, b"\0")
        header = bytes([0xFE, len(payload), frame[4], self.system_id, self.component_id, msg_id])
        return header + payload + self._crc(header[1:] + payload, cls)

    def _crc(self, covered: bytes, cls: Any) -> bytes:
        crc = self._d.x25crc(bytearray(covered))
        crc.accumulate(struct.pack("B", cls.crc_extra))
        return struct.pack("<H", crc.crc)

    def encode_slot_command(self, cmd: SlotCommand) -> bytes:
        """The LAWN_SLOT_COMMAND frame of ``cmd``."""
        return self.encode(SLOT_COMMAND, **cmd.fields())

    def encode_link_report(self, report: LinkReport) -> bytes:
        """The LAWN_LINK_REPORT frame of ``report``."""
        return self.encode(LINK_REPORT, **report.fields())

    def encode_tx_config(self, cfg: TxConfig) -> list[bytes]:
        """The side-channel frames of ``cfg``: LAWN_TX_CONFIG, then every LAWN_TX_BEAM chunk."""
        return [self.encode(name, **vals) for name, vals in tx_config_message_fields(cfg)]

    # ------------------------------------------------------------------ parsing

    def parse_datagram(
        self, data: bytes | bytearray | memoryview, apply_ids: frozenset[int] | None = None
    ) -> ParseResult:
        """Accepted messages of one datagram and counts of everything rejected; never raises.

        With ``apply_ids``, CRC-valid frames of other message ids are counted as ``ignored``
        and skipped undecoded (their signatures unchecked: nothing of them is applied)."""
        data = bytes(data)
        n = len(data)
        c = dict.fromkeys(self._stat_names, 0)
        c["datagrams"], c["bytes"] = 1, n
        received: list[Received] = []
        ignored: list[int] = []
        if n > MAX_DATAGRAM_BYTES:
            c["oversized_datagrams"] = 1
            n = 0
        mavlink_map = self._d.mavlink_map
        i = 0
        while i < n:
            if data[i] != MAVLINK2_MAGIC:
                j = data.find(b"\xfd", i)
                j = n if j < 0 else j
                c["garbage_bytes"] += j - i
                i = j
                continue
            if n - i < HEADER_LEN_BYTES + CRC_LEN_BYTES:
                c["truncated"] += 1
                i += 1
                continue
            plen, iflags = data[i + 1], data[i + 2]
            if iflags & ~_IFLAG_SIGNED:
                c["bad_header"] += 1
                i += 1
                continue
            signed = bool(iflags & _IFLAG_SIGNED)
            flen = HEADER_LEN_BYTES + plen + CRC_LEN_BYTES + (SIGNATURE_LEN_BYTES if signed else 0)
            if i + flen > n:
                c["truncated"] += 1
                i += 1
                continue
            frame = data[i : i + flen]
            msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
            cls = mavlink_map.get(msg_id)
            if cls is None:
                c["unknown_id"] += 1
                i += flen
                continue
            if apply_ids is not None and msg_id not in apply_ids:
                if self._crc_ok(frame, plen, cls):
                    c["ignored"] += 1
                    ignored.append(frame[5])
                    i += flen
                else:
                    c["bad_crc"] += 1
                    i += 1
                continue
            try:
                msg = self._rx.decode(bytearray(frame))
            except Exception:  # noqa: BLE001 - generated code on untrusted bytes: MAVError, struct.error, and others
                c["bad_crc" if not self._crc_ok(frame, plen, cls) else "malformed"] += 1
                i += 1
                continue
            if plen > cls.unpacker.size:
                c["oversized"] += 1
                i += flen
                continue
            verdict = self._verifier.check(frame, signed, msg_id, frame[5], frame[6])
            if not verdict.accepted:
                c[_REJECT_FIELD[verdict]] += 1
                i += flen
                continue
            received.append(
                Received(
                    msg,
                    msg_id,
                    cls.msgname,
                    frame[5],
                    frame[6],
                    frame[4],
                    verdict is SignatureVerdict.ACCEPT_SIGNED,
                    frame[-13] if signed else None,
                    int.from_bytes(frame[-12:-6], "little") if signed else None,
                )
            )
            c["frames"] += 1
            c["signed_frames"] += int(signed)
            i += flen
        totals = self._totals
        for name, value in c.items():
            totals[name] += value
        return ParseResult(tuple(received), ParseStats(**c), tuple(ignored))

    def _crc_ok(self, frame: bytes, plen: int, cls: Any) -> bool:
        end = HEADER_LEN_BYTES + plen
        crc = self._d.x25crc(bytearray(frame[1:end]))
        crc.accumulate(struct.pack("B", cls.crc_extra))
        return crc.crc == struct.unpack("<H", frame[end : end + 2])[0]


def command_frame_bits(signed: bool, dialect: ModuleType | None = None) -> int:
    """D: bits of a LAWN_SLOT_COMMAND MAVLink 2 frame with its full payload (see module doc)."""
    d = dialect if dialect is not None else load_dialect()
    payload = d.MAVLink_lawn_slot_command_message.unpacker.size
    return 8 * (HEADER_LEN_BYTES + payload + CRC_LEN_BYTES + (SIGNATURE_LEN_BYTES if signed else 0))


def side_channel_datagram_bytes(n_uas: int, n_antennas: int, dialect: ModuleType | None = None) -> int:
    """Largest side channel plus slot command the GCS sends a vehicle in one slot, in bytes: the
    signed frames for ``n_uas`` beams (at most ``MAX_TX_UAS``) of ``n_antennas`` entries (at most
    ``MAX_TX_ANTENNAS``) with as many energy beams as antennas (V of full rank, the worst case),
    then the signed slot command. Beyond ``MAX_DATAGRAM_BYTES`` they go in several datagrams."""
    d = dialect if dialect is not None else load_dialect()
    frame = HEADER_LEN_BYTES + CRC_LEN_BYTES + SIGNATURE_LEN_BYTES
    k = min(max(int(n_uas), 1), MAX_TX_UAS)
    nt = min(max(int(n_antennas), 1), MAX_TX_ANTENNAS)
    chunks = -(-(k + nt) * nt // BEAM_CHUNK_ENTRIES)
    header = frame + d.MAVLink_lawn_tx_config_message.unpacker.size
    beams = chunks * (frame + d.MAVLink_lawn_tx_beam_message.unpacker.size)
    return header + beams + command_frame_bits(True, d) // 8


def frame_bits(frame: bytes) -> int:
    """Length of an encoded frame in bits."""
    return 8 * len(frame)


def message_to_dict(msg: MavMessage) -> dict[str, Any]:
    """A decoded message as JSON-ready data: type, header and fields (char arrays as text)."""
    out: dict[str, Any] = {
        "type": msg.get_type(),
        "msg_id": int(msg.get_msgId()),
        "src_system": int(msg.get_srcSystem()),
        "src_component": int(msg.get_srcComponent()),
        "seq": int(msg.get_seq()),
    }
    for name in msg.get_fieldnames():
        value = msg.format_attr(name)
        if isinstance(value, (bytes, bytearray)):
            value = bytes(value).hex()
        elif isinstance(value, tuple):
            value = list(value)
        out[name] = value
    return out
