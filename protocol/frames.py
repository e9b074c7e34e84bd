"""Frames: the paper's plane, MAVLink's local NED frame and WGS-84 geodetic coordinates.

The paper's plane is (x, y) with heading theta from the x axis, counter-clockwise. We take
the paper's x as east and y as north (NOTES 7), so

    north = y,  east = x,  down = -altitude,  yaw = pi/2 - theta  (clockwise from north).

Geodetic positions come from a local tangent plane at a configured origin (equirectangular
approximation on the WGS-84 ellipsoid's local radii), accurate to millimetres over the
few-kilometre airspaces simulated here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "GeodeticOrigin",
    "ned_to_plane",
    "plane_to_ned",
    "plane_velocity_to_ned",
    "theta_to_yaw_rad",
    "wrap_angle_rad",
    "yaw_to_theta_rad",
]

_WGS84_A_M = 6378137.0
_WGS84_E2 = 6.69437999014e-3


def wrap_angle_rad(angle_rad: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def plane_to_ned(x_m: float, y_m: float, altitude_m: float) -> tuple[float, float, float]:
    """Paper plane (x east, y north) and altitude above the origin to local NED."""
    return (y_m, x_m, -altitude_m)


def ned_to_plane(north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
    """Local NED to paper plane (x, y) and altitude."""
    return (east_m, north_m, -down_m)


def plane_velocity_to_ned(vx_mps: float, vy_mps: float, vz_up_mps: float = 0.0) -> tuple[float, float, float]:
    """Velocity in the paper plane (and up) to NED velocity."""
    return (vy_mps, vx_mps, -vz_up_mps)


def theta_to_yaw_rad(theta_rad: float) -> float:
    """Paper heading (CCW from x/east) to MAVLink yaw (CW from north), wrapped to (-pi, pi]."""
    return wrap_angle_rad(math.pi / 2.0 - theta_rad)


def yaw_to_theta_rad(yaw_rad: float) -> float:
    """MAVLink yaw (CW from north) to paper heading (CCW from east), wrapped to (-pi, pi]."""
    return wrap_angle_rad(math.pi / 2.0 - yaw_rad)


@dataclass(frozen=True)
class GeodeticOrigin:
    """WGS-84 position of the plane's (0, 0) at ground level."""

    lat_deg: float
    lon_deg: float
    alt_m: float

    def _radii_m(self) -> tuple[float, float]:
        lat = math.radians(self.lat_deg)
        s2 = math.sin(lat) ** 2
        meridional = _WGS84_A_M * (1.0 - _WGS84_E2) / (1.0 - _WGS84_E2 * s2) ** 1.5
        normal = _WGS84_A_M / math.sqrt(1.0 - _WGS84_E2 * s2)
        return meridional, normal * math.cos(lat)

    def to_geodetic(self, x_m: float, y_m: float, altitude_m: float) -> tuple[float, float, float]:
        """Plane (x east, y north, altitude) to (lat_deg, lon_deg, alt_m above MSL)."""
        r_north, r_east = self._radii_m()
        lat = self.lat_deg + math.degrees(y_m / r_north)
        lon = self.lon_deg + math.degrees(x_m / r_east)
        return (lat, lon, self.alt_m + altitude_m)

    def to_plane(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m above MSL) to plane (x east, y north, altitude)."""
        r_north, r_east = self._radii_m()
        y = math.radians(lat_deg - self.lat_deg) * r_north
        x = math.radians(lon_deg - self.lon_deg) * r_east
        return (x, y, alt_m - self.alt_m)
