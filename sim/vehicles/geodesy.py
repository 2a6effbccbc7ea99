"""Latitude and longitude of a point of the ENU world frame (the JSBSim adapter places its
aircraft with them; pure math, no JSBSim)."""

from __future__ import annotations

import math

WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3


def geodetic_of_enu(origin_lat_deg: float, origin_lon_deg: float, east_m: float, north_m: float) -> tuple[float, float]:
    """Latitude and longitude (deg) of a point ``east_m``/``north_m`` from the origin (WGS-84
    radii of curvature at the origin; the error is far below a metre over scenario sizes)."""
    lat = math.radians(origin_lat_deg)
    s2 = math.sin(lat) ** 2
    r_meridian = WGS84_A_M * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s2) ** 1.5
    r_normal = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s2)
    return (
        origin_lat_deg + math.degrees(north_m / r_meridian),
        origin_lon_deg + math.degrees(east_m / (r_normal * math.cos(lat))),
    )
