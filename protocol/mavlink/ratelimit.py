"""Per-source admission of received datagrams: a token bucket per source address, and a byte
budget per source for the rejected datagrams a process logs.

Both ends (the GCS and each vehicle) pass every datagram through a :class:`SourceRateLimiter`
before parsing it, and log a datagram without a trusted frame only through a
:class:`RejectLogBudget`. A source is a UDP (host, port): each sender has its own budget, so a
flood from one socket cannot spend anyone else's.

**Sizing** (:func:`peer_rate_limit`). What a genuine peer sends one receiver, at most:

* *per slot of the receiver's clock*: the GCS sends a vehicle one slot datagram (side channel
  and command) and at most one HEARTBEAT (one per simulated second, i.e. at most one per slot);
  a vehicle sends the GCS one telemetry datagram per datagram it answers (the slot's, and at most
  one for a HEARTBEAT): **<= 2 datagrams per slot**;
* *per second of wall clock*, whatever the slots do: the GCS's keepalive HEARTBEATs while it waits
  (every 0.5 s: 2/s), its LAWN_END_OF_RUN repeats (5 within 1 s), a vehicle's hellos before its
  first command (every 0.2 s: 5/s) and its failsafe-hold slots (one telemetry datagram per dt of
  wall clock): **<= 12 + 1/dt datagrams per second**;
* each datagram at most ``max_datagram_bytes`` long (the GCS's: the signed side channel plus
  command, :func:`~protocol.mavlink.codec.side_channel_datagram_bytes`; a vehicle's telemetry is
  shorter than the floor of 4 KiB).

The bucket refills ``PER_SLOT_DATAGRAMS`` = 16 datagrams per slot the *receiver* advances (8x the
genuine 2) plus ``PER_S_HEADROOM`` = 8 x (12 + 1/dt) per wall second (8x), and holds a burst of
``BURST_DATAGRAMS`` = 256 (what a genuine peer sends in 128 slots, or 21 s of wall clock at
dt = 0.1 s); bytes refill at the same rates times ``max_datagram_bytes``. A genuine peer spends at
most 1/8 of each refill, so its bucket never empties: it is never limited (the tests' clean and
fuzzed runs count ``rate_limited`` 0 for it). In lockstep the credit per slot is what keeps a fast
run (hundreds of slots per second) unlimited; a source that sends more is dropped before parsing,
counted (``rate_limited``), and at most a burst plus 16 datagrams per slot reaches the parser.

The source table is bounded (``MAX_SOURCES``): a bucket that has refilled is the same as a new one
and is forgotten first; when every tracked source is still spending, new ones share one bucket.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.mavlink.transport import Address

__all__ = [
    "BURST_DATAGRAMS",
    "LOGGED_REJECT_BYTES",
    "MAX_SOURCES",
    "PER_SLOT_DATAGRAMS",
    "PER_S_HEADROOM",
    "REJECT_LOG_BYTES_PER_SOURCE",
    "RateLimit",
    "RejectLogBudget",
    "SourceRateLimiter",
    "peer_rate_limit",
]

#: genuine peers send <= 2 datagrams per slot: the bucket refills 8x that
PER_SLOT_DATAGRAMS = 16
#: genuine peers send <= 12 + 1/dt datagrams per wall second: the bucket refills 8x that
PER_S_HEADROOM = 8
#: the bucket's capacity in datagrams
BURST_DATAGRAMS = 256
#: the largest genuine datagram assumed, at least (a vehicle's telemetry datagram is < 1 KiB)
MIN_DATAGRAM_BYTES = 4096
#: sources tracked at once (each a few floats); beyond it new sources share one bucket
MAX_SOURCES = 1024
#: a rejected datagram is logged truncated to this many bytes (its start shows what it was) ...
LOGGED_REJECT_BYTES = 512
#: ... and only while its source's budget of logged bytes lasts; then it is only counted
REJECT_LOG_BYTES_PER_SOURCE = 16 * 1024
#: what a logged datagram costs beyond its bytes (an MCAP message record's header, about)
RECORD_OVERHEAD_BYTES = 32
#: sources with a budget of their own; the rest share one (at most 65 x 16 KiB logged in all)
MAX_LOGGING_SOURCES = 64


@dataclass(frozen=True)
class RateLimit:
    """A token bucket's refill rates and capacity, in datagrams and in bytes."""

    per_slot_datagrams: float
    per_s_datagrams: float
    burst_datagrams: float
    per_slot_bytes: float
    per_s_bytes: float
    burst_bytes: float


def peer_rate_limit(dt_s: float, max_datagram_bytes: int) -> RateLimit:
    """The limit for one source at a receiver whose slots last ``dt_s`` and whose genuine peer
    sends datagrams of at most ``max_datagram_bytes`` (see the module docstring for the numbers)."""
    size = float(max(int(max_datagram_bytes), MIN_DATAGRAM_BYTES))
    per_s = PER_S_HEADROOM * (12.0 + 1.0 / max(float(dt_s), 1e-6))
    return RateLimit(
        per_slot_datagrams=PER_SLOT_DATAGRAMS,
        per_s_datagrams=per_s,
        burst_datagrams=BURST_DATAGRAMS,
        per_slot_bytes=PER_SLOT_DATAGRAMS * size,
        per_s_bytes=per_s * size,
        burst_bytes=BURST_DATAGRAMS * size,
    )


class _Bucket:
    __slots__ = ("bytes", "datagrams", "slot", "wall_s")

    def __init__(self, limit: RateLimit, wall_s: float, slot: int) -> None:
        self.datagrams = limit.burst_datagrams
        self.bytes = limit.burst_bytes
        self.wall_s = wall_s
        self.slot = slot

    def refill(self, limit: RateLimit, wall_s: float, slot: int) -> None:
        dt = max(0.0, wall_s - self.wall_s)
        ds = max(0, slot - self.slot)
        self.datagrams = min(
            limit.burst_datagrams, self.datagrams + dt * limit.per_s_datagrams + ds * limit.per_slot_datagrams
        )
        self.bytes = min(limit.burst_bytes, self.bytes + dt * limit.per_s_bytes + ds * limit.per_slot_bytes)
        self.wall_s = max(self.wall_s, wall_s)
        self.slot = max(self.slot, slot)

    def full(self, limit: RateLimit) -> bool:
        return self.datagrams >= limit.burst_datagrams and self.bytes >= limit.burst_bytes


class SourceRateLimiter:
    """A token bucket per source address: :meth:`allow` admits a datagram or refuses (and counts) it."""

    def __init__(self, limit: RateLimit, max_sources: int = MAX_SOURCES) -> None:
        self.limit = limit
        self.max_sources = max_sources
        self._buckets: dict[Address | None, _Bucket] = {}
        #: datagrams and bytes refused, in all
        self.limited_datagrams = 0
        self.limited_bytes = 0
        #: sources that had at least one datagram refused
        self.limited_sources: set[Address | None] = set()

    def allow(self, source: Address, size_bytes: int, wall_s: float, slot: int) -> bool:
        """Whether a datagram of ``size_bytes`` from ``source`` may be parsed now (``slot``: the
        receiver's slot clock, ``wall_s``: its monotonic clock); a refusal is counted."""
        bucket = self._bucket(source, wall_s, slot)
        if bucket.datagrams >= 1.0 and bucket.bytes >= size_bytes:
            bucket.datagrams -= 1.0
            bucket.bytes -= size_bytes
            return True
        self.limited_datagrams += 1
        self.limited_bytes += size_bytes
        if len(self.limited_sources) < self.max_sources:
            self.limited_sources.add(source)
        return False

    def _bucket(self, source: Address, wall_s: float, slot: int) -> _Bucket:
        key: Address | None = source
        bucket = self._buckets.get(key)
        if bucket is None:
            if len(self._buckets) >= self.max_sources:
                self._forget_refilled(wall_s, slot)
            if len(self._buckets) >= self.max_sources:
                key = None  # every tracked source still spending: the newcomers share one bucket
                bucket = self._buckets.get(key)
            if bucket is None:
                bucket = self._buckets[key] = _Bucket(self.limit, wall_s, slot)
                return bucket
        bucket.refill(self.limit, wall_s, slot)
        return bucket

    def _forget_refilled(self, wall_s: float, slot: int) -> None:
        for key, bucket in list(self._buckets.items()):
            bucket.refill(self.limit, wall_s, slot)
            if key is not None and bucket.full(self.limit):
                del self._buckets[key]


class RejectLogBudget:
    """What of a rejected datagram may be logged: its first ``LOGGED_REJECT_BYTES`` while its
    source has logged fewer than ``REJECT_LOG_BYTES_PER_SOURCE``; after that nothing (counted)."""

    def __init__(
        self,
        per_source_bytes: int = REJECT_LOG_BYTES_PER_SOURCE,
        truncate_bytes: int = LOGGED_REJECT_BYTES,
        max_sources: int = MAX_LOGGING_SOURCES,
    ) -> None:
        self.per_source_bytes = per_source_bytes
        self.truncate_bytes = truncate_bytes
        self.max_sources = max_sources
        self._spent: dict[Address | None, int] = {}
        self.logged = 0
        self.unlogged = 0

    def admit(self, source: Address, data: bytes) -> bytes | None:
        """The bytes of ``data`` to log (truncated), or None once ``source``'s budget is spent."""
        key: Address | None = source if source in self._spent or len(self._spent) < self.max_sources else None
        spent = self._spent.get(key, 0)
        part = data[: self.truncate_bytes]
        cost = len(part) + RECORD_OVERHEAD_BYTES
        if spent + cost > self.per_source_bytes:
            self.unlogged += 1
            return None
        self._spent[key] = spent + cost
        self.logged += 1
        return bytes(part)
