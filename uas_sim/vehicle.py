"""The vehicle process loop: MAVLink in, FBL decode draw, truth dynamics, telemetry out, MCAP.

A vehicle steps one slot when the BS's LAWN_SLOT_COMMAND for that slot arrives (the GCS
paces the run: as fast as the machine allows in lockstep, every dt of wall clock in real
time). Per slot: the side-channel transmit configuration and the command's PS ratio give
the true SINR at the true position, the seeded draw decides whether the command decodes,
the decode-failure policy picks what to fly, the truth model integrates dt with wind, the
battery harvests, and the vehicle reports LOCAL_POSITION_NED, ATTITUDE, GLOBAL_POSITION_INT
and LAWN_LINK_REPORT (in that order), plus the slower standard streams on simulation time.

Security: frames to and from the GCS are MAVLink 2 signed (``VehicleConfig.signing``); under
policy ``required`` the codec refuses and counts every unsigned frame but HEARTBEAT and
RADIO_STATUS, and those change nothing here (counted ``unsigned_not_applied``; a HEARTBEAT from
elsewhere than the GCS's address, a tool on an output, is counted as a heard peer,
``peer_heartbeats``, not as dropped input): no command,
parameter, mission, setpoint, side-channel frame or request is obeyed or answered unsigned;
bad signatures, replays and future-stamped frames are refused and counted by the codec.
Telemetry to extra outputs is unsigned, so tools that do not sign can read it, and each output
numbers its frames itself (its own MAVLink sequence, so a tool counts no loss); the project's
LAWN_* messages go only to the outputs in ``VehicleConfig.lawn_outputs``, so a tool that knows
only the common dialect sees no unknown frame.

Range checks, signed or not (each refusal counted in ``CountersRecord.rejected`` or its own
counter): a slot command must be for a slot no earlier than the next one flown and at most
:attr:`VehicleSim.max_lead_slots` ahead of it (a far-future slot would be flown as a burst of
skipped slots), with u finite, alpha in [0, 1] (0: no data stream, an unserved UAS), rate in (0, :data:`MAX_RATE_BITS_PER_USE`],
blocklength >= 1 and eps in (0, 1); of the commands that arrive together (a vehicle that was
frozen reads its queue at once) only the newest is flown, the others are ``superseded``; a
vehicle cut off from the GCS for ``failsafe_s`` takes the newest command's slot as its clock
even beyond the lead (as a restarted vehicle does), without flying the slots that passed. A
side-channel configuration must be for such a slot, finite, and radiate at most Pmax (see
:class:`~protocol.mavlink.TxConfigAssembler`). The u flown is clipped to the actuator box and
logged as applied; the link report's values are clamped to float32 so it always encodes.

Failsafe (an autopilot's GCS failsafe): once flying, a vehicle that has had no valid command
and no authentic GCS heartbeat for ``failsafe_s`` of wall clock enters hold: it flies slots
on its own wall clock (every dt), brakes to the hold speed and circles a loiter centre that
stays clear of every NFZ over time (:mod:`uas_sim.loiter`: where the failsafe began if clear,
moved when a mover comes near; :func:`hold_input`), shows the failsafe action's mode (AUTO.LOITER,
AUTO.LAND or AUTO.RTL) with MAV_STATE_CRITICAL in HEARTBEAT and the command link unhealthy in
SYS_STATUS, and resumes (OFFBOARD) at the next valid command (flying in hold any slots between
its own clock and the command's slot). A decode failure is not a failsafe: the vehicle stays in
OFFBOARD, ACTIVE, flying the decode-failure policy.

Flight phases (:mod:`uas_sim.modes`, PX4's custom modes): launched by ``lawn-swipt run`` a
vehicle starts armed in the air in OFFBOARD, waiting for the BS's first command, so the BS's
flight starts as before; with ``on_ground`` it starts disarmed on the ground (AUTO.LOITER,
STANDBY). COMMAND_LONG / COMMAND_INT arm, take off (a climb in place on the wall clock, or on
the BS's slots if they come), hold, reposition, return, land (a descent in place), set modes
(:mod:`uas_sim.commands`); each gets one COMMAND_ACK to the requester's ids and every transition
a STATUSTEXT. A vehicle flies slots on its own wall clock (:meth:`VehicleSim._self_paced`) in
failsafe and when airborne in a mode the BS does not fly (hold, return, mission via
:attr:`VehicleSim.setpoint_source`, an operator's offboard setpoints) while no BS command comes;
a commanded mode also replaces the BS's input in the slots the BS does command. When the BS
is done with a UAS (arrived) it commands NAV_LAND: the vehicle descends where it is, touches
down, disarms (STANDBY, ON_GROUND) and keeps streaming (every 0.2 s) until the end of the run.
Commands from tools that cannot sign come in on the operator port only (:mod:`uas_sim.operator`).

Geofence: every input about to fly (command, held command, setpoint, hold) passes
:mod:`uas_sim.geofence` (``VehicleConfig.fence``); a limited one is logged, counted and announced.

A vehicle that has not flown yet takes its slot clock from the first valid command, so a
restarted vehicle process rejoins a run in progress.

End of run: on the GCS's LAWN_END_OF_RUN (signed and fresh under ``required``, like every
command) a vehicle still in the air lands and disarms at once where it is (an immediate
touchdown, no simulated descent): HEARTBEAT without the armed flag and MAV_STATE_STANDBY, EXTENDED_SYS_STATE
ON_GROUND, SYS_STATUS with the flight controllers and motors present but not enabled, altitude
and velocity 0. It sends that telemetry at once with LAWN_END_OF_RUN_ACK, logs a
:class:`~logs.records.LandedRecord`, flies no further slot and ends its loop (the process then
finishes its log and exits 0). A vehicle whose launcher ends (``parent_gone``) waits
``ORPHAN_GRACE_S`` for that (its GCS stops too), then stops anyway.
"""

from __future__ import annotations

import math
import select

from logs.recorder import sim_time_ns
from logs.records import CountersRecord, TruthRecord
from uas_sim.hold import HoldSettings, hold_input
from uas_sim.vehicle_config import ORPHAN_GRACE_S, VehicleConfig, VehicleCounters, spawn_state
from uas_sim.vehicle_intake import VehicleIntake

__all__ = [
    "ORPHAN_GRACE_S",
    "HoldSettings",
    "VehicleConfig",
    "VehicleCounters",
    "VehicleSim",
    "hold_input",
    "spawn_state",
]


class VehicleSim(VehicleIntake):
    """One simulated UAS: its truth model, receiver, battery, services and MAVLink endpoint.

    The loop (poll, run) and the end-of-run records; the rest in its bases, one concern each:
    :class:`~uas_sim.vehicle_state.VehicleState` (state, parameters),
    :class:`~uas_sim.vehicle_telemetry.VehicleTelemetry` (telemetry out),
    :class:`~uas_sim.vehicle_flight.VehicleFlight` (one slot),
    :class:`~uas_sim.vehicle_own_clock.VehicleOwnClock` (failsafe and own-clock flight),
    :class:`~uas_sim.vehicle_intake.VehicleIntake` (input and authentication).
    """

    def poll(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for datagrams and handle all that arrived; say hello until started."""
        self._idle_tick()
        if self.operator is not None:
            self._poll_operator(timeout_s)
            timeout_s = 0.0
        if self.transport.wait(timeout_s):
            admitted = [(data, addr) for data, addr in self.transport.recv_all() if self._admit(data, addr)]
            batch = [(data, addr, self.codec.parse_datagram(data)) for data, addr in admitted]
            self._batch_cut_off = self._cut_off()  # before the batch's own heartbeats count as contact
            newest = self._newest_command_slot([result for _, _, result in batch])
            for data, addr, result in batch:  # of the commands that came together only the newest flies
                self._apply(data, addr, result, newest)
                self.flush_outbox()
        for (name, fields), to in self.link.mission.retransmits(self._wall()):  # a lost upload request
            self._send(name, fields, to=to)
            self.flush_outbox()
        self.check_failsafe()
        if self.log is not None:
            self.log.maybe_flush()

    def _poll_operator(self, timeout_s: float) -> None:
        """Wait on both ports up to ``timeout_s``; handle what the operator port received."""
        assert self.operator is not None
        ready, _, _ = select.select([self.transport.fileno(), self.operator.transport.fileno()], [], [], timeout_s)
        if self.operator.transport.fileno() in ready:
            for addr, result in self.operator.receive(self._wall(), self.next_slot):
                self._on_operator(addr, result)

    def run(self) -> int:
        """Serve until asked to stop (signal) or the GCS has been silent for ``idle_exit_s``."""
        orphaned_wall = math.inf
        while not self.stop_requested:
            self.poll(self._poll_timeout_s())
            if self._wall() - self._last_gcs_wall > self.config.idle_exit_s:
                break
            if orphaned_wall == math.inf and self.parent_gone():
                orphaned_wall = self._wall()  # its GCS, orphaned too, is ending the run: wait for that
            if self._wall() - orphaned_wall > ORPHAN_GRACE_S:
                break
        return 0

    def write_final_state(self) -> None:
        """Log the state at the start of the next (never flown) slot: the end of the flight."""
        if self.log is None:
            return
        st, b = self.truth.state, self.battery.state()
        self.log.write_record(
            TruthRecord(
                slot=self.next_slot,
                t_s=self.t_s,
                uas_id=self.uas.id,
                x_m=float(st[0]),
                y_m=float(st[1]),
                theta_rad=float(st[2]),
                v_mps=float(st[3]),
                u_applied_mps2=(0.0, 0.0),
                battery_energy_j=b.energy_j,
                battery_soc=b.soc,
                harvested_energy_j=b.harvested_j,
                final=True,
            ),
            sim_time_ns(self.t_s),
        )

    def counters_record(self) -> CountersRecord:
        """Drop and decode counters plus the parser's totals, for the log and the summary."""
        c = self.counters
        return CountersRecord(
            uas_id=self.uas.id,
            slots=self.next_slot,
            decoded=c.decoded,
            failed_decodes=c.failed_decodes,
            stale_commands=c.stale_commands,
            out_of_range_commands=c.out_of_range_commands,
            foreign_commands=c.foreign_commands,
            skipped_slots=c.skipped_slots,
            rejected_setpoints=self.services.rejected_setpoints,
            failsafe_events=c.failsafe_events,
            failsafe_resumes=c.failsafe_resumes,
            hold_slots=c.hold_slots,
            unlogged_rejected_datagrams=c.unlogged_rejected_datagrams,
            unapplicable=dict(c.extra),
            signing=self.config.signing.policy if self.config.signing is not None and self._signing_on else "off",
            tx_chunks_bad=self.assembler.bad_chunks,
            tx_slots_dropped=self.assembler.dropped_slots,
            parser=self.codec.stats.as_dict(),
            rejected={**self.rejected, **self.services.rejected, **self.link.rejected, **self.link.mission.rejected},
            kernel_dropped=self.transport.kernel_dropped,
            fence_limited_slots=self.fence.monitor.limited_slots,
            fence_episodes=self.fence.monitor.episodes,
            fence_breaches=self.fence.monitor.breaches,
            fence_breach_slots=self.fence.monitor.breach_slots,
            peer_heartbeats=c.peer_heartbeats,
        )
