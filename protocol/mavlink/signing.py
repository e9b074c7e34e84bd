"""MAVLink 2 message signing: configuration, outgoing timestamps and incoming verification.

Outgoing frames are signed by pymavlink itself (``MAVLink.signing``: 32-byte secret key,
link id, 48-bit timestamp in 10 us ticks since 2015-01-01 UTC, 13 bytes appended to every
frame). Incoming frames are verified here rather than by pymavlink, because pymavlink's
``check_signature`` records a stream's timestamp *before* comparing the signature: one
forged frame with a far-future timestamp would then make every genuine frame of that
stream look like a replay. :class:`SignatureVerifier` checks, in this order,

1. the signature: ``SHA-256(key || frame[:-6])[:6] == frame[-6:]`` (constant-time compare);
2. only for authentic frames: with ``peer_link_ids`` set, the link id must be one of them
   (``wrong_link``); with ``max_future_ticks`` set, a timestamp further than that ahead of this
   machine's clock is refused (``future``);
3. freshness per stream ``(link_id, src_system, src_component)``: a frame is fresh if its
   timestamp was never accepted on that stream and lies above the stream's floor. The stream
   keeps the :data:`REPLAY_WINDOW` largest timestamps it accepted; when a newer one arrives the
   smallest leaves the window and becomes the floor (an anti-replay window like IPsec's, kept
   by value rather than by position); a timestamp below every one remembered is old too. A
   replay is always refused (it is in the window or below it), and a single poisoned frame
   stamped ahead cannot lock an established genuine stream out: it takes one place in the
   window, the genuine (lower, increasing) timestamps are accepted below it and push the floor
   up only to their own values. (A poisoned frame that *opens* a stream, before the genuine
   peer's first frame, does hold it until the genuine timestamps pass it: at most
   ``max_future_ticks`` for a wall-clock peer.) A new stream may start
   at most one minute behind the newest timestamp seen (the MAVLink spec's rule), where with
   ``max_future_ticks`` set "newest" is capped at this machine's clock at the time;
4. then records the timestamp. At most :data:`MAX_STREAMS` streams are tracked; a frame that
   would open one more is refused (``streams_full``).

Policy: ``off`` signs nothing and checks nothing; ``optional`` signs outgoing frames and
accepts unsigned ones but rejects bad or replayed signatures; ``required`` also rejects
unsigned frames except for message ids in ``unsigned_allowed_ids``.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from protocol.mavlink.errors import MavlinkError

__all__ = [
    "FUTURE_WINDOW_TICKS",
    "MAX_STREAMS",
    "NEW_STREAM_WINDOW_TICKS",
    "REPLAY_WINDOW",
    "SIGNATURE_LEN_BYTES",
    "SIGNING_EPOCH_UNIX_S",
    "SignatureVerdict",
    "SignatureVerifier",
    "SigningConfig",
    "SigningPolicy",
    "signing_key_from_passphrase",
    "unix_s_to_signing_ticks",
    "wall_clock_ticks",
]

SigningPolicy = Literal["off", "optional", "required"]
#: Bytes the signature adds to a MAVLink 2 frame (link id 1, timestamp 6, signature 6).
SIGNATURE_LEN_BYTES = 13
#: 2015-01-01T00:00:00Z, the epoch of MAVLink signing timestamps.
SIGNING_EPOCH_UNIX_S = 1420070400
#: A new stream's first timestamp may lag the newest seen by at most one minute (10 us ticks).
NEW_STREAM_WINDOW_TICKS = 60 * 100_000
#: How far ahead of the receiver's clock a timestamp may be (10 s: far above the skew of two
#: NTP-synchronised hosts, far below the one minute a poisoned frame could otherwise claim).
FUTURE_WINDOW_TICKS = 10 * 100_000
#: Timestamps each stream remembers above its floor (reordering tolerated within them).
REPLAY_WINDOW = 64
#: Streams a verifier tracks at most (memory bound against a flood of fresh stream ids).
MAX_STREAMS = 1024
_MAX_TICKS = (1 << 48) - 1


def unix_s_to_signing_ticks(unix_s: float) -> int:
    """A Unix time in seconds as a signing timestamp (10 us ticks since 2015-01-01 UTC)."""
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * 100_000))


def signing_key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key MAVProxy/QGC derive from a passphrase: SHA-256 of its UTF-8 bytes."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


@dataclass(frozen=True)
class SigningConfig:
    """Signing settings of one endpoint.

    ``initial_timestamp_ticks`` None uses the wall clock (never behind it, +1 per frame);
    an integer makes outgoing timestamps a pure counter from that value, so lockstep runs
    produce byte-identical frames.
    """

    secret_key: bytes
    link_id: int = 0
    policy: SigningPolicy = "required"
    initial_timestamp_ticks: int | None = None
    unsigned_allowed_ids: frozenset[int] = field(default_factory=frozenset)
    max_future_ticks: int | None = None
    #: with a value, signed frames on other link ids are refused (``wrong_link``)
    peer_link_ids: frozenset[int] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.secret_key, (bytes, bytearray)) or len(self.secret_key) != 32:
            raise MavlinkError("signing key must be exactly 32 bytes")
        if not 0 <= self.link_id <= 255:
            raise MavlinkError(f"signing link id must be 0..255, got {self.link_id}")
        if self.policy not in ("off", "optional", "required"):
            raise MavlinkError(f"signing policy must be off, optional or required, got {self.policy!r}")
        if self.initial_timestamp_ticks is not None and not 0 <= self.initial_timestamp_ticks <= _MAX_TICKS:
            raise MavlinkError("initial signing timestamp must fit in 48 bits")

    @property
    def signs_outgoing(self) -> bool:
        return self.policy != "off"


class SignatureVerdict(enum.Enum):
    """Outcome of checking one incoming frame against the signing policy."""

    ACCEPT_SIGNED = "accept_signed"
    ACCEPT_UNSIGNED = "accept_unsigned"
    REJECT_UNSIGNED = "reject_unsigned"
    REJECT_BAD_SIGNATURE = "reject_bad_signature"
    REJECT_REPLAY = "reject_replay"
    REJECT_FUTURE = "reject_future"
    REJECT_WRONG_LINK = "reject_wrong_link"
    REJECT_STREAMS_FULL = "reject_streams_full"

    @property
    def accepted(self) -> bool:
        return self in (SignatureVerdict.ACCEPT_SIGNED, SignatureVerdict.ACCEPT_UNSIGNED)


_TS = struct.Struct("<IH")


@dataclass
class _Stream:
    """One stream's freshness state: everything at or below ``floor`` is old; ``window`` holds
    the accepted timestamps above it (at most :data:`REPLAY_WINDOW`)."""

    floor: int
    window: set[int] = field(default_factory=set)

    def newest(self) -> int:
        return max(self.window, default=self.floor)


class SignatureVerifier:
    """Checks incoming frames; holds the per-stream timestamps (the only state of signing)."""

    def __init__(self, config: SigningConfig | None, clock_ticks: Callable[[], int] | None = None) -> None:
        self._config = config
        self._streams: dict[tuple[int, int, int], _Stream] = {}
        self._newest_ticks = 0
        self._clock = clock_ticks if clock_ticks is not None else wall_clock_ticks

    @property
    def config(self) -> SigningConfig | None:
        return self._config

    @property
    def stream_timestamps(self) -> dict[tuple[int, int, int], int]:
        """A copy of the newest accepted timestamp per ``(link_id, src_system, src_component)``."""
        return {k: v.newest() for k, v in self._streams.items()}

    def check(self, frame: bytes, signed: bool, msg_id: int, src_system: int, src_component: int) -> SignatureVerdict:
        """Verdict for one CRC-valid MAVLink 2 frame (``signed``: its incompat flag is set)."""
        cfg = self._config
        if cfg is None or cfg.policy == "off":
            return SignatureVerdict.ACCEPT_SIGNED if signed else SignatureVerdict.ACCEPT_UNSIGNED
        if not signed:
            if cfg.policy == "required" and msg_id not in cfg.unsigned_allowed_ids:
                return SignatureVerdict.REJECT_UNSIGNED
            return SignatureVerdict.ACCEPT_UNSIGNED
        if len(frame) < SIGNATURE_LEN_BYTES + 12:
            return SignatureVerdict.REJECT_BAD_SIGNATURE
        expected = hashlib.sha256(bytes(cfg.secret_key) + bytes(frame[:-6])).digest()[:6]
        if not hmac.compare_digest(expected, bytes(frame[-6:])):
            return SignatureVerdict.REJECT_BAD_SIGNATURE
        link_id = frame[-13]
        if cfg.peer_link_ids is not None and link_id not in cfg.peer_link_ids:
            return SignatureVerdict.REJECT_WRONG_LINK
        low, high = _TS.unpack(bytes(frame[-12:-6]))
        ticks = low + (high << 32)
        now = self._clock() if cfg.max_future_ticks is not None else None
        if now is not None and cfg.max_future_ticks is not None and ticks > now + cfg.max_future_ticks:
            return SignatureVerdict.REJECT_FUTURE
        key = (link_id, src_system, src_component)
        stream = self._streams.get(key)
        if stream is None:
            if ticks + NEW_STREAM_WINDOW_TICKS < self._newest_ticks:
                return SignatureVerdict.REJECT_REPLAY
            if len(self._streams) >= MAX_STREAMS:
                return SignatureVerdict.REJECT_STREAMS_FULL
            stream = self._streams[key] = _Stream(floor=-1)
        elif ticks <= stream.floor or ticks in stream.window or ticks < min(stream.window):
            return SignatureVerdict.REJECT_REPLAY
        stream.window.add(ticks)
        if len(stream.window) > REPLAY_WINDOW:
            oldest = min(stream.window)
            stream.window.discard(oldest)
            stream.floor = oldest
        self._newest_ticks = max(self._newest_ticks, ticks if now is None else min(ticks, now))
        return SignatureVerdict.ACCEPT_SIGNED


def wall_clock_ticks() -> int:
    """Now as a signing timestamp."""
    return unix_s_to_signing_ticks(time.time())
