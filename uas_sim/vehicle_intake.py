"""A vehicle's input: admission (rate limit), the signing policy (what may act), logging of received
datagrams, the range checks on slot commands and side-channel configurations, the dispatch to
commands, link services and setpoints, the operator port, and the end of run."""

from __future__ import annotations

import math

from logs.recorder import sim_time_ns
from logs.records import LandedRecord
from protocol.mavlink import (
    END_OF_RUN,
    END_OF_RUN_ACK,
    GCS_SYSTEM_ID,
    SLOT_COMMAND,
    TX_BEAM,
    TX_CONFIG,
    Address,
    MavMessage,
    Received,
    SlotCommand,
)
from protocol.mavlink.codec import MAX_DATAGRAM_BYTES, ParseResult
from protocol.mavlink.messages import END_REASON_NAMES
from uas_sim import modes as md
from uas_sim.commands import FLIGHT_COMMANDS, CommandRequest, command_ack, decide_flight_command
from uas_sim.services import FIELD_VALUE_ERRORS
from uas_sim.vehicle_config import MAX_FIRST_SLOT, MAX_RATE_BITS_PER_USE
from uas_sim.vehicle_own_clock import VehicleOwnClock

__all__ = ["VehicleIntake"]

_RESULT_NAMES = {1: "temporarily rejected", 2: "denied", 3: "unsupported", 4: "failed"}


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _command_values_ok(cmd: SlotCommand) -> bool:
    """A command's values in range: u finite, alpha in [0, 1], rate in (0, max], l >= 1, eps in (0, 1).
    alpha = 0 is the base station's "no data stream for you this slot" (an unserved UAS harvests
    everything and cannot decode): a valid command, flown and drawn like any other."""
    return (
        _finite(cmd.u1_mps2, cmd.u2_mps2, cmd.alpha, cmd.rate_bits_per_use, cmd.target_eps)
        and 0.0 <= cmd.alpha <= 1.0
        and cmd.blocklength >= 1
        and 0.0 < cmd.rate_bits_per_use <= MAX_RATE_BITS_PER_USE
        and 0.0 < cmd.target_eps < 1.0
    )


class VehicleIntake(VehicleOwnClock):
    """Command intake and authentication: what came in, whether it may act, and what it does."""

    def handle_datagram(self, data: bytes, addr: Address) -> None:
        """Parse one datagram; apply what is valid, count the rest; never raises on bad input.

        Every datagram with a frame that may act (:meth:`_trusted`) is logged raw; the others are
        logged truncated within their source's budget and then only counted (a source over its
        rate limit is not even parsed).
        """
        if not self._admit(data, addr):
            return
        result = self.codec.parse_datagram(data)
        self._batch_cut_off = self._cut_off()
        self._apply(data, addr, result, self._newest_command_slot([result]))
        self.flush_outbox()

    def _admit(self, data: bytes, addr: Address) -> bool:
        """Whether the source's rate limit admits ``data`` (:mod:`protocol.mavlink.ratelimit`); counted if not."""
        if self.limiter.allow(addr, len(data), self._wall(), self.next_slot):
            return True
        self._count("rate_limited")
        return False

    def _trusted(self, rx: Received) -> bool:
        """Whether a frame may change anything: signed, under policy ``required``."""
        return rx.signed or not self._signed_only

    def _newest_command_slot(self, results: list[ParseResult]) -> int | None:
        """The newest slot of the trusted commands for this vehicle among ``results`` (within the lead)."""
        cmds = [
            SlotCommand.from_message(rx.message)
            for result in results
            for rx in result.received
            if rx.name == SLOT_COMMAND and self._trusted(rx)
        ]
        cut_off = self._batch_cut_off
        slots = [
            c.slot
            for c in cmds
            if c.target_system == self.config.uas_id
            and _command_values_ok(c)
            and (self._in_window(c.slot) or (cut_off and self.next_slot <= c.slot <= MAX_FIRST_SLOT))
        ]
        return max(slots, default=None)

    def _cut_off(self) -> bool:
        """No valid command for ``failsafe_s`` (in failsafe, or about to be: e.g. just resumed after SIGSTOP)."""
        return self.started and (self.failsafe or self._wall() - self._last_valid_wall > self.failsafe_s)

    def _apply(self, data: bytes, addr: Address, result: ParseResult, newest_slot: int | None) -> None:
        """Log and dispatch one parsed datagram (commands older than ``newest_slot`` are superseded)."""
        t_ns = sim_time_ns(self.t_s)
        self._newest_slot = newest_slot
        if self.log is not None:
            trusted = any(self._trusted(rx) for rx in result.received)
            logged = bytes(data[:MAX_DATAGRAM_BYTES]) if trusted else self.reject_log.admit(addr, data)
            if logged is not None:
                self._deferred.append((self.log.write_mavlink, ("rx", self.peer_label(addr), logged, t_ns)))
            self.counters.logged_rejected_datagrams = self.reject_log.logged
            self.counters.unlogged_rejected_datagrams = self.reject_log.unlogged
        for rx in result.received:
            try:
                self._dispatch(rx, addr)
            except FIELD_VALUE_ERRORS as exc:  # a well-formed frame whose field values do not convert
                key = f"unapplicable_{type(exc).__name__}"
                self.counters.extra[key] = self.counters.extra.get(key, 0) + 1

    def _in_window(self, slot: int) -> bool:
        """A slot a command or configuration may be for: not passed, not beyond the lead."""
        if not self.started:
            return 0 <= slot <= MAX_FIRST_SLOT
        return self.next_slot <= slot <= self.next_slot + self.max_lead_slots

    def _dispatch(self, rx: Received, addr: Address) -> None:
        msg, kind = rx.message, rx.name
        if not self._trusted(rx) and addr in self.config.outputs and self.link.owns(msg):
            self._link_request(msg, False, addr)  # a read on a telemetry output (uas_sim.link_services)
            return
        if kind == "HEARTBEAT" and addr != self.config.gcs:  # a tool saying hello (MAVProxy, QGC; system 255
            self.counters.peer_heartbeats += 1  # as the GCS, so told apart by address): heard, not dropped
            if not self._trusted(rx):
                return
        if not self._trusted(rx):  # the allow-list (HEARTBEAT, RADIO_STATUS) informs; it changes nothing
            self._count("unsigned_not_applied")
            return
        if kind in (TX_CONFIG, TX_BEAM) and not self._in_window(int(msg.slot)):
            self._count("tx_config_out_of_window")
            return
        if addr == self.config.gcs or rx.system_id == GCS_SYSTEM_ID:
            self._last_gcs_wall = self._wall()
        if (
            kind == "HEARTBEAT"
            and rx.system_id == GCS_SYSTEM_ID
            and self.started
            and not self.failsafe
            and (rx.signed or not self._signing_on)
        ):
            self._last_valid_wall = self._wall()  # an authentic GCS heartbeat keeps the link alive
        rejected_configs = self.assembler.rejected_configs
        cfg = self.assembler.add(msg)
        if self.assembler.rejected_configs != rejected_configs:
            self._count("bad_tx_config")
        if cfg is not None:
            self._tx[cfg.slot] = cfg
            for old in [s for s in self._tx if s < self.next_slot - 2]:
                del self._tx[old]
            return
        if kind == END_OF_RUN:
            self._on_end_of_run(msg)
            return
        if kind == SLOT_COMMAND and self.landed:  # a landed vehicle flies no more slots
            self.counters.stale_commands += 1
            return
        if kind == SLOT_COMMAND:
            self._on_command(SlotCommand.from_message(msg))
            return
        self._serve(rx, addr)

    def _serve(self, rx: Received, addr: Address) -> None:
        """Commands, parameters, missions and setpoints: from the BS (signed) or an operator port."""
        msg = rx.message
        if rx.name in ("COMMAND_LONG", "COMMAND_INT") and int(msg.target_system) in (0, self.config.uas_id):
            self._on_command_request(CommandRequest.from_message(msg), addr)
            return
        if self.link.owns(msg):
            self._link_request(msg, True, addr)
            return
        for name, fields in self.services.handle(msg, self.t_s):
            self._send(name, fields, to=addr)

    def _on_operator(self, addr: Address, result: ParseResult) -> None:
        """What came in on the operator port (:mod:`uas_sim.operator`): unsigned is fine here, the BS's
        own messages are not; nothing here counts as the BS's contact."""
        for rx in result.received:
            if rx.name.startswith("LAWN_"):
                self._count("operator_lawn_refused")
                continue
            if rx.name == "HEARTBEAT":
                self.counters.peer_heartbeats += 1
                continue
            try:
                self._serve(rx, addr)
            except FIELD_VALUE_ERRORS as exc:
                key = f"unapplicable_{type(exc).__name__}"
                self.counters.extra[key] = self.counters.extra.get(key, 0) + 1
        self.flush_outbox()

    def _on_command_request(self, req: CommandRequest, addr: Address) -> None:
        """One COMMAND_LONG / COMMAND_INT: exactly one COMMAND_ACK, to the requester's ids; a flight
        command changes the phase (:mod:`uas_sim.commands`); a refusal is announced."""
        if req.command in FLIGHT_COMMANDS:
            setpoint = self.services.active_setpoint(self.t_s) is not None
            can_offboard = self.phase.airborne and (self._bs_driving() or setpoint)
            out = decide_flight_command(
                req,
                self.phase,
                self.config.scenario.origin,
                self.config.scenario.airspace,
                can_offboard,
                self.setpoint_source is not None,
            )
            if out.reposition_m is not None:
                self._start_guidance("hold", out.reposition_m)
            result, replies = out.result, list[tuple[str, dict]]()
        else:
            result, replies = self.services.command(req)
        self._send(*command_ack(req, result), to=addr)
        for reply in replies:
            self._send(*reply, to=addr)
        if result != md.MAV_RESULT_ACCEPTED:
            self.phase.texts.append(f"{req.name} rejected: {_RESULT_NAMES.get(result, str(result))}")
        elif req.command in FLIGHT_COMMANDS:
            self.send_streams(force=True)  # the new phase at once (HEARTBEAT, EXTENDED_SYS_STATE)
        self._note_touchdown()

    def _on_command(self, cmd: SlotCommand) -> None:
        if cmd.target_system != self.config.uas_id:
            self.counters.foreign_commands += 1
            return
        if self.started and cmd.slot < self.next_slot:
            self.counters.stale_commands += 1
            return
        if not _command_values_ok(cmd):
            self.counters.out_of_range_commands += 1
            return
        if self._newest_slot is not None and cmd.slot < self._newest_slot:  # a newer one came with it
            self._count("superseded_commands")
            return
        if not self._in_window(cmd.slot):  # far ahead: flying the skipped slots would be a burst
            if not (self._batch_cut_off and cmd.slot <= MAX_FIRST_SLOT):
                self._count("far_future_commands")
                return
            self.rejected["rejoin_skipped_slots"] = self.rejected.get("rejoin_skipped_slots", 0) + (
                cmd.slot - self.next_slot
            )
            self.next_slot = cmd.slot  # the slots between passed while it was cut off: not flown
        if not self.started:  # the first command sets the clock: a restarted process rejoins its run
            self.next_slot = cmd.slot
            self.started = True
            self._next_hold_wall = math.inf  # a mission flown on its own clock until now: the GCS paces it
        self._last_valid_wall = self._wall()
        self._last_command_wall = self._last_valid_wall
        while self.next_slot < cmd.slot:  # slots the BS skipped: the failure policy (hold, in failsafe)
            self.counters.skipped_slots += 1
            self._fly_slot(None, None)
            if self.landed:  # the failsafe action touched down meanwhile: no further slot
                self.counters.stale_commands += 1
                return
        if self.failsafe:
            self.failsafe = False
            self.counters.failsafe_resumes += 1
            self._next_hold_wall = math.inf
            self.phase.leave_failsafe()
        self._fly_slot(cmd, self._tx.pop(cmd.slot, None))

    def _on_end_of_run(self, msg: MavMessage) -> None:
        """The GCS ended the run: land and disarm here, send the last telemetry and the
        acknowledgement (again for a repeated LAWN_END_OF_RUN, whose ack may have been lost),
        and end the loop."""
        if int(msg.target_system) != self.config.uas_id:
            self.counters.foreign_commands += 1
            return
        reason = int(msg.reason)
        if not self.landed or not self._landed_logged:
            if not self.landed:
                self.phase.touchdown("end of run")
            self._was_on_ground = True
            self.failsafe = False
            self._next_hold_wall = math.inf
            st = self.truth.state
            if self.log is not None and not self._landed_logged:
                self._landed_logged = True
                end = END_REASON_NAMES.get(reason, f"reason {reason}")
                where = (float(st[0]), float(st[1]))
                self._log_later(LandedRecord(self.next_slot, int(msg.slot), end, where), self.t_s)
            self.send_streams(force=True)  # the last telemetry: disarmed, standby, on the ground
        self._send(END_OF_RUN_ACK, {"slot": self.next_slot, "reason": reason}, to=self.config.gcs)
        self.stop_requested = True

    def _link_request(self, msg: MavMessage, trusted: bool, addr: Address) -> None:
        """Parameters, missions, PING, TIMESYNC (:mod:`uas_sim.link_services`), answered to ``addr``;
        AUTO.MISSION is offered while a mission is stored (:attr:`setpoint_source`)."""
        for name, fields in self.link.handle(msg, trusted, addr, self._wall(), self.t_s):
            self._send(name, fields, to=addr)
        self.setpoint_source = self._mission_setpoint if self.link.mission.mission.items else None
