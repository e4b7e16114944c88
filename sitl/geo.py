"""Local tangent plane (NED metres) around a home point ↔ WGS-84 latitude/longitude/altitude.

The horizontal map is PX4's ``map_projection``: an azimuthal equidistant projection on
a sphere of radius ``EARTH_RADIUS_M`` (PX4's ``CONSTANTS_RADIUS_OF_EARTH``), so local
coordinates agree with PX4 SITL, QGroundControl and MAVSDK scripts written for them.
Altitude is kept separate from the horizontal map, as PX4 does:
``alt_amsl_m = origin.alt_amsl_m − down_m``.

Accuracy (docs/autopilot.md): the projection is exact on the sphere (distance and
bearing from the origin are the great-circle ones), and its inverse recovers the input
to well under a millimetre anywhere within 100 km. Against the WGS-84 ellipsoid the
sphere makes distances up to ≈0.6 % wrong (the meridian radius of curvature is 6335 km
at the equator, 6400 km at the poles): about 6 m per km, the same error PX4 accepts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sitl.vehicle_api import GeoPoint

EARTH_RADIUS_M = 6_371_000.0


class GeoError(ValueError):
    """A latitude, longitude or altitude that cannot be a point on the Earth."""


def validate_geo(point: GeoPoint, what: str = "point") -> None:
    """Raise ``GeoError`` unless ``point`` has finite, in-range coordinates."""
    lat, lon, alt = point.lat_deg, point.lon_deg, point.alt_amsl_m
    if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)):
        raise GeoError(f"{what}: latitude, longitude and altitude must be finite, got {point}")
    if not -90.0 <= lat <= 90.0:
        raise GeoError(f"{what}: latitude {lat} deg is outside [-90, 90]")
    if not -180.0 <= lon <= 180.0:
        raise GeoError(f"{what}: longitude {lon} deg is outside [-180, 180]")


def _wrap_lon_deg(lon_deg: float) -> float:
    wrapped = (lon_deg + 180.0) % 360.0 - 180.0
    # Keep +180 as given rather than folding it to −180: both name the same meridian.
    return 180.0 if wrapped == -180.0 and lon_deg > 0 else wrapped


class LocalTangentPlane:
    """NED frame with its origin at ``origin``; x north, y east, z down (metres)."""

    def __init__(self, origin: GeoPoint) -> None:
        validate_geo(origin, "origin")
        if abs(origin.lat_deg) > 89.9:
            # The azimuthal projection is defined there, but "north" is not.
            raise GeoError("origin latitude within 0.1 deg of a pole has no usable north")
        self.origin = origin
        self._lat0_rad = math.radians(origin.lat_deg)
        self._lon0_rad = math.radians(origin.lon_deg)
        self._sin_lat0 = math.sin(self._lat0_rad)
        self._cos_lat0 = math.cos(self._lat0_rad)

    def to_ned(self, point: GeoPoint) -> np.ndarray:
        """NED position (m) of a WGS-84 point relative to the origin."""
        validate_geo(point)
        lat = math.radians(point.lat_deg)
        dlon = math.radians(point.lon_deg) - self._lon0_rad
        sin_lat, cos_lat = math.sin(lat), math.cos(lat)
        cos_dlon = math.cos(dlon)
        # Haversine keeps the central angle accurate for offsets of millimetres,
        # where acos of PX4's dot product would lose half the significant digits.
        hav = (
            math.sin((lat - self._lat0_rad) / 2.0) ** 2
            + self._cos_lat0 * cos_lat * math.sin(dlon / 2.0) ** 2
        )
        c = 2.0 * math.asin(min(1.0, math.sqrt(hav)))
        k = c / math.sin(c) if c > 1e-12 else 1.0
        north = k * (self._cos_lat0 * sin_lat - self._sin_lat0 * cos_lat * cos_dlon)
        east = k * cos_lat * math.sin(dlon)
        down = self.origin.alt_amsl_m - point.alt_amsl_m
        return np.array([north * EARTH_RADIUS_M, east * EARTH_RADIUS_M, down])

    def to_geo(self, pos_ned_m: Sequence[float] | np.ndarray) -> GeoPoint:
        """WGS-84 point at NED position ``pos_ned_m`` (m) from the origin."""
        north_m, east_m, down_m = (float(v) for v in pos_ned_m)
        if not (math.isfinite(north_m) and math.isfinite(east_m) and math.isfinite(down_m)):
            raise GeoError(f"NED position must be finite, got {(north_m, east_m, down_m)}")
        x = north_m / EARTH_RADIUS_M
        y = east_m / EARTH_RADIUS_M
        c = math.hypot(x, y)
        if c > math.pi:
            raise GeoError(f"NED offset of {c * EARTH_RADIUS_M:.0f} m is beyond the antipode")
        if c < 1e-15:
            lat, lon = self._lat0_rad, self._lon0_rad
        else:
            sin_c, cos_c = math.sin(c), math.cos(c)
            lat = math.asin(
                max(-1.0, min(1.0, cos_c * self._sin_lat0 + x * sin_c * self._cos_lat0 / c))
            )
            lon = self._lon0_rad + math.atan2(
                y * sin_c, c * self._cos_lat0 * cos_c - x * self._sin_lat0 * sin_c
            )
        return GeoPoint(
            lat_deg=math.degrees(lat),
            lon_deg=_wrap_lon_deg(math.degrees(lon)),
            alt_amsl_m=self.origin.alt_amsl_m - down_m,
        )


def geo_to_ned(point: GeoPoint, origin: GeoPoint) -> np.ndarray:
    return LocalTangentPlane(origin).to_ned(point)


def ned_to_geo(pos_ned_m: Sequence[float] | np.ndarray, origin: GeoPoint) -> GeoPoint:
    return LocalTangentPlane(origin).to_geo(pos_ned_m)
