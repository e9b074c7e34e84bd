"""A vehicle on its own wall clock: the GCS failsafe, slots flown every dt while the BS does not fly it
(failsafe, hold, return, mission, an operator's setpoints), and the idle tick (climb/descent and
hello streams while no slot is flown)."""

from __future__ import annotations

import math

from logs.recorder import sim_time_ns
from logs.records import FailsafeRecord
from uas_sim import modes as md
from uas_sim.failsafe import FailsafeGuide
from uas_sim.loiter import pick_loiter_centre
from uas_sim.vehicle_flight import VehicleFlight

__all__ = ["VehicleOwnClock"]

_HELLO_INTERVAL_S = 0.2
#: a vehicle that has flown no slot for this long (wall clock) streams on its own (every
#: ``_HELLO_INTERVAL_S``) and climbs or descends on the wall clock: before the first command, on
#: the ground, in a takeoff or landing without the BS, after the BS's last command (arrival)
_IDLE_AFTER_S = 0.5
#: the longest a vehicle waiting for the BS's next slot command blocks in one poll: it has nothing
#: to do on its own but its failsafe deadline (and its log's flush, every 0.5 s); every datagram wakes
#: it at once (in lockstep the GCS's keepalive HEARTBEAT comes every 0.5 s while it decides a slot)
_BS_WAIT_MAX_S = 0.5
#: the poll period otherwise (own-clock slots, the idle tick's climb, descent and hellos)
_POLL_S = 0.05


class VehicleOwnClock(VehicleFlight):
    """The vehicle's own clock: failsafe entry, self-paced slots, the idle tick."""

    def _bs_driving(self) -> bool:
        """The BS's slot commands fly this vehicle (one within the failsafe time)."""
        return self.started and self._wall() - self._last_command_wall <= self.failsafe_s

    def check_failsafe(self) -> None:
        """Enter the failsafe action after ``failsafe_s`` without a valid command while the BS flies the
        vehicle (OFFBOARD); fly one slot per dt of wall clock while :meth:`_self_paced`."""
        now = self._wall()
        if not self.started or self.landed or (self.phase.mode != md.OFFBOARD and not self.failsafe):
            self._pace_self(now)
            return
        if not self.failsafe and now - self._last_valid_wall > self.failsafe_s:
            self.failsafe = True
            self.counters.failsafe_events += 1
            st, s = self.truth.state, self.config.scenario
            here = (float(st[0]), float(st[1]))
            self.hold_centre_m = pick_loiter_centre(
                s.airspace, s.nfz_set, here, self.t_s, self.hold.radius_m, self.hold.speed_mps, self.loiter
            )
            self._next_loiter_check_s = self.t_s + 1.0
            self._next_hold_wall = now
            action = self.failsafe_action
            args = (self.hold.radius_m, self.hold.speed_mps, self.loiter)
            cruise = self._cruise_mps()
            self.failsafe_guide = FailsafeGuide(action, s.airspace, s.nfz_set, self.uas.start_m, *args, cruise)
            if self.log is not None:
                self.log.write_record(
                    FailsafeRecord(action, self.next_slot, self.hold_centre_m, now - self._last_valid_wall),
                    sim_time_ns(self.t_s),
                )
            self.phase.enter_failsafe(action)
            self.send_streams(force=True)  # HEARTBEAT and SYS_STATUS show the hold at once
            self.flush_outbox()
        self._pace_self(now)

    def _pace_self(self, now: float) -> None:
        """Fly the slots that are due on the vehicle's own clock (:meth:`_self_paced`)."""
        if not self._self_paced():
            if not self.failsafe:
                self._next_hold_wall = math.inf
            return
        if self._next_hold_wall == math.inf:
            self._next_hold_wall = now
        while self._self_paced() and now >= self._next_hold_wall:
            self._fly_slot(None, None)
            self.flush_outbox()
            self._next_hold_wall += self.dt_s
            if now - self._next_hold_wall > 1.0:  # far behind (machine stalled): do not fly a burst
                self._next_hold_wall = now + self.dt_s

    def _self_paced(self) -> bool:
        """Whether the vehicle flies slots on its own wall clock (every dt): in failsafe, or airborne in a
        mode the BS does not fly (hold, return, mission, an operator's offboard setpoints) while no BS
        command comes."""
        if self.landed or self.stop_requested:
            return False
        if self.failsafe:
            return True
        if not self.phase.airborne or self._bs_driving():
            return False
        if self.phase.mode == md.OFFBOARD:
            return not self.started and self.services.active_setpoint(self.t_s) is not None
        return True

    def _waiting_for_bs(self) -> bool:
        """Flying under the BS and between its slots: nothing on the wall clock but the failsafe."""
        ph = self.phase
        return (
            self.started
            and not self.failsafe
            and not self.landed
            and ph.mode == md.OFFBOARD
            and ph.airborne
            and self.operator is None
            and not self.link.mission.uploading
            and not self._self_paced()
        )

    def _streaming_only(self) -> bool:
        """Not flying and not climbing or descending: only the idle tick's hello streams are due
        (before the first command, on the ground, after the BS's last one)."""
        return (
            not self.failsafe
            and self.phase.landed_state not in (md.MAV_LANDED_STATE_TAKEOFF, md.MAV_LANDED_STATE_LANDING)
            and self.operator is None
            and not self.link.mission.uploading
            and not self._self_paced()
        )

    def _poll_timeout_s(self) -> float:
        """How long the next poll may block: while the vehicle waits for the BS, until its failsafe
        deadline (just past it); while it only streams, until its next hello; else until its next
        own-clock slot, at most :data:`_POLL_S`. Every datagram ends the wait at once; a waiting
        vehicle thus costs no CPU however long a (lockstep) slot takes the GCS."""
        now = self._wall()
        if self._waiting_for_bs():
            return min(_BS_WAIT_MAX_S, max(0.0, self._last_valid_wall + self.failsafe_s - now) + 1e-3)
        if self._streaming_only():
            due = max(self._last_hello_wall + _HELLO_INTERVAL_S, self._last_slot_wall + _IDLE_AFTER_S)
            return min(_BS_WAIT_MAX_S, max(0.0, due - now) + 1e-3)
        return min(_POLL_S, max(0.0, self._next_hold_wall - now))

    def _idle_tick(self) -> None:
        """No slot flown for ``_IDLE_AFTER_S``: climb or descend on the wall clock and stream every
        ``_HELLO_INTERVAL_S`` (a vehicle before its first command says hello this way); an operator's
        offboard without setpoints falls back to hold (PX4's offboard loss)."""
        now = self._wall()
        dt, self._last_idle_wall = now - self._last_idle_wall, now
        ph = self.phase
        if now - self._last_slot_wall < _IDLE_AFTER_S or (self.started and ph.mode == md.OFFBOARD and ph.airborne):
            return  # flying slots, or the BS's (its slots carry the streams, a slow slot is no idle time)
        if ph.landed_state in (md.MAV_LANDED_STATE_TAKEOFF, md.MAV_LANDED_STATE_LANDING):
            ph.climb_or_descend(min(dt, 1.0))
            # An idle descent (an arrived UAS landing in place) flies no slot, so no simulated time
            # passes: whether it touches down before the run ends depends on the wall clock only.
            # Its LandedRecord is written with the run's end (a simulated slot), so that the same
            # seed gives the same log on a busy machine and an idle one.
            self._note_touchdown(log_it=False)
        if (
            ph.mode == md.OFFBOARD
            and ph.airborne
            and not self.started
            and self.services.setpoint is not None
            and self.services.active_setpoint(self.t_s) is None
        ):
            ph.texts.append("Offboard setpoints lost")
            ph.request_mode(md.LOITER)
        if now - self._last_hello_wall >= _HELLO_INTERVAL_S:
            self.send_streams(force=True)
            self._last_hello_wall = now
        self.flush_outbox()
