"""A vehicle's telemetry out: the snapshot its streams are built from, the replies to requests,
the per-destination codecs (signed to the GCS, numbered per output, LAWN_* only where asked),
one datagram per destination, and the STATUSTEXT announcements."""

from __future__ import annotations

import math
from collections.abc import Callable

from logs.recorder import sim_time_ns
from protocol.frames import GeodeticOrigin
from protocol.mavlink import Address
from uas_sim import telemetry as tm
from uas_sim.vehicle_state import VehicleState

__all__ = ["VehicleTelemetry"]

_VERSION = (0, 1, 0)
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


class VehicleTelemetry(VehicleState):
    """Telemetry emission: streams, replies, STATUSTEXT, the outbox (one datagram per destination)."""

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
            vertical_speed_mps=ph.vertical_speed_mps,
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

    def _announce(self) -> None:
        """The phase's STATUSTEXT lines: failsafe CRITICAL, refusals WARNING, the rest INFO."""
        for text in self.phase.texts:
            sev = tm.MAV_SEVERITY_CRITICAL if text.startswith("Failsafe:") else tm.MAV_SEVERITY_INFO
            self._send(*tm.statustext(text, tm.MAV_SEVERITY_WARNING if "rejected" in text else sev))
        self.phase.texts.clear()
