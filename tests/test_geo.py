"""Local tangent plane ↔ WGS-84: round trips and agreement with spherical geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.geo import EARTH_RADIUS_M, GeoError, LocalTangentPlane
from sitl.vehicle_api import GeoPoint

lats = st.floats(-80.0, 80.0)
lons = st.floats(-180.0, 180.0)
alts = st.floats(-400.0, 8000.0)
offsets_m = st.floats(-50_000.0, 50_000.0)


def _unit_vector(lat_deg: float, lon_deg: float) -> np.ndarray:
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    return np.array([math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)])


def _great_circle_m(a: GeoPoint, b: GeoPoint) -> float:
    ua, ub = _unit_vector(a.lat_deg, a.lon_deg), _unit_vector(b.lat_deg, b.lon_deg)
    return EARTH_RADIUS_M * math.atan2(float(np.linalg.norm(np.cross(ua, ub))), float(ua @ ub))


@settings(max_examples=60, deadline=None)
@given(lats, lons, alts, offsets_m, offsets_m, st.floats(-1000.0, 1000.0))
def test_ned_to_geo_to_ned_round_trip_is_submillimetre(
    lat0: float, lon0: float, alt0: float, n: float, e: float, d: float
) -> None:
    ltp = LocalTangentPlane(GeoPoint(lat0, lon0, alt0))
    back = ltp.to_ned(ltp.to_geo([n, e, d]))
    assert np.allclose(back, [n, e, d], atol=1e-3, rtol=0.0)


@settings(max_examples=60, deadline=None)
@given(lats, lons, offsets_m, offsets_m)
def test_horizontal_distance_from_origin_is_the_great_circle_distance(
    lat0: float, lon0: float, n: float, e: float
) -> None:
    origin = GeoPoint(lat0, lon0, 0.0)
    point = LocalTangentPlane(origin).to_geo([n, e, 0.0])
    assert math.hypot(n, e) == pytest.approx(_great_circle_m(origin, point), abs=1e-3)


@settings(max_examples=60, deadline=None)
@given(lats, lons, alts, st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), alts)
def test_geo_to_ned_to_geo_round_trip(
    lat0: float, lon0: float, alt0: float, dlat: float, dlon: float, alt: float
) -> None:
    ltp = LocalTangentPlane(GeoPoint(lat0, lon0, alt0))
    lon = (lon0 + dlon + 180.0) % 360.0 - 180.0
    point = GeoPoint(lat0 + dlat, lon, alt)
    back = ltp.to_geo(ltp.to_ned(point))
    # 1e-8 deg is about a millimetre.
    assert back.lat_deg == pytest.approx(point.lat_deg, abs=1e-8)
    dlon_err = (back.lon_deg - point.lon_deg + 180.0) % 360.0 - 180.0
    assert abs(dlon_err) < 1e-8
    assert back.alt_amsl_m == pytest.approx(alt, abs=1e-6)


def test_north_and_east_point_the_right_way() -> None:
    ltp = LocalTangentPlane(GeoPoint(47.0, 8.0, 500.0))
    north = ltp.to_ned(GeoPoint(47.001, 8.0, 500.0))
    east = ltp.to_ned(GeoPoint(47.0, 8.001, 510.0))
    # One thousandth of a degree of latitude is R·π/180e3 ≈ 111 m.
    assert north[0] == pytest.approx(EARTH_RADIUS_M * math.radians(0.001), rel=1e-6)
    assert abs(north[1]) < 1e-6
    assert east[1] == pytest.approx(
        EARTH_RADIUS_M * math.radians(0.001) * math.cos(math.radians(47.0)), rel=1e-4
    )
    assert east[2] == pytest.approx(-10.0)


def test_crossing_the_antimeridian_stays_continuous() -> None:
    ltp = LocalTangentPlane(GeoPoint(0.0, 179.9999, 0.0))
    p = ltp.to_geo([0.0, 100.0, 0.0])
    assert -180.0 <= p.lon_deg <= 180.0
    assert ltp.to_ned(p)[1] == pytest.approx(100.0, abs=1e-4)


@pytest.mark.parametrize(
    "bad",
    [GeoPoint(91.0, 0.0, 0.0), GeoPoint(0.0, 181.0, 0.0), GeoPoint(math.nan, 0.0, 0.0)],
)
def test_bad_coordinates_raise_geo_error(bad: GeoPoint) -> None:
    with pytest.raises(GeoError):
        LocalTangentPlane(GeoPoint(0.0, 0.0, 0.0)).to_ned(bad)
    with pytest.raises(GeoError):
        LocalTangentPlane(bad)


def test_non_finite_ned_raises() -> None:
    with pytest.raises(GeoError, match="finite"):
        LocalTangentPlane(GeoPoint(0.0, 0.0, 0.0)).to_geo([math.inf, 0.0, 0.0])
