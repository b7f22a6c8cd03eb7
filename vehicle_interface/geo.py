"""Flat-earth conversion between local NED around a home and WGS-84 latitude, longitude and altitude (AMSL).

The one place both sides convert: the plant reports GLOBAL_POSITION_INT with it, the controller reads global
mission files (QGC WPL 110) with it. lat = home_lat + n / R, lon = home_lon + e / (R cos home_lat) (degrees,
wrapped to [-180, 180)), alt = home_alt - d; R the WGS-84 equatorial radius. Good to centimetres within a few
kilometres of home, which is what a SITL mission covers.
"""
from __future__ import annotations

import math

EARTH_RADIUS_M = 6378137.0      # WGS-84 equatorial radius: flat-earth offsets around home
DEFAULT_HOME = (47.397742, 8.545594, 488.0)     # PX4 SITL's default home: lat deg, lon deg, alt m AMSL


def _wrap_deg(lon: float) -> float:
    return (lon + 180.0) % 360.0 - 180.0 if math.isfinite(lon) else lon


class FlatEarth:
    """Local NED (m) around home <-> (lat deg, lon deg, alt m AMSL)."""

    __slots__ = ("home_lat_deg", "home_lon_deg", "home_alt_m", "deg_per_m_lat", "deg_per_m_lon")

    def __init__(self, home_lat_deg: float, home_lon_deg: float, home_alt_m: float):
        self.home_lat_deg, self.home_lon_deg, self.home_alt_m = home_lat_deg, home_lon_deg, home_alt_m
        self.deg_per_m_lat = math.degrees(1.0 / EARTH_RADIUS_M)
        self.deg_per_m_lon = math.degrees(1.0 / (EARTH_RADIUS_M * max(math.cos(math.radians(home_lat_deg)), 1e-9)))

    def global_from_ned(self, n_m: float, e_m: float, d_m: float) -> tuple:
        """(lat deg, lon deg wrapped, alt m AMSL) of a local NED point."""
        return (self.home_lat_deg + n_m * self.deg_per_m_lat,
                _wrap_deg(self.home_lon_deg + e_m * self.deg_per_m_lon),
                self.home_alt_m - d_m)

    def ned_from_global(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple:
        """The local NED point (m) of (lat, lon, alt AMSL): the inverse of `global_from_ned`."""
        return ((lat_deg - self.home_lat_deg) / self.deg_per_m_lat,
                _wrap_deg(lon_deg - self.home_lon_deg) / self.deg_per_m_lon,
                self.home_alt_m - alt_amsl_m)
