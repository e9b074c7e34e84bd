"""One slot of a vehicle's flight: the decode draw, the input flown (BS command, held command,
mission, setpoint, hold/return guidance, vertical), the geofence, the truth step, the battery,
the link report, touchdowns and their records."""

from __future__ import annotations

import math

import numpy as np

from logs.records import FenceRecord, LandedRecord, LinkDrawRecord, TruthRecord
from protocol.frames import wrap_angle_rad
from protocol.mavlink import (
    LINK_REPORT,
    LinkReport,
    SlotCommand,
    TxConfig,
)
from uas_sim import modes as md
from uas_sim import telemetry as tm
from uas_sim.failsafe import FailsafeGuide, goto_input
from uas_sim.hold import hold_input
from uas_sim.link_services import follow_settings
from uas_sim.loiter import centre_still_clear, pick_loiter_centre
from uas_sim.receiver import Reception
from uas_sim.vehicle_telemetry import VehicleTelemetry

__all__ = ["VehicleFlight"]

#: float32's largest value: the link report's fields are clamped into it, so it always encodes
_F32_MAX = 3.4028234663852886e38


def _f32(value: float, low: float = -_F32_MAX, high: float = _F32_MAX) -> float:
    """``value`` clamped into [low, high] (float32's range by default; NaN becomes ``low``), so it encodes."""
    return low if math.isnan(value) else min(max(value, low), high)


class VehicleFlight(VehicleTelemetry):
    """One slot flown, with the input the phase and the failsafe select, and the guidance they use."""

    def _fly_slot(self, cmd: SlotCommand | None, tx: TxConfig | None) -> Reception | None:
        slot, t0 = self.next_slot, self.t_s
        start = self.truth.state
        rec = self.receiver.receive(cmd, tx, start[:2]) if cmd is not None else None
        decoded = cmd is not None and rec is not None and rec.decoded
        if decoded and cmd is not None:
            self.last_decoded_u = np.array([cmd.u1_mps2, cmd.u2_mps2])
            self.last_decoded_slot = slot
            self.counters.decoded += 1
        elif rec is not None:
            self.counters.failed_decodes += 1
            if rec.tx_config_missing:  # the slot's side channel never completed (a lost chunk): no powers, no decode
                extra = self.counters.extra  # a command it could not apply, not a refused frame
                extra["tx_config_missing"] = extra.get("tx_config_missing", 0) + 1
        self.holding = not decoded
        policy = self.config.scenario.link.decode_failure_policy
        u = self.last_decoded_u if decoded or policy == "hold" else np.zeros(2)
        setpoint = self.services.active_setpoint(t0)
        source = "command" if decoded else "held"
        self._last_slot_wall = self._wall()
        mission_u = self._mission_input(start, t0)
        guided = self._guided()  # a commanded hold, reposition or return (uas_sim.modes)
        if not self.phase.airborne:  # climbing or descending in place (uas_sim.modes)
            u, source = np.zeros(2), "vertical"
        elif mission_u is not None:
            u, source = mission_u, "mission"
        elif setpoint is not None and not guided:
            u, source = np.array(setpoint.u_mps2), "setpoint"
        elif (guided or (cmd is None and self.failsafe)) and self.hold_centre_m is not None:
            centre, guide = self._loiter_centre(start, t0), self.failsafe_guide
            if guide is not None:  # the failsafe action's centre (uas_sim.failsafe)
                centre = guide.centre(start, t0, centre)
            if guide is not None and guide.in_transit(start):
                u = goto_input(start, centre, guide.transit_speed_mps, self.hold.max_accel_mps2)
            else:
                u = hold_input(start, centre, self.hold)
            source = "hold" if not guided else self.phase.mode.name.lower()
            self.counters.hold_slots += not guided
        u = self._limits.clip_input(u)  # what the actuators apply, and what the truth record logs
        wind = self.truth.wind_mps()
        if source == "vertical":
            u, end = np.zeros(2), start
            self.phase.climb_or_descend(self.dt_s)
        else:
            u = self._fenced(slot, t0, start, wind, u, source)
            end = self.truth.step(u, self.dt_s)
        self._yaw_rate = wrap_angle_rad(float(end[2] - start[2])) / self.dt_s
        harvested = rec.harvested_power_w if rec is not None else 0.0
        battery = self.battery.step(harvested, self.dt_s)
        self.next_slot += 1
        self._log_later(
            TruthRecord(
                slot=slot,
                t_s=t0,
                uas_id=self.uas.id,
                x_m=float(start[0]),
                y_m=float(start[1]),
                theta_rad=float(start[2]),
                v_mps=float(start[3]),
                u_applied_mps2=(float(u[0]), float(u[1])),
                battery_energy_j=battery.energy_j,
                battery_soc=battery.soc,
                harvested_energy_j=battery.harvested_j,
                wind_mps=(float(wind[0]), float(wind[1])),
            ),
            t0,
        )
        if rec is not None:
            self._log_later(
                LinkDrawRecord(
                    slot=slot,
                    t_s=t0,
                    uas_id=self.uas.id,
                    decoded=rec.decoded,
                    sinr=rec.sinr,
                    eps=rec.eps,
                    uniform=rec.uniform,
                    rate_bits_per_use=rec.rate_bits_per_use,
                    blocklength=rec.blocklength,
                    signal_power_w=rec.signal_power_w,
                    interference_power_w=rec.interference_power_w,
                    harvested_power_w=rec.harvested_power_w,
                    tx_config_missing=rec.tx_config_missing,
                ),
                t0,
            )
        report = LinkReport(
            slot=slot,
            time_usec=int(round(t0 * 1e6)),
            command_slot=self.last_decoded_slot,
            decoded=decoded,
            sinr=_f32(rec.sinr, 0.0) if rec else 0.0,
            eps=_f32(rec.eps, 0.0, 1.0) if rec else 1.0,
            harvested_power_w=_f32(harvested, 0.0),
            harvested_energy_j=_f32(battery.harvested_j, 0.0),
            battery_energy_j=_f32(battery.energy_j),
            battery_soc=_f32(battery.soc, 0.0, 1.0),
            holding=self.holding,
            tx_config_missing=bool(rec and rec.tx_config_missing),
        )
        if source == "hold" and self.failsafe_guide is not None and self.failsafe_guide.touchdown(end, self.t_s):
            self._failsafe_touchdown(end)
        elif source == "auto.rtl" and self.failsafe_guide is not None and self.failsafe_guide.touchdown(end, self.t_s):
            self.phase.request_mode(md.LAND)  # home: descend here
        self._note_touchdown()
        if not self._arrived and self.config.scenario.has_arrived(self.uas, end[:2]):
            self._arrived = True
            self.phase.texts.append("Arrived at destination")
        # One datagram a slot: the due streams, then the report. (The position and the report
        # ahead in a datagram of their own measured slower: a loopback sendto and the BS's
        # extra wake-up cost more than the two or three encodes they would skip.)
        self.send_streams()
        self._send(LINK_REPORT, report.fields())
        return rec

    def _failsafe_touchdown(self, state: np.ndarray) -> None:
        """The failsafe action lands here (:mod:`uas_sim.failsafe`): as at the end of the run, landed
        and disarmed; it stays cut off (failsafe) and flies no further slot."""
        self.phase.touchdown(f"failsafe {self.failsafe_action}")
        self._next_hold_wall = math.inf
        where = (float(state[0]), float(state[1]))
        self._log_later(
            LandedRecord(self.next_slot, self.last_decoded_slot, f"failsafe {self.failsafe_action}", where), self.t_s
        )
        self._landed_logged = True
        self._was_on_ground = True
        self.send_streams(force=True)  # disarmed, standby, on the ground

    def _mission_input(self, state: np.ndarray, t_s: float) -> np.ndarray | None:
        """AUTO.MISSION's acceleration from :attr:`setpoint_source`; at its end the vehicle holds there."""
        if self.phase.mode != md.MISSION or self.failsafe or not self.phase.airborne:
            return None
        u = self.setpoint_source(state, t_s) if self.setpoint_source is not None else None
        if u is None:
            self.phase.texts.append("Mission complete")
            self.phase.request_mode(md.LOITER)
            return None
        return np.asarray(u, dtype=float)

    def _mission_setpoint(self, state: np.ndarray, t_s: float) -> np.ndarray | None:
        """AUTO.MISSION's input (:mod:`uas_sim.mission_follow`), from the current item on; progress is
        announced (MISSION_ITEM_REACHED, MISSION_CURRENT); None once the last waypoint is reached
        (the next start begins at the first item)."""
        if self.link.follower is None and not self.link.start_mission():
            return None
        settings = follow_settings(self.link.params.get, self.hold.radius_m, self.hold.speed_mps)
        step, frames = self.link.mission_step(state, settings)
        for name, fields in frames:
            self._send(name, fields)
        if step.done:
            self.link.stop_mission()
            self.link.mission.current = 0
            return None
        return step.u_mps2

    def _guided(self) -> bool:
        """In a commanded hold or return (not the failsafe's): its centre set up on entering the mode."""
        mode = self.phase.mode
        if self.failsafe or not self.phase.airborne or mode not in (md.LOITER, md.RTL):
            self._guided_mode = None
            return False
        if self._guided_mode != mode:
            self._start_guidance("rtl" if mode == md.RTL else "hold")
        return True

    def _start_guidance(self, action: str, centre_m: tuple[float, float] | None = None) -> None:
        """Hold (circle ``centre_m``, default a clear centre near here) or return, as the failsafe flies them."""
        st, s = self.truth.state, self.config.scenario
        args = (self.hold.radius_m, self.hold.speed_mps, self.loiter)
        here = (float(st[0]), float(st[1]))
        self.hold_centre_m = (
            centre_m if centre_m is not None else pick_loiter_centre(s.airspace, s.nfz_set, here, self.t_s, *args)
        )
        self._next_loiter_check_s = self.t_s + 1.0
        guide = FailsafeGuide(action, s.airspace, s.nfz_set, self.uas.start_m, *args, self._cruise_mps())
        self.failsafe_guide = guide
        self._guided_mode = self.phase.mode

    def _note_touchdown(self, log_it: bool = True) -> None:
        """A landing that ended on the ground (a descent, a forced disarm): logged once (unless
        ``log_it`` is False), streamed at once; a takeoff that left it: the slot clock runs on
        (:meth:`_self_paced`)."""
        on_ground = self.phase.on_the_ground
        if on_ground and not self._was_on_ground:
            st = self.truth.state
            if self.log is not None and log_it and not self._landed_logged:
                where = (float(st[0]), float(st[1]))
                self._log_later(LandedRecord(self.next_slot, self.last_decoded_slot, "land", where), self.t_s)
                self._landed_logged = True
            self.send_streams(force=True)
        self._was_on_ground = on_ground

    def _loiter_centre(self, state: np.ndarray, t_s: float) -> tuple[float, float]:
        """The hold's loiter centre, moved (once a second's check) when a zone would come near it."""
        assert self.hold_centre_m is not None
        if t_s >= self._next_loiter_check_s:
            s, here = self.config.scenario, (float(state[0]), float(state[1]))
            args = (self.hold.radius_m, self.hold.speed_mps, self.loiter)
            if not centre_still_clear(s.airspace, s.nfz_set, here, self.hold_centre_m, t_s, *args):
                self.hold_centre_m = pick_loiter_centre(s.airspace, s.nfz_set, here, t_s, *args)
            self._next_loiter_check_s = t_s + 1.0
        return self.hold_centre_m

    def _fenced(
        self, slot: int, t_s: float, state: np.ndarray, wind: np.ndarray, u: np.ndarray, source: str
    ) -> np.ndarray:
        """The geofence on the input about to fly (:mod:`uas_sim.geofence`): a limit is logged and announced."""
        out = self.fence.apply(state, t_s, u, wind)
        for text in out.texts:
            self._send(*tm.statustext(text))
        d = out.decision
        if d.limited and self.log is not None:
            rec = FenceRecord(
                slot, t_s, self.uas.id, source, (float(u[0]), float(u[1])), d.u_mps2, d.reason, d.zone, d.clearance_m
            )
            self._log_later(rec, t_s)
        return out.u_mps2
