"""How a vehicle process runs (:class:`VehicleConfig`), what it counts (:class:`VehicleCounters`),
where it enters the airspace, and the range limits on the commands it accepts."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from protocol.mavlink import Address
from protocol.mavlink.signing import SigningConfig
from protocol.scenario import Scenario

__all__ = [
    "MAX_FIRST_SLOT",
    "MAX_LEAD_S",
    "MAX_RATE_BITS_PER_USE",
    "MIN_LEAD_SLOTS",
    "ORPHAN_GRACE_S",
    "VehicleConfig",
    "VehicleCounters",
    "spawn_state",
]

#: A vehicle whose launcher ended waits this long (wall clock) for its GCS's end of run, then stops.
ORPHAN_GRACE_S = 2.0
#: The largest coding rate a command may carry: a signed command frame (488 bits) in one channel use.
MAX_RATE_BITS_PER_USE = 488.0
#: The first command may set the slot clock at most this far (a uint32 slot with room to count on).
MAX_FIRST_SLOT = (1 << 31) - 1
#: How far ahead of its next slot a vehicle accepts a command: this much simulated time (the
#: GCS's resume margin of 1 s plus as much again), and never fewer than 16 slots.
MAX_LEAD_S = 2.0
MIN_LEAD_SLOTS = 16
# A vehicle cut off from its GCS (no valid command for ``failsafe_s``: frozen, or the link was
# down) resynchronises like a restarted vehicle: the newest authentic, in-range command sets
# its clock even beyond the lead, and the slots that passed meanwhile are not flown (counted
# ``rejoin_skipped_slots``). A vehicle in contact never moves its clock on a far-future frame.


def spawn_state(scenario: Scenario, uas_id: int, start_m: tuple[float, float] | None = None) -> np.ndarray:
    """Where a vehicle enters the airspace when no spawn pose is given: its start, heading at
    its destination, at cruise speed. ``lawn-swipt run`` spawns each vehicle on its
    reference's first state instead (``--spawn``), as the in-process ``track`` loop does, so
    the two fly the same flight for the same seed.
    """
    uas = scenario.uas_by_id(uas_id)
    x0, y0 = start_m if start_m is not None else uas.start_m
    xf, yf = uas.destination_m
    return np.array([x0, y0, math.atan2(yf - y0, xf - x0), scenario.stream.cruise_speed_mps])


@dataclass(frozen=True)
class VehicleConfig:
    """How one vehicle process runs."""

    scenario: Scenario
    uas_id: int
    seed: int
    gcs: Address
    bind: Address = ("127.0.0.1", 0)
    outputs: tuple[Address, ...] = ()
    run_dir: Path | None = None
    idle_exit_s: float = 60.0
    spawn: tuple[float, float, float, float] | None = None
    signing: SigningConfig | None = None
    sign_gcs_link: bool = True
    failsafe_s: float = 1.0
    #: which limits the geofence keeps (:data:`uas_sim.geofence.FENCE_TYPES`)
    fence: str = "nfz"
    #: the outputs that also get the LAWN_* messages (the others: common-dialect messages only)
    lawn_outputs: frozenset[Address] = frozenset()
    #: what the GCS failsafe does (:data:`uas_sim.failsafe.FAILSAFE_ACTIONS`)
    failsafe_action: str = "hold"
    #: start disarmed on the ground at the start position (else armed in the air under the BS)
    on_ground: bool = False


@dataclass
class VehicleCounters:
    """What the vehicle dropped, by kind (also written to the log at the end)."""

    stale_commands: int = 0
    out_of_range_commands: int = 0
    foreign_commands: int = 0
    decoded: int = 0
    failed_decodes: int = 0
    skipped_slots: int = 0
    failsafe_events: int = 0
    failsafe_resumes: int = 0
    hold_slots: int = 0
    unlogged_rejected_datagrams: int = 0
    logged_rejected_datagrams: int = 0
    #: HEARTBEATs of other peers (a tool on an output or the operator port): heard, not dropped
    peer_heartbeats: int = 0
    extra: dict[str, int] = field(default_factory=dict)
