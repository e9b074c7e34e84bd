"""The base-station process loop: estimates in, MPC + beamforming per slot, MAVLink commands out.

Each slot n: for every UAS still flying, the controller step on its latest estimate (the
same object and call the in-process ``track`` loop uses), then ``R_req = max(R_st, D/l,
SE threshold)`` per UAS, the per-slot beamforming optimiser on the estimated positions,
then the side-channel transmit configuration to every vehicle and each UAS's
LAWN_SLOT_COMMAND. In lockstep the station then waits for every commanded vehicle's
LAWN_LINK_REPORT of slot n (bounded by ``report_timeout_s``); in real time it waits for the
next dt of wall clock. A vehicle silent for ``lost_after_s`` is marked lost and no longer
waited for or served; it is reacquired when it speaks again.

Signing: with ``StationConfig.signing`` every frame the station sends is MAVLink 2 signed and
D includes the 13 signature bytes (488 bits); what the vehicles send is verified (bad,
replayed, future-stamped and, under ``required``, unsigned frames are dropped and counted by
the codec). Under ``required`` the station acts only on signed frames: an unsigned frame of
the allow-list (HEARTBEAT) is counted as ``unsigned_not_applied`` and changes nothing, so
neither a vehicle's estimate, its reports, its liveness nor its reply address can be set by
an unsigned datagram. Every applied frame also passes the tracker's range checks
(:mod:`gcs_bs.estimates`).
While it waits in lockstep the station sends a HEARTBEAT every ``keepalive_s`` of wall clock,
so vehicles do not take a slow slot for a lost link (their failsafe is 1 s); while it decides a
lockstep slot, however long, a thread does (:mod:`gcs_bs.keepalive`), so only a stopped or dead
station sends the vehicles into failsafe. A lockstep report wait ends ``report_timeout_s`` after
the last report that came in (a loaded host delivers 50 reports slowly, not never). A station
started while its vehicles are already flying (a restarted GCS) begins at the first slot none
of them has flown, plus ``resume_margin_s``, so its first commands are not stale. The same holds
within a lockstep run: a station stalled for longer than the vehicles' failsafe (SIGSTOP)
lets them fly hold slots on their own clocks, past the station's; the station then
resynchronises at the first slot none has flown plus the margin (a ResumeRecord, counted in
``StationResult.resyncs``), instead of commanding slots the vehicles have left behind and
waiting out every report.

Every active UAS is served every slot (the side channel carries up to 64 beams); when a
slot's side channel does not fit one datagram with the command (K = Nt = 64 with a full-rank V)
it goes in several, the command in the last.

A UAS is done (no longer commanded) at the first slot at which its reference has ended
and its estimate lies within the arrival radius (the rule of the in-process loop). The station
then commands it to land (a signed COMMAND_LONG MAV_CMD_NAV_LAND, sent ``LAND_REPEATS`` times:
at once and with the next keepalive HEARTBEATs, ``confirmation`` counting up; the vehicle's
COMMAND_ACK is not needed): it descends where it is, touches down, disarms and stands by.

When the run ends, for any reason, :meth:`Station.end_run` tells every vehicle it knows an
address for with a signed LAWN_END_OF_RUN (slot, reason), repeated every
``END_OF_RUN_INTERVAL_S`` of wall clock up to ``END_OF_RUN_REPEATS`` times until each one
answers LAWN_END_OF_RUN_ACK (UDP may lose either); the vehicles land, disarm and end.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from gcs_bs.beamforming import BeamformingDecision
from gcs_bs.beamforming.budget import SlotBudget
from gcs_bs.estimates import FleetTracker
from gcs_bs.keepalive import Keepalive
from gcs_bs.planner import Reference, plan_references
from gcs_bs.slot_decision import SlotDecider
from logs.foxglove import FoxgloveChannels
from logs.recorder import sim_time_ns
from logs.records import ResumeRecord, SummaryRecord, TimingRecord
from logs.sink import RecordSink
from protocol.mavlink import (
    END_OF_RUN,
    END_OF_RUN_ACK,
    GCS_COMPONENT_ID,
    GCS_SYSTEM_ID,
    LINK_REPORT,
    Address,
    MavCodec,
    SigningConfig,
    SlotCommand,
    Transport,
    TxConfig,
    command_frame_bits,
)
from protocol.mavlink.codec import MAX_DATAGRAM_BYTES
from protocol.mavlink.messages import END_REASON_STOPPED, END_REASONS, MAV_COMP_ID_AUTOPILOT1
from protocol.mavlink.ratelimit import RejectLogBudget, SourceRateLimiter, peer_rate_limit
from protocol.mavlink.txconfig import split_datagrams
from protocol.scenario import Scenario

__all__ = ["END_OF_RUN_INTERVAL_S", "END_OF_RUN_REPEATS", "GRACE_S", "Station", "StationConfig", "StationResult"]

#: Flight time allowed beyond the longest reference (the in-process loop's grace).
GRACE_S = 20.0
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
#: LAWN_END_OF_RUN is sent at most this many times, this far apart (wall clock), until acknowledged.
END_OF_RUN_REPEATS = 5
END_OF_RUN_INTERVAL_S = 0.2
#: MAV_CMD_NAV_LAND to an arrived UAS is sent this many times (UDP may lose one)
LAND_REPEATS = 3
MAV_CMD_NAV_LAND = 21


@dataclass(frozen=True)
class StationConfig:
    """How the station runs."""

    scenario: Scenario
    seed: int
    scheme: str = "exact"
    controller: str = "mpc"
    lockstep: bool = True
    duration_s: float | None = None
    report_timeout_s: float = 2.0
    lost_after_s: float = 3.0
    start_timeout_s: float = 60.0
    signing: SigningConfig | None = None
    keepalive_s: float = 0.5
    resume_margin_s: float = 1.0
    #: run the controllers in a worker process beside the beamforming (identical commands)
    controller_worker: bool = False
    #: lockstep no faster than this many times real time (None: as fast as the vehicles answer)
    speedup: float | None = None
    #: real time only: a slot's beamforming stops refining this fraction of dt after it starts,
    #: on its best certified point (``gcs_bs.beamforming.budget``; None: never)
    beam_budget_fraction: float | None = 0.5
    #: tests only: the first beamforming solver call of every N-th slot fails (0: never)
    inject_solver_failure_every: int = 0
    #: tests only: at slot ``inject_stall[0]`` the station computes (holding the CPU) for
    #: ``inject_stall[1]`` s of wall clock inside the slot's decision, as a slow solve does
    inject_stall: tuple[int, float] = (0, 0.0)


@dataclass
class StationResult:
    """What the run did, for the summary."""

    slots: int = 0
    done: dict[int, int] = field(default_factory=dict)
    first_arrival: dict[int, int] = field(default_factory=dict)
    commands_sent: dict[int, int] = field(default_factory=dict)
    lost: list[int] = field(default_factory=list)
    missed_deadlines: int = 0
    slot_times_s: list[float] = field(default_factory=list)
    end_reason: str = ""
    start_slot: int = 0
    reacquired: list[int] = field(default_factory=list)
    #: the UAS that acknowledged the end of the run (landed), see :meth:`Station.end_run`
    end_acknowledged: list[int] = field(default_factory=list)
    #: lockstep resynchronisations after the vehicles flew hold past a stalled slot
    resyncs: int = 0


class Station:
    """The BS: one controller per UAS, one beamforming optimiser, one MAVLink endpoint."""

    def __init__(
        self,
        config: StationConfig,
        transport: Transport,
        log: RecordSink | None = None,
        references: dict[int, Reference] | None = None,
        wall_s: Callable[[], float] = time.monotonic,
    ) -> None:
        s = config.scenario
        self.config = config
        self.transport = transport
        self.log = log
        self.wall_s = wall_s
        self.codec = MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, signing=config.signing)
        #: what the station applies (FleetTracker.on_message); other telemetry is CRC-checked,
        #: counted as ignored and logged raw, not decoded
        self._apply_ids = self.codec.message_ids("HEARTBEAT", "LOCAL_POSITION_NED", LINK_REPORT)
        self.refs = references if references is not None else plan_references(s)
        self.ids = [u.id for u in s.uas]
        self.fleet = FleetTracker(self.ids)
        self.frame_bits = command_frame_bits(signed=config.signing is not None and config.signing.signs_outgoing)
        self._command_bytes = self.frame_bits // 8  # the room the last side-channel datagram leaves
        self.dt_s = s.control.dt_s
        longest = max(len(r) for r in self.refs.values()) * self.dt_s
        self.duration_s = config.duration_s if config.duration_s is not None else longest + GRACE_S
        # the slot decision (controllers, optimiser and their memory), shared with ``lawn-swipt verify``
        self.decider = SlotDecider(
            s,
            config.seed,
            config.scheme,
            config.controller,
            self.frame_bits,
            self.refs,
            controller_worker=config.controller_worker,
            inject_solver_failure_every=config.inject_solver_failure_every,
            beam_budget=None
            if config.lockstep or config.beam_budget_fraction is None
            else SlotBudget(wall_s=config.beam_budget_fraction * self.dt_s),
        )
        self.optimiser = self.decider.optimiser
        self.foxglove = FoxgloveChannels(s, self.refs) if log is not None else None  # Map/3D panel channels
        self.result = StationResult(commands_sent={k: 0 for k in self.ids})
        self.stop_requested = False
        self._last_heartbeat_wall = -math.inf
        self._signed_only = config.signing is not None and config.signing.policy == "required"
        #: per-source admission (a vehicle sends < 4 KiB datagrams) and the rejected-datagram log budget
        self.limiter = SourceRateLimiter(peer_rate_limit(self.dt_s, 0))
        self.reject_log = RejectLogBudget()
        #: per UAS, the slots decided on an estimate no position report refreshed since its last decision
        self.stale_estimate_slots: dict[int, int] = {}
        self._estimate_seen: dict[int, int] = {}
        self._last_commanded: dict[int, int] = {}
        self._commanded_slot: int | None = None  # the newest slot commanded (reports beyond it are refused)
        self._land_sent: dict[int, int] = {}  # per arrived UAS, how often NAV_LAND went out
        #: lockstep: HEARTBEATs from a thread while a slot is decided (gcs_bs.keepalive), logged after it
        self.keepalive = (
            Keepalive(config.keepalive_s, self._keepalive_beat, lambda: self._last_heartbeat_wall, wall_s)
            if config.lockstep
            else None
        )
        self._keepalive_sent: list[tuple[bytes, Address]] = []

    # ------------------------------------------------------------------ I/O
    def peer_label(self, addr: Address) -> str:
        """The log channel name of a peer: ``uas<id>`` for a known vehicle address, else ``other``."""
        for k, track in self.fleet.tracks.items():
            if track.address == addr:
                return f"uas{k}"
        return "other"

    def _send(self, frame: bytes, addr: Address, t_s: float) -> None:
        self.transport.sendto(frame, addr)
        if self.log is not None:
            self.log.write_mavlink("tx", self.peer_label(addr), frame, sim_time_ns(t_s))

    @property
    def unlogged_rejected_datagrams(self) -> int:
        """Rejected datagrams only counted, not logged (their source's log budget was spent)."""
        return self.reject_log.unlogged

    def _admitted(self, now: float) -> list[tuple[bytes, Address]]:
        """The datagrams waiting now that their sources' rate limits admit (the rest counted)."""
        slot = self._commanded_slot or 0
        out = []
        for data, addr in self.transport.recv_all():
            if self.limiter.allow(addr, len(data), now, slot):
                out.append((data, addr))
            else:
                self.fleet.count_rejected("rate_limited")
        return out

    def _log_rx(self, data: bytes, addr: Address, trusted: bool, t_s: float) -> None:
        """Log a received datagram: whole if it held a frame acted on, else truncated within its
        source's budget (:class:`~protocol.mavlink.ratelimit.RejectLogBudget`), then only counted."""
        if self.log is None:
            return
        logged = data if trusted else self.reject_log.admit(addr, data)
        if logged is not None:
            self.log.write_mavlink("rx", self.peer_label(addr), logged, sim_time_ns(t_s))

    def pump(self, timeout_s: float, t_s: float) -> None:
        """Wait up to ``timeout_s`` for datagrams and apply every message that arrived."""
        if self.transport.wait(timeout_s):
            now = self.wall_s()
            for data, addr in self._admitted(now):
                result = self.codec.parse_datagram(data, self._apply_ids)
                trusted = False
                for src in result.ignored_systems:
                    self.fleet.on_ignored(src)
                for rx in result.received:
                    if self._signed_only and not rx.signed:  # the allow-list informs; it changes nothing
                        self.fleet.count_rejected("unsigned_not_applied")
                        continue
                    trusted = True
                    track = self.fleet.on_message(rx.message, addr, now, self._commanded_slot)
                    if track is not None and track.reacquired_events and track.uas_id not in self.result.reacquired:
                        self.result.reacquired.append(track.uas_id)
                self._log_rx(data, addr, trusted, t_s)
        if self.log is not None:
            self.log.maybe_flush()

    def _heartbeat_frame(self) -> bytes:
        self._last_heartbeat_wall = self.wall_s()
        return self.codec.encode(
            "HEARTBEAT",
            type=MAV_TYPE_GCS,
            autopilot=MAV_AUTOPILOT_INVALID,
            base_mode=0,
            custom_mode=0,
            system_status=4,
            mavlink_version=3,
        )

    def _keepalive_beat(self) -> None:
        """The keepalive thread's HEARTBEAT to every known vehicle (logged by the main thread after the slot)."""
        frame = self._heartbeat_frame()
        for track in list(self.fleet.tracks.values()):
            if track.address is not None:
                self.transport.sendto(frame, track.address)
                self._keepalive_sent.append((frame, track.address))

    def _heartbeat(self, t_s: float) -> None:
        frame = self._heartbeat_frame()
        for track in self.fleet.tracks.values():
            if track.address is not None:
                self._send(frame, track.address, t_s)
        for k, sent in self._land_sent.items():
            if sent < LAND_REPEATS:
                self._command_land(k, t_s)

    def _command_land(self, k: int, t_s: float) -> None:
        """Tell arrived UAS ``k`` to land (MAV_CMD_NAV_LAND, signed like every command)."""
        address = self.fleet.tracks[k].address
        sent = self._land_sent.get(k, 0)
        if address is None or sent >= LAND_REPEATS:
            return
        self._land_sent[k] = sent + 1
        nan = float("nan")
        frame = self.codec.encode(
            "COMMAND_LONG",
            target_system=k,
            target_component=MAV_COMP_ID_AUTOPILOT1,
            command=MAV_CMD_NAV_LAND,
            confirmation=sent,
            param1=0.0,
            param2=0.0,
            param3=0.0,
            param4=nan,
            param5=nan,
            param6=nan,
            param7=nan,
        )
        self._send(frame, address, t_s)

    def wait_for_vehicles(self) -> None:
        """Block until every vehicle has sent its initial estimate (or the start timeout ends)."""
        deadline = self.wall_s() + self.config.start_timeout_s
        while self.wall_s() < deadline and not self.stop_requested:
            if all(t.estimate is not None for t in self.fleet.tracks.values()):
                return
            self.pump(0.05, 0.0)
        missing = [k for k, t in self.fleet.tracks.items() if t.estimate is None]
        if missing:
            for k in missing:
                self.fleet.tracks[k].lost = True
                self.result.lost.append(k)

    # ------------------------------------------------------------------ one slot
    def _active(self, n: int) -> list[int]:
        out = []
        s = self.config.scenario
        for k in self.ids:
            track = self.fleet.tracks[k]
            if k in self.result.done or track.lost or track.estimate is None:
                continue
            near = bool(s.has_arrived(s.uas_by_id(k), track.estimate[:2]))
            if near and k not in self.result.first_arrival:
                self.result.first_arrival[k] = n
            if near and n >= len(self.refs[k]) - 1:
                self.result.done[k] = n
                self._command_land(k, n * self.dt_s)
                continue
            out.append(k)
        return out

    def _absorb_reports(self, n: int, ids: list[int]) -> None:
        """Keep each controller's memory equal to what its vehicle actually flew in slot n."""
        reports = {k: self.fleet.tracks[k].reports.get(n) for k in ids}
        self.decider.absorb({k: r.decoded for k, r in reports.items() if r is not None})

    def _stale_estimates(self, n: int, ids: list[int]) -> frozenset[int]:
        """The UAS of ``ids`` decided in slot ``n`` on a stale estimate: the report of the slot it
        was last commanded did not arrive (lockstep went on after its report timeout), or no
        position report refreshed its estimate since its previous decision. Marked in the
        decision record and counted: lockstep never goes on silently."""
        stale = []
        for k in ids:
            track = self.fleet.tracks[k]
            last = self._last_commanded.get(k)
            seen = track.positions
            if (last is not None and last not in track.reports) or self._estimate_seen.get(k, -1) == seen:
                stale.append(k)
                self.stale_estimate_slots[k] = self.stale_estimate_slots.get(k, 0) + 1
            self._estimate_seen[k] = seen
            self._last_commanded[k] = n
        return frozenset(stale)

    def step_slot(self, n: int) -> list[int]:
        """Compute and send slot ``n``; returns the UAS commanded."""
        s, t_s = self.config.scenario, n * self.dt_s
        ids = self._active(n)
        if not ids:
            return []
        t0 = time.perf_counter()
        side: list[list[bytes]] = []

        def encode_side_channel(bf: BeamformingDecision) -> None:
            # V's eigenvalues below 1e-9 of its largest are the rank-one construction's round-off
            # (near 1e-11 along the default flight): not radiated, one side-channel frame fewer
            tx = TxConfig.from_covariance(n, int(round(t_s * 1e6)), tuple(ids), bf.w, bf.cov_w, rank_rtol=1e-9)
            with codec_lock:  # the keepalive thread may be encoding a HEARTBEAT
                frames = self.codec.encode_tx_config(tx)
            side.append(split_datagrams(frames, MAX_DATAGRAM_BYTES, self._command_bytes))

        self._commanded_slot = n
        estimates = {k: e for k in ids if (e := self.fleet.tracks[k].estimate) is not None}  # all: _active
        stale = self._stale_estimates(n, ids)
        keepalive = self.keepalive
        codec_lock = keepalive.lock if keepalive is not None else contextlib.nullcontext()
        with keepalive.busy() if keepalive is not None else contextlib.nullcontext():
            out = self.decider.decide(n, estimates, encode_side_channel)
            if n == self.config.inject_stall[0] and self.config.inject_stall[1] > 0.0:
                _compute_for(self.config.inject_stall[1], self.wall_s)
        if self._keepalive_sent and self.log is not None:
            for frame, addr in self._keepalive_sent:
                self.log.write_mavlink("tx", self.peer_label(addr), frame, sim_time_ns(t_s))
        self._keepalive_sent.clear()
        decision = out.decision
        l = s.link.blocklength
        coding_rate = self.frame_bits / l
        *side_first, side_last = side[0]  # side_first: only when it does not fit one datagram
        # One datagram per commanded vehicle: the side-channel transmit configuration, then its
        # command (a vehicle uses the configuration only to receive its command: one that has
        # arrived, or is outside this slot's window, would parse it for nothing); each sent as
        # soon as it is encoded and all before any is logged, so no vehicle waits for another's
        # encoding or log.
        sent = []
        for i, k in enumerate(ids):
            u = self.decider.sent_u[k]
            cmd = SlotCommand(
                target_system=k,
                slot=n,
                time_usec=int(round(t_s * 1e6)),
                u1_mps2=float(u[0]),
                u2_mps2=float(u[1]),
                alpha=float(decision.alpha[i]),
                rate_bits_per_use=coding_rate,
                target_eps=s.link.target_eps,
                blocklength=l,
            )
            command = self.codec.encode_slot_command(cmd)
            self.result.commands_sent[k] += 1
            track = self.fleet.tracks[k]
            if track.address is not None and not track.lost:
                for part in side_first:
                    self.transport.sendto(part, track.address)
                    sent.append((part, track.address))
                data = side_last + command
                self.transport.sendto(data, track.address)
                sent.append((data, track.address))
        t3 = time.perf_counter()
        if self.log is not None:
            for data, addr in sent:
                self.log.write_mavlink("tx", self.peer_label(addr), data, sim_time_ns(t_s))
            self.log.write_record(self.decider.record(out).with_stale_estimates(stale), sim_time_ns(t_s))
            if out.solver_failure is not None:  # the slot flew the fallback: the solver's input, for replay
                self.log.write_record(out.solver_failure, sim_time_ns(t_s))
            self.log.write_record(
                TimingRecord(n, t_s, out.mpc_s, out.beamforming_s, t3 - t0, decision.solver_time_s), sim_time_ns(t_s)
            )
        self.result.slot_times_s.append(t3 - t0)
        return ids

    # ------------------------------------------------------------------ loop
    def run(self, progress: Callable[[int, int], None] | None = None) -> StationResult:
        """Fly the whole run; returns what happened (also written to the log)."""
        self.wait_for_vehicles()
        self.decider.wait_ready()  # not inside the first slot: the clocks read below would be stale by then
        if self.foxglove is not None and self.log is not None:
            self.foxglove.start(self.log)
        n_max = int(math.ceil(self.duration_s / self.dt_s))
        self.pump(0.0, 0.0)  # the freshest telemetry: where the vehicles' clocks are now
        first = self.fleet.next_free_slot(self.dt_s)
        if first > 0:  # joining a run in progress (a restarted GCS): vehicles fly hold meanwhile
            first += int(math.ceil(self.config.resume_margin_s / self.dt_s))
            if self.log is not None:
                self.log.write_record(ResumeRecord(first), sim_time_ns(first * self.dt_s))
        self.result.start_slot = first
        start_wall = self.wall_s() - first * self.dt_s
        pace_origin = start_wall + first * self.dt_s  # --speedup: slot n ends no sooner than (n + 1 - first) dt / X
        n, n_end = first, max(n_max, first + 1)
        last = n
        while n < n_end:
            last = n
            if self.stop_requested:
                self.result.end_reason = "stopped"
                break
            t_s = n * self.dt_s
            if (
                n % max(1, int(round(1.0 / self.dt_s))) == 0
                or self.wall_s() - self._last_heartbeat_wall >= self.config.keepalive_s
            ):
                self._heartbeat(t_s)
            ids = self.step_slot(n)
            if self.foxglove is not None and self.log is not None:  # the slot's Foxglove channels (sim time only)
                self.foxglove.slot(
                    self.log, n, t_s, {k: t.estimate for k, t in self.fleet.tracks.items()}, sim_time_ns(t_s)
                )
            if not ids and all(k in self.result.done or self.fleet.tracks[k].lost for k in self.ids):
                self.result.end_reason = (
                    "all arrived" if not any(t.lost for t in self.fleet.tracks.values()) else "all arrived or lost"
                )
                break
            if self.config.lockstep:
                self._await_reports(n, ids)
                if self.config.speedup is not None:  # the same slots, no sooner than dt / speedup apart
                    self._pace(pace_origin + (n + 1 - first) * self.dt_s / self.config.speedup, t_s)
            else:
                deadline = start_wall + (n + 1) * self.dt_s
                if self.wall_s() > deadline:
                    self.result.missed_deadlines += 1
                    self.pump(0.0, t_s)  # late: still read what arrived, or every vehicle looks silent
                while self.wall_s() < deadline:
                    self.pump(max(0.0, deadline - self.wall_s()), t_s)
            self._absorb_reports(n, ids)
            for k in self.fleet.mark_silent(self.wall_s(), self.config.lost_after_s, frozenset(self.result.done)):
                self.result.lost.append(k)
            if progress is not None:
                progress(n + 1, n_max)
            n = self._next_lockstep_slot(n) if self.config.lockstep else n + 1
        else:
            self.result.end_reason = "duration reached"
        self.result.slots = last + 1
        return self.result

    def _next_lockstep_slot(self, n: int) -> int:
        """``n + 1``, unless a vehicle flew hold slots past ``n`` meanwhile (the station stalled for
        longer than its failsafe): then the first slot none has flown plus ``resume_margin_s``."""
        ahead = self.fleet.next_free_slot(self.dt_s)
        if ahead <= n + 1:
            return n + 1
        nxt = ahead + int(math.ceil(self.config.resume_margin_s / self.dt_s))
        self.result.resyncs += 1
        if self.log is not None:
            self.log.write_record(ResumeRecord(nxt), sim_time_ns(nxt * self.dt_s))
        return nxt

    def _pace(self, deadline: float, t_s: float) -> None:
        """Wait until wall time ``deadline``, reading what arrives and keeping the vehicles' link alive."""
        while not self.stop_requested and (left := deadline - self.wall_s()) > 0:
            if self.wall_s() - self._last_heartbeat_wall >= self.config.keepalive_s:
                self._heartbeat(t_s)
            self.pump(min(0.05, left), t_s)

    def _await_reports(self, n: int, ids: list[int]) -> None:
        deadline = self.wall_s() + self.config.report_timeout_s
        t_s = n * self.dt_s
        waiting = len(ids)
        while not self.stop_requested:
            pending = [k for k in ids if n not in self.fleet.tracks[k].reports and not self.fleet.tracks[k].lost]
            if not pending:
                return
            now = self.wall_s()
            # reports coming in: the fleet flies the slot (a loaded host is slow, not silent)
            if len(pending) < waiting:
                waiting = len(pending)
                deadline = max(deadline, now + self.config.report_timeout_s)
            if now - self._last_heartbeat_wall >= self.config.keepalive_s:
                self._heartbeat(t_s)  # keep the others out of failsafe while one is slow or silent
            if now >= deadline:
                for k in pending:  # no report in time: a silent vehicle, soon marked lost
                    if now - self.fleet.tracks[k].last_heard_wall_s > self.config.lost_after_s:
                        self.fleet.tracks[k].mark_lost()
                        self.result.lost.append(k)
                return
            self.pump(min(0.05, deadline - now), t_s)

    def end_run(self) -> list[int]:
        """Send LAWN_END_OF_RUN to every vehicle with a known address until each acknowledges or
        ``END_OF_RUN_REPEATS`` rounds passed; returns (and records) the UAS that acknowledged."""
        r = self.result
        reason = END_REASONS.get(r.end_reason, END_REASON_STOPPED)
        t_s = r.slots * self.dt_s
        targets = {k: t.address for k, t in self.fleet.tracks.items() if t.address is not None}
        # The acks, and what the station verifies in every slot: a vehicle's last telemetry (its
        # landing's COMMAND_ACK and STATUSTEXT beside a signed HEARTBEAT) is then logged whole, not
        # cut as a rejected datagram.
        ack_ids = self._apply_ids | self.codec.message_ids(END_OF_RUN_ACK)
        acked: set[int] = set()
        for _ in range(END_OF_RUN_REPEATS):
            pending = [k for k in targets if k not in acked]
            if not pending:
                break
            for k in pending:
                frame = self.codec.encode(
                    END_OF_RUN, target_system=k, target_component=MAV_COMP_ID_AUTOPILOT1, slot=r.slots, reason=reason
                )
                self._send(frame, targets[k], t_s)
            deadline = self.wall_s() + END_OF_RUN_INTERVAL_S
            while len(acked) < len(targets) and (left := deadline - self.wall_s()) > 0:
                if self.transport.wait(left):
                    for data, addr in self._admitted(self.wall_s()):
                        acked.update(self._end_acks(data, addr, ack_ids, targets, t_s))
        r.end_acknowledged = sorted(acked)
        if self.log is not None:
            self.log.maybe_flush()
        return r.end_acknowledged

    def _end_acks(
        self, data: bytes, addr: Address, ack_ids: frozenset[int], targets: dict[int, Address], t_s: float
    ) -> set[int]:
        """The vehicles whose (valid, under ``required`` signed) LAWN_END_OF_RUN_ACK ``data`` holds;
        the datagram is logged like every received one (rejected-only ones within the budget)."""
        result = self.codec.parse_datagram(data, ack_ids)
        acks = {rx.system_id for rx in result.received if rx.name == END_OF_RUN_ACK and rx.system_id in targets}
        trusted = any(rx.signed or not self._signed_only for rx in result.received)
        self._log_rx(data, addr, trusted, t_s)
        return acks

    def summary_record(self) -> SummaryRecord:
        """The run's outcome as the station saw it."""
        r = self.result
        times = np.array(r.slot_times_s) if r.slot_times_s else np.zeros(1)
        return SummaryRecord(
            slots=r.slots,
            end_reason=r.end_reason,
            done_slot=dict(r.done),
            first_arrival_slot=dict(r.first_arrival),
            commands_sent=dict(r.commands_sent),
            lost=tuple(sorted(set(r.lost))),
            missed_deadlines=r.missed_deadlines,
            lockstep=self.config.lockstep,
            scheme=self.config.scheme,
            controller=self.config.controller,
            slot_time_s={
                "p50": float(np.percentile(times, 50)),
                "p90": float(np.percentile(times, 90)),
                "p99": float(np.percentile(times, 99)),
                "max": float(times.max()),
            },
            unknown_systems=self.fleet.unknown_systems,
            parser=self.codec.stats.as_dict(),
            start_slot=r.start_slot,
            reacquired=tuple(sorted(r.reacquired)),
            signing=self.config.signing.policy if self.config.signing is not None else "off",
            frame_bits=self.frame_bits,
            unlogged_rejected_datagrams=self.unlogged_rejected_datagrams,
            end_acknowledged=tuple(r.end_acknowledged),
            rejected=dict(self.fleet.rejected),
            kernel_dropped=self.transport.kernel_dropped,
            stale_estimate_slots=dict(self.stale_estimate_slots),
            solver_failures={
                "beamforming": self.decider.solver_failures,
                "beamforming_injected": self.decider.faults.injected if self.decider.faults is not None else 0,
                "mpc": self.decider.mpc_fallbacks,
            },
            beamforming_slots=dict(self.decider.beamforming_slots),
        )


def _compute_for(seconds: float, wall_s: Callable[[], float]) -> None:
    """Hold the CPU for ``seconds`` of wall clock in Python code, as the solver does (tests only)."""
    end = wall_s() + seconds
    while wall_s() < end:
        sum(range(1000))
