"""What the ground station knows of each vehicle: its address, state estimate, reports, silence.

The estimate is what the vehicle's LOCAL_POSITION_NED says: position and ground velocity,
turned into the paper-plane state ``[x, y, course, ground speed]`` the controllers take
(the same quantity the in-process loop feeds them, ``TruthModel.observed_state``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from protocol.frames import ned_to_plane
from protocol.mavlink import LINK_REPORT, Address, LinkReport, MavMessage

__all__ = ["FleetTracker", "VehicleTrack"]


@dataclass
class VehicleTrack:
    """The BS's view of one UAS."""

    uas_id: int
    address: Address | None = None
    estimate: np.ndarray | None = None
    last_heard_wall_s: float = -math.inf
    reports: dict[int, LinkReport] = field(default_factory=dict)
    lost: bool = False
    lost_events: int = 0
    reacquired_events: int = 0
    heartbeats: int = 0
    vehicle_t_s: float = 0.0  # the vehicle's own simulation time (LOCAL_POSITION_NED.time_boot_ms)
    last_report_slot: int = -1

    def mark_lost(self) -> None:
        """The vehicle fell silent: lost (no longer waited for) until it is heard again; counted."""
        self.lost = True
        self.lost_events += 1

    def update_position(self, msg: MavMessage) -> None:
        self.vehicle_t_s = max(self.vehicle_t_s, float(msg.time_boot_ms) * 1e-3)
        x, y, _ = ned_to_plane(float(msg.x), float(msg.y), float(msg.z))
        vx, vy = float(msg.vy), float(msg.vx)  # NED (north, east) velocity -> plane (east, north)
        if not all(math.isfinite(v) for v in (x, y, vx, vy)):
            return
        speed = math.hypot(vx, vy)
        course = math.atan2(vy, vx)
        if self.estimate is not None:
            prev = float(self.estimate[2])
            course = prev + math.remainder(course - prev, 2.0 * math.pi)
            if speed < 1e-9:
                course = prev
        self.estimate = np.array([x, y, course, speed])


class FleetTracker:
    """Routes incoming messages to the right :class:`VehicleTrack` by MAVLink system id."""

    def __init__(self, uas_ids: list[int]) -> None:
        self.tracks = {k: VehicleTrack(k) for k in uas_ids}
        self.unknown_systems = 0

    def on_message(self, msg: MavMessage, addr: Address, wall_s: float) -> VehicleTrack | None:
        """Update the sender's track; None for systems outside the scenario (counted)."""
        track = self.tracks.get(msg.get_srcSystem())
        if track is None:
            self.unknown_systems += 1
            return None
        track.address = addr
        track.last_heard_wall_s = wall_s
        if track.lost:
            track.lost = False
            track.reacquired_events += 1
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            track.update_position(msg)
        elif kind == LINK_REPORT:
            report = LinkReport.from_message(msg)
            track.reports[report.slot] = report
            track.last_report_slot = max(track.last_report_slot, report.slot)
            for old in [s for s in track.reports if s < report.slot - 64]:  # bounded memory on long runs
                del track.reports[old]
        elif kind == "HEARTBEAT":
            track.heartbeats += 1
        return track

    def on_ignored(self, src_system: int) -> None:
        """A frame the station does not apply (not verified either): only counted if its sender is unknown."""
        if src_system not in self.tracks:
            self.unknown_systems += 1

    def mark_silent(self, wall_s: float, lost_after_s: float, ignore: frozenset[int] = frozenset()) -> list[int]:
        """Mark vehicles silent for more than ``lost_after_s`` as lost (except ``ignore``: e.g. those
        done, which are no longer commanded and so fly no more slots); returns the newly lost ids."""
        newly = []
        for track in self.tracks.values():
            if (
                track.uas_id not in ignore
                and not track.lost
                and track.address is not None
                and wall_s - track.last_heard_wall_s > lost_after_s
            ):
                track.mark_lost()
                newly.append(track.uas_id)
        return newly

    def next_free_slot(self, dt_s: float) -> int:
        """The first slot no vehicle has flown yet (0 for a fresh run; later for a GCS that
        joins a run whose vehicles kept flying, e.g. in failsafe hold)."""
        slots = [
            max(t.last_report_slot + 1, int(math.ceil(t.vehicle_t_s / dt_s - 1e-9)))
            for t in self.tracks.values()
            if t.address is not None
        ]
        return max(slots, default=0)
