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
RADIO_STATUS, and those change nothing here (counted ``unsigned_not_applied``): no command,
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
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from logs.recorder import sim_time_ns
from logs.records import CountersRecord, FailsafeRecord, FenceRecord, LandedRecord, LinkDrawRecord, TruthRecord
from logs.sink import RecordSink
from protocol.frames import GeodeticOrigin, wrap_angle_rad
from protocol.mavlink import (
    END_OF_RUN,
    END_OF_RUN_ACK,
    GCS_SYSTEM_ID,
    LINK_REPORT,
    SLOT_COMMAND,
    TX_BEAM,
    TX_CONFIG,
    Address,
    LinkReport,
    MavCodec,
    MavMessage,
    Received,
    SlotCommand,
    Transport,
    TxConfig,
    TxConfigAssembler,
    load_dialect,
)
from protocol.mavlink.codec import MAX_DATAGRAM_BYTES, ParseResult, side_channel_datagram_bytes
from protocol.mavlink.messages import END_REASON_NAMES
from protocol.mavlink.ratelimit import RejectLogBudget, SourceRateLimiter, peer_rate_limit
from protocol.mavlink.signing import SigningConfig
from protocol.scenario import Scenario
from protocol.seeding import wind_rng
from uas_sim import modes as md
from uas_sim import telemetry as tm
from uas_sim.battery import BatteryModel
from uas_sim.commands import FLIGHT_COMMANDS, CommandRequest, command_ack, decide_flight_command
from uas_sim.dynamics import TruthModel, VehicleLimits, truth_model_for
from uas_sim.failsafe import FailsafeGuide, goto_input
from uas_sim.geofence import Geofence, VehicleFence
from uas_sim.link_services import LinkServices, follow_settings, with_unsigned_reads
from uas_sim.loiter import LoiterSettings, centre_still_clear, pick_loiter_centre
from uas_sim.mission import MissionProtocol
from uas_sim.operator import OperatorLink
from uas_sim.params import FAILSAFE_ACTION_CODES, FENCE_CODES, STREAM_PARAMS, ParamTable, vehicle_param_specs
from uas_sim.receiver import Receiver, Reception
from uas_sim.services import FIELD_VALUE_ERRORS, VehicleServices

__all__ = ["HoldSettings", "VehicleConfig", "VehicleCounters", "VehicleSim", "hold_input", "spawn_state"]

_HELLO_INTERVAL_S = 0.2
#: a vehicle that has flown no slot for this long (wall clock) streams on its own (every
#: ``_HELLO_INTERVAL_S``) and climbs or descends on the wall clock: before the first command, on
#: the ground, in a takeoff or landing without the BS, after the BS's last command (arrival)
_IDLE_AFTER_S = 0.5
_RESULT_NAMES = {1: "temporarily rejected", 2: "denied", 3: "unsupported", 4: "failed"}
_VERSION = (0, 1, 0)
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
#: A vehicle cut off from its GCS (no valid command for ``failsafe_s``: frozen, or the link was
#: down) resynchronises like a restarted vehicle: the newest authentic, in-range command sets
#: its clock even beyond the lead, and the slots that passed meanwhile are not flown (counted
#: ``rejoin_skipped_slots``). A vehicle in contact never moves its clock on a far-future frame.
_F32_MAX = 3.4028234663852886e38


@dataclass(frozen=True)
class HoldSettings:
    """How a vehicle in failsafe hold flies: airspeed, loiter radius and gains.

    The paper's minimum speed (1 m/s) is below the scenario's wind, so a vehicle braked to
    it would drift away: the hold airspeed is the minimum speed plus the mean wind plus
    three gust sigmas, and the radius makes the circle's centripetal acceleration half the
    lateral bound at that speed. ``max_accel_mps2`` is the radius of the largest disc inside
    the actuator box: a demand within it is applied unchanged by the box clip.
    """

    speed_mps: float
    radius_m: float
    speed_gain_per_s: float = 1.0
    course_gain_per_s: float = 1.0
    max_accel_mps2: float = math.inf

    @classmethod
    def for_scenario(cls, scenario: Scenario) -> HoldSettings:
        c, w = scenario.control, scenario.wind
        speed = min(c.max_speed_mps, c.min_speed_mps + math.hypot(*w.mean_mps) + 3.0 * w.gust_sigma_mps)
        a_box = min(abs(c.u_min_mps2[0]), abs(c.u_max_mps2[0]), abs(c.u_min_mps2[1]), abs(c.u_max_mps2[1]))
        a_lat = 0.5 * a_box
        radius = max(speed * speed / max(a_lat, 1e-6), scenario.stream.arrival_radius_m)
        return cls(speed, radius, max_accel_mps2=a_box)


def hold_input(state: np.ndarray, centre_m: tuple[float, float], hold: HoldSettings) -> np.ndarray:
    """Planar acceleration that brakes to the hold speed and circles ``centre_m`` counter-clockwise.

    A loiter vector field: the desired course is the circle's tangent turned toward the
    circle by ``atan(d - R) / R``; along-track acceleration closes the speed error, cross-track
    acceleration is the turn rate toward that course times the speed. Braking comes first:
    ``a_t`` is limited to ``max_accel_mps2`` and ``a_n`` to what the disc of that radius leaves,
    so the truth model's box clip never changes the demand. (Clipped per world axis, a hard
    turn's demand rotated the vector: at some headings a vehicle at 14 m/s sped up to the
    16 m/s bound instead of braking.)
    """
    x, y, theta, v = (float(a) for a in state)
    dx, dy = x - centre_m[0], y - centre_m[1]
    d = math.hypot(dx, dy)
    phi = math.atan2(dy, dx)
    course = phi + math.pi / 2 + math.atan((d - hold.radius_m) / hold.radius_m)
    a_max = hold.max_accel_mps2
    a_t = min(a_max, max(-a_max, hold.speed_gain_per_s * (hold.speed_mps - v)))
    a_n_max = math.sqrt(max(0.0, a_max * a_max - a_t * a_t)) if math.isfinite(a_max) else math.inf
    a_n = min(a_n_max, max(-a_n_max, v * (hold.course_gain_per_s * wrap_angle_rad(course - theta) + v / hold.radius_m)))
    c, s = math.cos(theta), math.sin(theta)
    return np.array([a_t * c - a_n * s, a_t * s + a_n * c])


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
    extra: dict[str, int] = field(default_factory=dict)


#: the stream messages built from a :class:`uas_sim.telemetry.VehicleSnapshot` (and the origin)
_SNAPSHOT_BUILDERS: dict[str, Callable[[tm.VehicleSnapshot, GeodeticOrigin], tuple[str, dict]]] = {
    "HEARTBEAT": lambda snap, origin: tm.heartbeat(snap),
    "SYS_STATUS": lambda snap, origin: tm.sys_status(snap),
    "BATTERY_STATUS": lambda snap, origin: tm.battery_status(snap),
    "ATTITUDE": lambda snap, origin: tm.attitude(snap),
    "LOCAL_POSITION_NED": lambda snap, origin: tm.local_position_ned(snap),
    "GLOBAL_POSITION_INT": tm.global_position_int,
    "GPS_RAW_INT": tm.gps_raw_int,
}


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


def _f32(value: float, low: float = -_F32_MAX, high: float = _F32_MAX) -> float:
    """``value`` clamped into [low, high] (float32's range by default; NaN becomes ``low``), so it encodes."""
    return low if math.isnan(value) else min(max(value, low), high)


class VehicleSim:
    """One simulated UAS: its truth model, receiver, battery, services and MAVLink endpoint."""

    def __init__(
        self,
        config: VehicleConfig,
        transport: Transport,
        log: RecordSink | None = None,
        codec: MavCodec | None = None,
        wall_s: Callable[[], float] = time.monotonic,
        operator: OperatorLink | None = None,
    ) -> None:
        s = config.scenario
        #: the operator port (:mod:`uas_sim.operator`), where unsigned commands are accepted; None: none
        self.operator = operator
        self.config = config
        self.uas = s.uas_by_id(config.uas_id)
        self.dt_s = s.control.dt_s
        self.transport = transport
        self.log = log
        signing = config.signing
        if signing is not None and config.outputs:  # unsigned reads are answered on the outputs
            signing = with_unsigned_reads(signing, load_dialect())
        self.codec = codec if codec is not None else MavCodec(config.uas_id, 1, signing=signing)
        self.plain_codec = MavCodec(config.uas_id, 1)  # unsigned frames for tools that do not sign
        #: one codec (one sequence number) per extra output: each output's frames are numbered 0, 1, 2...
        self._out_codecs = {
            addr: MavCodec(config.uas_id, 1, dialect=self.plain_codec.dialect) for addr in config.outputs
        }
        self.hold = HoldSettings.for_scenario(s)
        x0 = np.asarray(config.spawn, dtype=float) if config.spawn is not None else spawn_state(s, config.uas_id)
        self.truth: TruthModel = truth_model_for(s, x0, wind_rng(config.seed, config.uas_id))
        self.receiver = Receiver(s.base_station, self.uas, s.link, config.seed)
        self.battery = BatteryModel(self.uas.battery)
        self.services = VehicleServices(config.uas_id, self._reply_message)
        self.link = self._link_services()
        self.assembler = TxConfigAssembler(max_pending=8, max_power_w=s.base_station.pmax_w)
        self.max_lead_slots = max(MIN_LEAD_SLOTS, int(math.ceil(MAX_LEAD_S / self.dt_s - 1e-9)))
        self._signed_only = config.signing is not None and config.signing.policy == "required"
        self.rejected: dict[str, int] = {}
        self._newest_slot: int | None = None
        self._batch_cut_off = False  # whether the vehicle was cut off when the current input arrived
        self._limits = VehicleLimits.from_control(s.control)
        self.counters = VehicleCounters()
        self.next_slot = 0
        self.last_decoded_u = np.zeros(2)
        self.last_decoded_slot = 0xFFFFFFFF  # none yet
        self.holding = False
        self.failsafe = False
        self.hold_centre_m: tuple[float, float] | None = None
        self.fence = VehicleFence(Geofence.for_scenario(s, self.hold.speed_mps, self.fence_type))
        self.loiter = LoiterSettings()
        self._next_loiter_check_s = math.inf
        self.failsafe_guide: FailsafeGuide | None = None  # the failsafe action's guidance, once in failsafe
        self._signing_on = config.signing is not None and config.signing.policy != "off"
        #: per-source admission, sized from the GCS's largest slot datagram (side channel + command),
        #: and the log budget of rejected datagrams (a flood must not fill the disk)
        side_channel = side_channel_datagram_bytes(len(s.uas), s.base_station.n_antennas, self.codec.dialect)
        self.limiter = SourceRateLimiter(peer_rate_limit(s.control.dt_s, side_channel))
        self.reject_log = RejectLogBudget()
        self._tx: dict[int, TxConfig] = {}
        self._outbox: dict[Address, list[bytes]] = {}
        #: log writes of the current input, done once its replies are sent (see flush_outbox)
        self._deferred: list[tuple[Callable[..., None], tuple]] = []
        self._last_sent_s: dict[str, float] = {}
        self._yaw_rate = 0.0
        self._wall = wall_s
        self._last_gcs_wall = wall_s()
        self._last_hello_wall = -math.inf
        self._last_valid_wall = wall_s()
        self._next_hold_wall = math.inf
        self.started = False
        self.stop_requested = False
        #: mode, arming, landed state and altitude (:mod:`uas_sim.modes`)
        alt = self.uas.altitude_m
        self.phase = md.FlightPhase.on_ground(alt) if config.on_ground else md.FlightPhase.in_flight(alt)
        #: the mode the hold/rtl guidance was set up for (a commanded hold, rtl or reposition)
        self._guided_mode: md.FlightMode | None = None
        #: AUTO.MISSION's input: the acceleration the stored mission asks for in this state at this
        #: time, None once it is complete (the mission service fills it; None: no mission)
        self.setpoint_source: Callable[[np.ndarray, float], np.ndarray | None] | None = None
        self._last_slot_wall = -math.inf
        self._last_idle_wall = wall_s()
        self._last_command_wall = -math.inf
        self._was_on_ground = self.phase.on_the_ground
        self._arrived = False
        #: True once the process that launched this vehicle has ended (the main sets it)
        self.parent_gone: Callable[[], bool] = lambda: False

    # ------------------------------------------------------------------ helpers
    def _link_services(self) -> LinkServices:
        """The parameter table (defaults: the scenario and this config), mission store and follower."""
        c, s = self.config, self.config.scenario
        specs = vehicle_param_specs(
            s,
            c.uas_id,
            failsafe_s=c.failsafe_s,
            failsafe_action=c.failsafe_action,
            fence=c.fence,
            hold_accel_mps2=self.hold.max_accel_mps2,
            stream_intervals_s=self.services.intervals_s,
        )
        live = {param: self._stream_rate_getter(stream) for stream, param in STREAM_PARAMS.items()}
        table = ParamTable(specs, on_change=self._param_changed, live=live)
        return LinkServices(c.uas_id, table, MissionProtocol(c.uas_id, s.origin, s.airspace))

    def _stream_rate_getter(self, stream: str) -> Callable[[], float]:
        def rate() -> float:
            interval = self.services.intervals_s.get(stream, math.inf)
            return 0.0 if not math.isfinite(interval) or interval <= 0 else min(1.0 / self.dt_s, 1.0 / interval)

        return rate

    def _param_changed(self, name: str, value: float) -> None:
        """Apply an accepted PARAM_SET at once (the others are read where they are used)."""
        s = self.config.scenario
        if name in ("MPC_XY_VEL_MAX", "MPC_ACC_HOR_MAX"):
            self.hold = self._hold_settings()
        elif name == "LAWN_FENCE":
            self.fence.fence = Geofence.for_scenario(s, self.hold.speed_mps, self.fence_type)
        for stream, param in STREAM_PARAMS.items():
            if name == param:
                self.services.intervals_s[stream] = math.inf if value == 0 else 1.0 / value

    def _hold_settings(self) -> HoldSettings:
        """The hold law under the speed and acceleration caps (the scenario's when they are at their defaults)."""
        base = HoldSettings.for_scenario(self.config.scenario)
        a_max, v_max = self.link.params.get("MPC_ACC_HOR_MAX"), self.link.params.get("MPC_XY_VEL_MAX")
        if a_max == base.max_accel_mps2 and v_max >= base.speed_mps:
            return base
        speed = min(base.speed_mps, v_max)
        radius = max(speed * speed / max(0.5 * a_max, 1e-6), self.config.scenario.stream.arrival_radius_m)
        return HoldSettings(speed, radius, max_accel_mps2=a_max)

    @property
    def failsafe_s(self) -> float:
        """The GCS link-loss time (COM_DL_LOSS_T; default ``--failsafe-s``)."""
        return self.link.params.get("COM_DL_LOSS_T")

    @property
    def failsafe_action(self) -> str:
        """What link loss does (NAV_DLL_ACT; default ``--failsafe-action``)."""
        code = self.link.params.get("NAV_DLL_ACT")
        return next(name for name, value in FAILSAFE_ACTION_CODES.items() if value == code)

    @property
    def fence_type(self) -> str:
        """What the geofence keeps (LAWN_FENCE; default ``--fence``)."""
        code = self.link.params.get("LAWN_FENCE")
        return next(name for name, value in FENCE_CODES.items() if value == code)

    def _cruise_mps(self) -> float:
        """The vehicle's own guidance speed (return, missions): MPC_XY_CRUISE capped by MPC_XY_VEL_MAX."""
        return min(self.link.params.get("MPC_XY_CRUISE"), self.link.params.get("MPC_XY_VEL_MAX"))

    def _link_request(self, msg: MavMessage, trusted: bool, addr: Address) -> None:
        """Parameters, missions, PING, TIMESYNC (:mod:`uas_sim.link_services`), answered to ``addr``;
        AUTO.MISSION is offered while a mission is stored (:attr:`setpoint_source`)."""
        for name, fields in self.link.handle(msg, trusted, addr, self._wall(), self.t_s):
            self._send(name, fields, to=addr)
        self.setpoint_source = self._mission_setpoint if self.link.mission.mission.items else None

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

    @property
    def landed(self) -> bool:
        """On the ground (disarmed after a touchdown, or not taken off yet): no slot is flown."""
        return self.phase.on_the_ground

    @property
    def t_s(self) -> float:
        """Simulation time: the start of the next slot."""
        return self.next_slot * self.dt_s

    def snapshot(self) -> tm.VehicleSnapshot:
        st = self.truth.state
        vg = self.truth.ground_velocity_mps()
        ph = self.phase
        still = not ph.airborne  # on the ground, climbing or descending in place: no planar motion
        return tm.VehicleSnapshot(
            self.t_s,
            float(st[0]),
            float(st[1]),
            ph.altitude_m,
            float(st[2]),
            (0.0, 0.0) if still else (float(vg[0]), float(vg[1])),
            0.0 if still else self._yaw_rate,
            self.battery.state(),
            not self.failsafe,
            custom_mode=ph.mode.custom_mode,
            base_mode=ph.base_mode(),
            system_status=ph.system_status(),
            landed_state=ph.landed_state,
            geofence_ok=self.fence.monitor.healthy,
        )

    def _reply_message(self, name: str, snap: tm.VehicleSnapshot | None = None) -> tuple[str, dict] | None:
        """``(name, fields)`` of message ``name`` now (from ``snap`` if given), None if we do not send it."""
        origin = self.config.scenario.origin
        if name == "EXTENDED_SYS_STATE":
            return tm.extended_sys_state(self.phase.landed_state)
        if name == "HOME_POSITION":
            return tm.home_position(origin, self.uas.start_m)
        if name == "AUTOPILOT_VERSION":
            return tm.autopilot_version(self.config.uas_id, _VERSION)
        build = _SNAPSHOT_BUILDERS.get(name)
        if build is None:
            return None
        return build(snap if snap is not None else self.snapshot(), origin)

    def peer_label(self, addr: Address) -> str:
        """The log channel name of a peer: ``gcs``, ``out<i>`` for extra outputs, else ``other``."""
        if addr == self.config.gcs:
            return "gcs"
        if addr in self.config.outputs:
            return f"out{self.config.outputs.index(addr)}"
        if self.operator is not None and self.operator.is_peer(addr):
            return "operator"
        return "other"

    def _send(self, name: str, fields: dict, to: Address | None = None) -> None:
        """Queue one frame for ``to`` (default: the GCS and every extra output); see :meth:`flush_outbox`."""
        gcs, op = self.config.gcs, self.operator
        lawn_only = name.startswith("LAWN_")
        peers = op.peers(self._wall()) if op is not None and to is None else []
        for addr in [to] if to is not None else [gcs, *self.config.outputs, *peers]:
            if addr == gcs:
                codec = self.codec if self.config.sign_gcs_link else self.plain_codec
            elif lawn_only and addr not in self.config.lawn_outputs:
                continue  # a common-dialect output: no frame it could not decode
            elif op is not None and op.is_peer(addr):
                codec = op.codec(addr)
            else:
                codec = self._out_codecs.get(addr, self.plain_codec)
            self._outbox.setdefault(addr, []).append(codec.encode(name, **fields))

    def flush_outbox(self) -> None:
        """Send the queued frames: one datagram per destination (MAVLink over UDP allows several
        frames per datagram, as autopilots send them); then the deferred log writes, and each
        datagram logged as sent."""
        self._announce()
        sent = []
        op = self.operator
        for addr, frames in self._outbox.items():
            data = b"".join(frames)
            (op.transport if op is not None and op.is_peer(addr) else self.transport).sendto(data, addr)
            sent.append((addr, data))
        self._outbox.clear()
        if self.log is not None:  # logged once sent: the GCS waits for the report, not for our log
            for write, args in self._deferred:
                write(*args)
            for addr, data in sent:
                self.log.write_mavlink("tx", self.peer_label(addr), data, sim_time_ns(self.t_s))
        self._deferred.clear()

    def send_streams(self, force: bool = False) -> None:
        """Send every standard stream that is due at the current simulation time."""
        now, snap = self.t_s, None
        for name, interval in self.services.intervals_s.items():
            last = self._last_sent_s.get(name, -math.inf)
            if force or now - last >= interval - 1e-9:
                if snap is None and name in _SNAPSHOT_BUILDERS:
                    snap = self.snapshot()
                reply = self._reply_message(name, snap)
                if reply is not None:
                    self._send(*reply)
                    self._last_sent_s[name] = now

    # ------------------------------------------------------------------ input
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

    def _count(self, kind: str) -> None:
        self.rejected[kind] = self.rejected.get(kind, 0) + 1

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
                continue
            try:
                self._serve(rx, addr)
            except FIELD_VALUE_ERRORS as exc:
                key = f"unapplicable_{type(exc).__name__}"
                self.counters.extra[key] = self.counters.extra.get(key, 0) + 1
        self.flush_outbox()

    def _bs_driving(self) -> bool:
        """The BS's slot commands fly this vehicle (one within the failsafe time)."""
        return self.started and self._wall() - self._last_command_wall <= self.failsafe_s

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
        if not self.landed:
            self.phase.touchdown("end of run")
            self._was_on_ground = True
            self.failsafe = False
            self._next_hold_wall = math.inf
            st = self.truth.state
            if self.log is not None:
                self._deferred.append(
                    (
                        self.log.write_record,
                        (
                            LandedRecord(
                                self.next_slot,
                                int(msg.slot),
                                END_REASON_NAMES.get(reason, f"reason {reason}"),
                                (float(st[0]), float(st[1])),
                            ),
                            sim_time_ns(self.t_s),
                        ),
                    )
                )
            self.send_streams(force=True)  # the last telemetry: disarmed, standby, on the ground
        self._send(END_OF_RUN_ACK, {"slot": self.next_slot, "reason": reason}, to=self.config.gcs)
        self.stop_requested = True

    # ------------------------------------------------------------------ one slot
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
        if self.log is not None:
            t_ns = sim_time_ns(t0)
            self._deferred.append(
                (
                    self.log.write_record,
                    (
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
                        t_ns,
                    ),
                )
            )
            if rec is not None:
                self._deferred.append(
                    (
                        self.log.write_record,
                        (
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
                            t_ns,
                        ),
                    )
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
        if self.log is not None:
            rec = LandedRecord(
                self.next_slot,
                self.last_decoded_slot,
                f"failsafe {self.failsafe_action}",
                (float(state[0]), float(state[1])),
            )
            self._deferred.append((self.log.write_record, (rec, sim_time_ns(self.t_s))))
        self._was_on_ground = True
        self.send_streams(force=True)  # disarmed, standby, on the ground

    # ------------------------------------------------------------------ flight phases (uas_sim.modes)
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

    def _note_touchdown(self) -> None:
        """A landing that ended on the ground (a descent, a forced disarm): logged once, streamed at once;
        a takeoff that left it: the slot clock runs on (:meth:`_self_paced`)."""
        on_ground = self.phase.on_the_ground
        if on_ground and not self._was_on_ground:
            st = self.truth.state
            if self.log is not None:
                rec = LandedRecord(self.next_slot, self.last_decoded_slot, "land", (float(st[0]), float(st[1])))
                self._deferred.append((self.log.write_record, (rec, sim_time_ns(self.t_s))))
            self.send_streams(force=True)
        self._was_on_ground = on_ground

    def _announce(self) -> None:
        """The phase's STATUSTEXT lines: failsafe CRITICAL, refusals WARNING, the rest INFO."""
        for text in self.phase.texts:
            sev = tm.MAV_SEVERITY_CRITICAL if text.startswith("Failsafe:") else tm.MAV_SEVERITY_INFO
            self._send(*tm.statustext(text, tm.MAV_SEVERITY_WARNING if "rejected" in text else sev))
        self.phase.texts.clear()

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
            self._note_touchdown()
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
            self._deferred.append((self.log.write_record, (rec, sim_time_ns(t_s))))
        return out.u_mps2

    # ------------------------------------------------------------------ loop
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

    def run(self) -> int:
        """Serve until asked to stop (signal) or the GCS has been silent for ``idle_exit_s``."""
        orphaned_wall = math.inf
        while not self.stop_requested:
            wait = min(0.05, max(0.0, self._next_hold_wall - self._wall()))
            self.poll(wait)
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
        )
