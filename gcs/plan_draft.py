"""A mission plan being drawn on the map: waypoints, geofence and rally points in the
vehicle's local frame (metres north and east of the local origin, altitude above home),
turned into a QGroundControl ``Plan`` about home and back.

Pure and viser-free, so the Plan tab is a thin layer over it and a test can build a plan
without a page. The mission made from the waypoints is QGroundControl's simple plan:
take off at home to the first waypoint's altitude, the waypoints in order, return.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gcs import plan as qgc
from gcs.commands import MissionItem
from gcs.plan import FenceCircle, FencePolygon, Plan, RallyPoint
from mavcommon.dialect import mavlink2 as mavlink

EARTH_RADIUS_M = 6_371_000.0
NAV_WAYPOINT = 16
NAV_RETURN_TO_LAUNCH = 20
NAV_TAKEOFF = 22
MAX_ALT_M = 500.0


class DraftError(ValueError):
    """An edit the draft cannot take; the message says why."""


@dataclass(frozen=True)
class Home:
    """Home in both frames: local NED (the vehicle's) and global (the plan's)."""

    ned_m: tuple[float, float, float]
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float

    def to_global(self, north_m: float, east_m: float) -> tuple[float, float]:
        d_n, d_e = north_m - self.ned_m[0], east_m - self.ned_m[1]
        lat = self.lat_deg + math.degrees(d_n / EARTH_RADIUS_M)
        r_e = EARTH_RADIUS_M * math.cos(math.radians(self.lat_deg))
        return lat, self.lon_deg + math.degrees(d_e / r_e)

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        d_n = math.radians(lat_deg - self.lat_deg) * EARTH_RADIUS_M
        d_e = math.radians(lon_deg - self.lon_deg) * EARTH_RADIUS_M
        d_e *= math.cos(math.radians(self.lat_deg))
        return self.ned_m[0] + d_n, self.ned_m[1] + d_e


@dataclass
class DraftZone:
    inclusion: bool
    vertices_ne_m: list[tuple[float, float]] | None = None  # a polygon
    centre_ne_m: tuple[float, float] | None = None  # or a circle
    radius_m: float = 0.0


def _finite(what: str, *values: float) -> None:
    if not all(math.isfinite(v) for v in values):
        raise DraftError(f"{what} must be finite, got {values}")


def _alt(alt_m: float) -> float:
    _finite("altitude", alt_m)
    if not 0.5 <= alt_m <= MAX_ALT_M:
        raise DraftError(f"altitude must be 0.5-{MAX_ALT_M:g} m above home, got {alt_m:g}")
    return float(alt_m)


@dataclass
class PlanDraft:
    waypoints: list[list[float]] = field(default_factory=list)  # [north, east, alt above home]
    zones: list[DraftZone] = field(default_factory=list)
    open_fence_ne_m: list[tuple[float, float]] = field(default_factory=list)
    rally: list[list[float]] = field(default_factory=list)  # [north, east, alt above home]
    revision: int = 0  # changes on every edit: the view redraws when it does

    def _changed(self) -> None:
        self.revision += 1

    def _index(self, i: int) -> int:
        if not 0 <= i < len(self.waypoints):
            raise DraftError(f"no waypoint {i + 1} (the draft has {len(self.waypoints)})")
        return i

    # -- waypoints ---------------------------------------------------------------------
    def add_waypoint(self, north_m: float, east_m: float, alt_m: float) -> int:
        _finite("a waypoint", north_m, east_m)
        self.waypoints.append([float(north_m), float(east_m), _alt(alt_m)])
        self._changed()
        return len(self.waypoints) - 1

    def move_waypoint(self, i: int, north_m: float, east_m: float) -> None:
        _finite("a waypoint", north_m, east_m)
        wp = self.waypoints[self._index(i)]
        if (wp[0], wp[1]) != (north_m, east_m):
            wp[0], wp[1] = float(north_m), float(east_m)
            self._changed()

    def set_altitude(self, i: int, alt_m: float) -> None:
        self.waypoints[self._index(i)][2] = _alt(alt_m)
        self._changed()

    def remove_waypoint(self, i: int) -> None:
        del self.waypoints[self._index(i)]
        self._changed()

    # -- fence and rally ---------------------------------------------------------------
    def add_fence_vertex(self, north_m: float, east_m: float) -> None:
        _finite("a fence vertex", north_m, east_m)
        self.open_fence_ne_m.append((float(north_m), float(east_m)))
        self._changed()

    def close_fence(self, inclusion: bool = True) -> None:
        if len(self.open_fence_ne_m) < 3:
            raise DraftError(
                f"a fence polygon needs 3 or more vertices, got {len(self.open_fence_ne_m)}"
            )
        self.zones.append(DraftZone(inclusion, vertices_ne_m=list(self.open_fence_ne_m)))
        self.open_fence_ne_m.clear()
        self._changed()

    def add_fence_circle(
        self, north_m: float, east_m: float, radius_m: float, inclusion: bool = True
    ) -> None:
        _finite("a fence circle", north_m, east_m, radius_m)
        if radius_m <= 0.0:
            raise DraftError(f"a fence circle's radius must be > 0 m, got {radius_m:g}")
        self.zones.append(DraftZone(inclusion, centre_ne_m=(north_m, east_m), radius_m=radius_m))
        self._changed()

    def add_rally_point(self, north_m: float, east_m: float, alt_m: float) -> None:
        _finite("a rally point", north_m, east_m)
        self.rally.append([float(north_m), float(east_m), _alt(alt_m)])
        self._changed()

    def clear(self) -> None:
        self.waypoints.clear()
        self.zones.clear()
        self.open_fence_ne_m.clear()
        self.rally.clear()
        self._changed()

    # -- plans -------------------------------------------------------------------------
    def to_plan(self, home: Home) -> Plan:
        if not self.waypoints:
            raise DraftError("the draft has no waypoints: click the ground to add some")
        frame = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
        items = [
            MissionItem(NAV_TAKEOFF, home.lat_deg, home.lon_deg, self.waypoints[0][2],
                        (0.0, 0.0, 0.0, math.nan), frame)
        ]  # fmt: skip
        for n, e, alt in self.waypoints:
            lat, lon = home.to_global(n, e)
            items.append(MissionItem(NAV_WAYPOINT, lat, lon, alt, (0.0, 0.0, 0.0, math.nan), frame))
        items.append(MissionItem(NAV_RETURN_TO_LAUNCH, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0, 0.0),
                                 mavlink.MAV_FRAME_MISSION))  # fmt: skip
        plan = Plan(items, home.lat_deg, home.lon_deg, home.alt_amsl_m)
        zones: list[qgc.FenceZone] = []
        for z in self.zones:
            if z.vertices_ne_m is not None:
                verts = tuple(home.to_global(n, e) for n, e in z.vertices_ne_m)
                zones.append(FencePolygon(verts, z.inclusion))
            elif z.centre_ne_m is not None:
                lat, lon = home.to_global(*z.centre_ne_m)
                zones.append(FenceCircle(lat, lon, z.radius_m, z.inclusion))
        plan.geofence = qgc.geofence_json(zones)
        rally = [RallyPoint(*home.to_global(n, e), alt) for n, e, alt in self.rally]
        plan.rally_points = qgc.rally_json(rally)
        return plan

    @classmethod
    def from_plan(cls, plan: Plan, home: Home) -> PlanDraft:
        """The plan's waypoints (NAV_WAYPOINT items with a position), fence and rally
        points as a draft about ``home``."""
        d = cls()
        for it in plan.items:
            if it.command == NAV_WAYPOINT and math.isfinite(it.lat_deg + it.lon_deg):
                n, e = home.to_local(it.lat_deg, it.lon_deg)
                d.waypoints.append([n, e, float(it.rel_alt_m)])
        for z in qgc.fence_zones(plan):
            if isinstance(z, FencePolygon):
                verts = [home.to_local(lat, lon) for lat, lon in z.vertices_deg]
                d.zones.append(DraftZone(z.inclusion, vertices_ne_m=verts))
            else:
                centre = home.to_local(z.lat_deg, z.lon_deg)
                d.zones.append(DraftZone(z.inclusion, centre_ne_m=centre, radius_m=z.radius_m))
        for p in qgc.rally_points(plan):
            d.rally.append([*home.to_local(p.lat_deg, p.lon_deg), p.rel_alt_m])
        return d


def plan_points_ned(plan: Plan, home: Home) -> np.ndarray:
    """Local NED of each mission item that has a place (N x 3; NaN rows for the rest;
    a return is drawn at home)."""
    out = np.full((len(plan.items), 3), np.nan)
    for i, it in enumerate(plan.items):
        if it.command == NAV_RETURN_TO_LAUNCH:
            out[i] = (home.ned_m[0], home.ned_m[1], home.ned_m[2])
        elif math.isfinite(it.lat_deg + it.lon_deg) and (it.lat_deg, it.lon_deg) != (0.0, 0.0):
            n, e = home.to_local(it.lat_deg, it.lon_deg)
            alt = it.rel_alt_m if math.isfinite(it.rel_alt_m) else 0.0
            out[i] = (n, e, home.ned_m[2] - alt)
    return out
