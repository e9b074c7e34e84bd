"""The scenario: every setting of a run, as typed frozen dataclasses.

Field metadata carries the per-value rules (``gt``, ``ge``, ``le``, ``lt``, ``matrix``)
that :mod:`protocol.scenario_load` enforces with the key path in every message. Units are
SI and sit in the names; powers given in dBm say so in the name and have watt properties.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from protocol.frames import GeodeticOrigin
from protocol.units import db_to_linear, dbm_to_w

__all__ = [
    "MAX_ACCEL_MPS2",
    "MAX_AIRSPACE_SIDE_M",
    "MAX_ANTENNAS",
    "MAX_NFZ",
    "MAX_REFERENCE_SLOTS",
    "MAX_SPEED_MPS",
    "MAX_UAS",
    "Airspace",
    "BaseStation",
    "Battery",
    "ControlSettings",
    "DecodeFailurePolicy",
    "FblFormula",
    "LinkSettings",
    "Nfz",
    "NfzSet",
    "Scenario",
    "StreamSettings",
    "Superposition",
    "Uas",
    "WindSettings",
]

FblFormula = Literal["correct", "paper"]
Superposition = Literal["sink_once", "paper"]
DecodeFailurePolicy = Literal["hold", "zero_increment"]


def _rule(**rules: float | str) -> dict:
    """Per-value bounds (``gt``, ``ge``, ``lt``, ``le``) and optionally ``why``: the reason shown."""
    return dict(rules)


# Semantic bounds: every scenario the loader accepts must plan, fly and log. Each is a
# physical or wire limit, named in the error when exceeded (``protocol.scenario_load``).
#: Largest airspace side (and |coordinate|): a low-altitude network cell, and references of a
#: bounded length (the planner integrates them slot by slot).
MAX_AIRSPACE_SIDE_M = 10_000.0
#: Fastest any UAS, reference, gust or NFZ may move (a small UAS cruises at 10-30 m/s); an NFZ
#: moving faster than any vehicle can fly cannot be kept out of.
MAX_SPEED_MPS = 100.0
#: Largest planar acceleration command or increment (10 g).
MAX_ACCEL_MPS2 = 100.0
#: Slots in one reference (``stream.max_duration_s / control.dt_s``): the planner costs ~1-3 ms
#: a slot, so 10k slots plan in seconds; 1 ms slots over 180 s took 185 s.
MAX_REFERENCE_SLOTS = 10_000
#: At most this many UAS and NFZs: each UAS is a process and a beam (the side channel carries
#: up to 64 beams a slot); every NFZ is a keep-out row per UAS.
MAX_UAS = 64
MAX_NFZ = 64
#: At most this many BS antennas: the side channel's LAWN_TX_CONFIG carries Nt <= 64 (the beams of
#: K = Nt = 64 with a full-rank V are 274 chunks, sent over two datagrams).
MAX_ANTENNAS = 64


@dataclass(frozen=True)
class Airspace:
    """The rectangular airspace F in the paper plane (x east, y north)."""

    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float

    def contains(self, x_m: float, y_m: float) -> bool:
        """True when (x, y) lies in F or on its boundary."""
        return self.x_min_m <= x_m <= self.x_max_m and self.y_min_m <= y_m <= self.y_max_m


@dataclass(frozen=True)
class BaseStation:
    """The BS: a ULA of ``n_antennas`` at ``position_m`` and ``height_m``."""

    position_m: tuple[float, float]
    height_m: float = field(metadata=_rule(ge=0, le=1000, why="a mast, not a satellite"))
    n_antennas: int = field(metadata=_rule(ge=1, le=MAX_ANTENNAS, why="what the side channel carries"))
    spacing_wavelengths: float = field(metadata=_rule(gt=0, le=10))
    pmax_dbm: float = field(metadata=_rule(ge=-30, le=60, why="1 uW .. 1 kW"))
    noise_dbm: float = field(metadata=_rule(ge=-200, le=0))
    processing_noise_dbm: float = field(metadata=_rule(ge=-200, le=0))
    beta0_db: float = field(metadata=_rule(ge=-150, le=0, why="a path gain at 1 m"))

    @cached_property  # derived once: a frozen value, read in every slot's hot loops
    def pmax_w(self) -> float:
        return float(dbm_to_w(self.pmax_dbm))

    @cached_property  # derived once: a frozen value, read in every slot's hot loops
    def noise_w(self) -> float:
        return float(dbm_to_w(self.noise_dbm))

    @cached_property  # derived once: a frozen value, read in every slot's hot loops
    def processing_noise_w(self) -> float:
        return float(dbm_to_w(self.processing_noise_dbm))

    @cached_property  # derived once: a frozen value, read in every slot's hot loops
    def beta0(self) -> float:
        return float(db_to_linear(self.beta0_db))


@dataclass(frozen=True)
class Battery:
    """A vehicle's battery: capacity, initial state of charge and a constant propulsion draw."""

    capacity_j: float = field(metadata=_rule(gt=0, le=1e9))
    initial_soc: float = field(metadata=_rule(ge=0, le=1))
    propulsion_power_w: float = field(metadata=_rule(ge=0, le=1e5))


@dataclass(frozen=True)
class Uas:
    """One UAS: MAVLink system id, start, destination, altitude and EH efficiency."""

    id: int = field(metadata=_rule(ge=1, le=250))
    start_m: tuple[float, float]
    destination_m: tuple[float, float]
    altitude_m: float = field(metadata=_rule(gt=0, le=1000))
    eh_efficiency: float = field(metadata=_rule(gt=0, le=1))
    battery: Battery


@dataclass(frozen=True)
class Nfz:
    """A circular no-fly zone moving at constant velocity (zero for a static one)."""

    name: str
    centre_m: tuple[float, float]
    radius_m: float = field(metadata=_rule(gt=0, le=MAX_AIRSPACE_SIDE_M))
    velocity_mps: tuple[float, float]  # speed <= MAX_SPEED_MPS (scenario_load)
    margin_m: float = field(metadata=_rule(ge=0, le=MAX_AIRSPACE_SIDE_M))

    @property
    def is_mobile(self) -> bool:
        return self.velocity_mps[0] != 0.0 or self.velocity_mps[1] != 0.0

    @property
    def enlarged_radius_m(self) -> float:
        """Radius + margin: the paper's enlarged NFZ, which the planner's references go round."""
        return self.radius_m + self.margin_m

    def centre_at(self, t_s: ArrayLike) -> np.ndarray:
        """Centre ``(..., 2)`` (m) at times ``t_s`` (shape ``(...)``, s after the start of the run)."""
        return NfzSet.of((self,)).centres_at(t_s)[..., 0, :]


@dataclass(frozen=True, eq=False)
class NfzSet:
    """Several NFZs as arrays (in the given order): where they are and how far a point is from them.

    The one definition of an NFZ's motion, ``c(t) = centre + velocity t`` (:meth:`centres_at`),
    and of the clearance to it, the distance to its centre at that time minus its physical
    radius (:meth:`clearance_m`). ``Nfz.centre_at`` and every planner, controller, loop and
    log summary use these.
    """

    names: tuple[str, ...]
    centre_m: np.ndarray  # (M, 2)
    velocity_mps: np.ndarray  # (M, 2)
    radius_m: np.ndarray  # (M,)
    margin_m: np.ndarray  # (M,)

    @classmethod
    def of(cls, zones: Sequence[Nfz]) -> NfzSet:
        """The arrays of ``zones`` (none: M = 0)."""
        return cls(
            tuple(z.name for z in zones),
            np.array([z.centre_m for z in zones], dtype=float).reshape(-1, 2),
            np.array([z.velocity_mps for z in zones], dtype=float).reshape(-1, 2),
            np.array([z.radius_m for z in zones], dtype=float),
            np.array([z.margin_m for z in zones], dtype=float),
        )

    def __len__(self) -> int:
        return int(self.radius_m.shape[0])

    def centres_at(self, t_s: ArrayLike) -> np.ndarray:
        """Centres ``(..., M, 2)`` (m) at times ``t_s`` of shape ``(...)`` (s)."""
        return self.centre_m + self.velocity_mps * np.asarray(t_s, dtype=float)[..., None, None]

    def clearance_m(self, position_m: ArrayLike, t_s: ArrayLike = 0.0) -> np.ndarray:
        """Distance of ``position_m`` ``(..., 2)`` to every NFZ's centre at ``t_s`` (broadcast against
        ``(...)``) minus its physical radius: ``(..., M)``, m, negative inside."""
        p = np.asarray(position_m, dtype=float)[..., None, :]
        d = p - self.centres_at(t_s)
        return np.hypot(d[..., 0], d[..., 1]) - self.radius_m

    def min_clearance_m(self, position_m: ArrayLike, t_s: ArrayLike) -> dict[str, float]:
        """Per NFZ name, the smallest :meth:`clearance_m` over the samples ``(N, 2)`` at ``t_s`` ``(N,)``."""
        if not len(self):
            return {}
        c = self.clearance_m(position_m, t_s).reshape(-1, len(self))
        return {name: float(np.min(c[:, m])) for m, name in enumerate(self.names)}


@dataclass(frozen=True)
class StreamSettings:
    """Stream-function guidance field (Section IV) and how the reference is flown."""

    c0: float = field(metadata=_rule(gt=0, le=1e9))
    cv: float = field(metadata=_rule(ge=0, le=1e9))
    theta1_rad: float = field(metadata=_rule(gt=0, lt=math.pi))
    theta2_rad: float = field(metadata=_rule(gt=0, lt=math.pi))
    cruise_speed_mps: float = field(metadata=_rule(gt=0, le=MAX_SPEED_MPS))
    arrival_radius_m: float = field(metadata=_rule(gt=0, le=MAX_AIRSPACE_SIDE_M))
    superposition: Superposition
    source_at_start: bool
    max_duration_s: float = field(metadata=_rule(gt=0))  # and <= MAX_REFERENCE_SLOTS slots (scenario_load)


@dataclass(frozen=True)
class ControlSettings:
    """MPC settings (Section V-A): slot length, horizon, weights and input bounds."""

    # 20 ms .. 1 s: a slot holds the GCS's decision (p99 ~30 ms for the default scenario on a
    # loaded 2-core machine, so faster slots cannot run in real time) and 1 s is the longest
    # gap between setpoints an autopilot tolerates in offboard mode (PX4 COM_OF_LOSS_T = 1 s)
    dt_s: float = field(metadata=_rule(ge=0.02, le=1.0, why="slots of 20 ms .. 1 s"))
    horizon: int = field(metadata=_rule(ge=1, le=100))
    q: tuple[tuple[float, ...], ...] = field(metadata=_rule(matrix=4))
    r: tuple[tuple[float, ...], ...] = field(metadata=_rule(matrix=2))
    qf: tuple[tuple[float, ...], ...] = field(metadata=_rule(matrix=4))
    u_min_mps2: tuple[float, float]
    u_max_mps2: tuple[float, float]
    du_min_mps2: tuple[float, float]
    du_max_mps2: tuple[float, float]
    min_speed_mps: float = field(metadata=_rule(gt=0, le=MAX_SPEED_MPS))
    max_speed_mps: float = field(metadata=_rule(gt=0, le=MAX_SPEED_MPS))
    keep_out: bool


@dataclass(frozen=True)
class LinkSettings:
    """Downlink settings (Sections II-B, III): FBL coding and the EH floor."""

    blocklength: int = field(metadata=_rule(ge=1, le=65535, why="LAWN_SLOT_COMMAND.blocklength is uint16"))
    target_eps: float = field(metadata=_rule(ge=1e-9, lt=0.5))
    se_threshold_bps_hz: float = field(metadata=_rule(ge=0, le=100))
    pe_min_dbm: float = field(metadata=_rule(ge=-200, le=60))
    fbl_formula: FblFormula
    decode_failure_policy: DecodeFailurePolicy

    @cached_property  # derived once: a frozen value, read in every slot's hot loops
    def pe_min_w(self) -> float:
        return float(dbm_to_w(self.pe_min_dbm))


@dataclass(frozen=True)
class WindSettings:
    """Steady wind plus an Ornstein-Uhlenbeck gust per axis, added to ground velocity."""

    mean_mps: tuple[float, float]
    gust_sigma_mps: float = field(metadata=_rule(ge=0, le=MAX_SPEED_MPS))
    gust_tau_s: float = field(metadata=_rule(gt=0, le=1e6))


@dataclass(frozen=True)
class Scenario:
    """A whole run's settings. ``uas`` and ``nfz`` keep file order."""

    name: str
    seed: int = field(metadata=_rule(ge=0, le=2**63 - 1))
    origin: GeodeticOrigin
    airspace: Airspace
    base_station: BaseStation
    uas: tuple[Uas, ...]
    nfz: tuple[Nfz, ...]
    stream: StreamSettings
    control: ControlSettings
    link: LinkSettings
    wind: WindSettings

    @cached_property  # derived once: a frozen value, read by the planner, the loops and the summary
    def nfz_set(self) -> NfzSet:
        """The NFZs as arrays, file order."""
        return NfzSet.of(self.nfz)

    def has_arrived(self, uas: Uas, position_m: ArrayLike) -> np.ndarray:
        """Whether ``position_m`` ``(..., 2)`` lies within the arrival radius of ``uas``'s destination:
        bool ``(...)`` (the one arrival test of the planner, the station, the loops and the summary)."""
        p = np.asarray(position_m, dtype=float)
        d = np.hypot(p[..., 0] - uas.destination_m[0], p[..., 1] - uas.destination_m[1])
        return d <= self.stream.arrival_radius_m

    def uas_by_id(self, uas_id: int) -> Uas:
        """The UAS with MAVLink system id ``uas_id``; KeyError if none."""
        for vehicle in self.uas:
            if vehicle.id == uas_id:
                return vehicle
        raise KeyError(uas_id)
