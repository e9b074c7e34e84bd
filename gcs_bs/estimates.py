"""What the ground station knows of each vehicle: its address, state estimate, reports, silence.

The estimate is what the vehicle's LOCAL_POSITION_NED says: position and ground velocity,
turned into the paper-plane state ``[x, y, course, ground speed]`` the controllers take
(the same quantity the in-process loop feeds them, ``TruthModel.observed_state``).

Nothing is applied unchecked (:meth:`FleetTracker.on_message`): a position must be finite
and within :data:`MAX_POSITION_M` / :data:`MAX_SPEED_MPS`, a link report finite with eps and
state of charge in [0, 1] and for a slot the station has commanded. A frame that fails is
counted in ``FleetTracker.rejected`` by kind and changes nothing, not even the vehicle's
address or liveness (which only a frame that passes, and under signing ``required`` a signed
one, may set: the station filters unsigned frames before they reach the tracker).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from protocol.frames import ned_to_plane
from protocol.mavlink import LINK_REPORT, Address, LinkReport, MavMessage

__all__ = ["MAX_POSITION_M", "MAX_SPEED_MPS", "FleetTracker", "VehicleTrack", "valid_link_report", "valid_position"]

#: A reported position further than this from the origin (either axis) is refused (m).
MAX_POSITION_M = 1.0e6
#: A reported ground speed above this is refused (m/s).
MAX_SPEED_MPS = 1.0e3


def valid_position(msg: MavMessage) -> bool:
    """LOCAL_POSITION_NED values a tracker may apply: finite, within the bounds above."""
    values = (float(msg.x), float(msg.y), float(msg.z), float(msg.vx), float(msg.vy))
    return (
        all(math.isfinite(v) for v in values)
        and max(abs(values[0]), abs(values[1]), abs(values[2])) <= MAX_POSITION_M
        and math.hypot(values[3], values[4]) <= MAX_SPEED_MPS
    )


def valid_link_report(report: LinkReport, max_slot: int | None) -> bool:
    """A LAWN_LINK_REPORT the station may absorb: finite, eps and SoC in [0, 1], a slot commanded."""
    finite = all(
        math.isfinite(v)
        for v in (report.sinr, report.eps, report.harvested_power_w, report.harvested_energy_j, report.battery_energy_j)
    )
    return (
        finite
        and report.sinr >= 0.0
        and 0.0 <= report.eps <= 1.0
        and 0.0 <= report.battery_soc <= 1.0
        and report.harvested_power_w >= 0.0
        and (max_slot is None or report.slot <= max_slot)
    )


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
    positions: int = 0  # LOCAL_POSITION_NED applied (a decision whose count did not move used a stale estimate)

    def mark_lost(self) -> None:
        """The vehicle fell silent: lost (no longer waited for) until it is heard again; counted."""
        self.lost = True
        self.lost_events += 1

    def update_position(self, msg: MavMessage) -> None:
        """Apply a LOCAL_POSITION_NED that passed :func:`valid_position`."""
        self.vehicle_t_s = max(self.vehicle_t_s, float(msg.time_boot_ms) * 1e-3)
        self.positions += 1
        x, y, _ = ned_to_plane(float(msg.x), float(msg.y), float(msg.z))
        vx, vy = float(msg.vy), float(msg.vx)  # NED (north, east) velocity -> plane (east, north)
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
        #: frames refused by the range checks, by kind (``bad_position``, ``bad_link_report``)
        self.rejected: dict[str, int] = {}

    def count_rejected(self, kind: str) -> None:
        """Count one refused frame of ``kind``."""
        self.rejected[kind] = self.rejected.get(kind, 0) + 1

    def on_message(
        self, msg: MavMessage, addr: Address, wall_s: float, max_slot: int | None = None
    ) -> VehicleTrack | None:
        """Update the sender's track; None for systems outside the scenario (counted) and for
        frames that fail the range checks (counted; no field of the track changes, not even its
        address). ``max_slot``: the newest slot commanded (a report beyond it is refused)."""
        track = self.tracks.get(msg.get_srcSystem())
        if track is None:
            self.unknown_systems += 1
            return None
        kind = msg.get_type()
        report = None
        try:
            if kind == "LOCAL_POSITION_NED" and not valid_position(msg):
                self.count_rejected("bad_position")
                return None
            if kind == LINK_REPORT:
                report = LinkReport.from_message(msg)
                if not valid_link_report(report, max_slot):
                    self.count_rejected("bad_link_report")
                    return None
        except (ValueError, OverflowError):  # a field value that does not convert
            self.count_rejected(f"bad_{kind.lower()}")
            return None
        track.address = addr
        track.last_heard_wall_s = wall_s
        if track.lost:
            track.lost = False
            track.reacquired_events += 1
        if kind == "LOCAL_POSITION_NED":
            track.update_position(msg)
        elif report is not None:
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
