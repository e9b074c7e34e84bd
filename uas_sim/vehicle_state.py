"""A vehicle's state (:class:`VehicleState`): its models, codecs, services and clocks, and the settings
read from its parameter table (failsafe, fence, hold law, cruise speed), applied as they change."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from logs.recorder import sim_time_ns
from logs.sink import RecordSink
from protocol.mavlink import (
    Address,
    MavCodec,
    Transport,
    TxConfig,
    TxConfigAssembler,
    load_dialect,
)
from protocol.mavlink.codec import side_channel_datagram_bytes
from protocol.mavlink.ratelimit import RejectLogBudget, SourceRateLimiter, peer_rate_limit
from protocol.seeding import wind_rng
from uas_sim import modes as md
from uas_sim import telemetry as tm
from uas_sim.battery import BatteryModel
from uas_sim.dynamics import TruthModel, VehicleLimits, truth_model_for
from uas_sim.failsafe import FailsafeGuide
from uas_sim.geofence import Geofence, VehicleFence
from uas_sim.hold import HoldSettings
from uas_sim.link_services import LinkServices, with_unsigned_reads
from uas_sim.loiter import LoiterSettings
from uas_sim.mission import MissionProtocol
from uas_sim.operator import OperatorLink
from uas_sim.params import FAILSAFE_ACTION_CODES, FENCE_CODES, STREAM_PARAMS, ParamTable, vehicle_param_specs
from uas_sim.receiver import Receiver
from uas_sim.services import VehicleServices
from uas_sim.vehicle_config import MAX_LEAD_S, MIN_LEAD_SLOTS, VehicleConfig, VehicleCounters, spawn_state

__all__ = ["VehicleState"]


class VehicleState:
    """One simulated UAS's state: truth model, receiver, battery, services, MAVLink endpoint, phase."""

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
        #: whether this flight's LandedRecord is written (once; the end of the run writes it if not)
        self._landed_logged = False
        self._arrived = False
        #: True once the process that launched this vehicle has ended (the main sets it)
        self.parent_gone: Callable[[], bool] = lambda: False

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

    def _reply_message(self, name: str, snap: tm.VehicleSnapshot | None = None) -> tuple[str, dict] | None:
        """Message ``name`` now; built by :class:`~uas_sim.vehicle_telemetry.VehicleTelemetry`."""
        raise NotImplementedError

    @property
    def landed(self) -> bool:
        """On the ground (disarmed after a touchdown, or not taken off yet): no slot is flown."""
        return self.phase.on_the_ground

    @property
    def t_s(self) -> float:
        """Simulation time: the start of the next slot."""
        return self.next_slot * self.dt_s

    def _log_later(self, record: object, t_s: float) -> None:
        """Log ``record`` at simulated time ``t_s`` once this input's replies are sent (no log: nothing)."""
        if self.log is not None:
            self._deferred.append((self.log.write_record, (record, sim_time_ns(t_s))))

    def _count(self, kind: str) -> None:
        self.rejected[kind] = self.rejected.get(kind, 0) + 1
