"""The operator link: one extra UDP port where a tool that cannot sign (MAVSDK, MAVProxy,
QGroundControl) may command the vehicle, in the spirit of ArduPilot's per-link option to accept
unsigned frames.

Only configured explicitly (``python -m uas_sim --operator-port P``, ``lawn-swipt run
--operator-port P``; default: none) and never the base station's link: the signed link keeps
refusing every unsigned frame (no reply, counted), whatever the operator port does. What an
operator may send here: COMMAND_LONG / COMMAND_INT (modes, arming, takeoff, land, return, hold,
reposition, message requests), parameter and mission requests, SET_POSITION_TARGET_LOCAL_NED
setpoints (offboard). The base station's own messages (LAWN_*) are refused on this port and
counted (``operator_lawn_refused``): an operator cannot fly a slot or end the run.

Every source is rate-limited as on the other ports (:mod:`protocol.mavlink.ratelimit`); a source
that sent a valid frame within :data:`PEER_TIMEOUT_S` gets the vehicle's telemetry (common dialect
only, its own sequence numbers) from this port, as an autopilot streams to a GCS that spoke first.
"""

from __future__ import annotations

import math

from protocol.mavlink import Address, MavCodec, UdpTransport
from protocol.mavlink.codec import ParseResult
from protocol.mavlink.ratelimit import SourceRateLimiter, peer_rate_limit

__all__ = ["MAX_PEERS", "PEER_TIMEOUT_S", "OperatorLink"]

#: a peer that has been silent this long (wall clock) gets no more telemetry
PEER_TIMEOUT_S = 5.0
#: at most this many peers at once get telemetry (a flood of sources cannot make the vehicle stream to all)
MAX_PEERS = 4


class OperatorLink:
    """The operator port's socket, parser, rate limiter and the peers it streams to."""

    def __init__(self, bind: Address, system_id: int, dt_s: float) -> None:
        self.transport = UdpTransport(bind=bind)
        self.system_id = system_id
        self._parser = MavCodec(system_id, 1)  # no signing: the unsigned frames this port is for
        self.limiter = SourceRateLimiter(peer_rate_limit(dt_s, 0))
        #: each peer's last valid frame (wall clock) and its own codec (its own sequence numbers)
        self._heard: dict[Address, float] = {}
        self._codecs: dict[Address, MavCodec] = {}
        self.rate_limited = 0

    @property
    def local_address(self) -> Address:
        return self.transport.local_address

    def receive(self, wall_s: float, slot: int) -> list[tuple[Address, ParseResult]]:
        """The datagrams waiting now that their sources' limits admit, parsed; valid senders become peers."""
        out = []
        for data, addr in self.transport.recv_all():
            if not self.limiter.allow(addr, len(data), wall_s, slot):
                self.rate_limited += 1
                continue
            result = self._parser.parse_datagram(data)
            if result.received and (addr in self._heard or len(self.peers(wall_s)) < MAX_PEERS):
                self._heard[addr] = wall_s
            out.append((addr, result))
        return out

    def peers(self, wall_s: float) -> list[Address]:
        """The peers heard within :data:`PEER_TIMEOUT_S` (the others forgotten)."""
        for addr in [a for a, t in self._heard.items() if wall_s - t > PEER_TIMEOUT_S]:
            del self._heard[addr]
            self._codecs.pop(addr, None)
        return list(self._heard)

    def is_peer(self, addr: Address) -> bool:
        return addr in self._heard

    def codec(self, addr: Address) -> MavCodec:
        """The codec (sequence) of frames to ``addr``."""
        if addr not in self._codecs:
            self._codecs[addr] = MavCodec(self.system_id, 1, dialect=self._parser.dialect)
        return self._codecs[addr]

    def last_heard(self, addr: Address) -> float:
        return self._heard.get(addr, -math.inf)

    def close(self) -> None:
        self.transport.close()
