"""QGroundControl ``.plan`` files, mission part: read into ``MissionItem``s, write back.

The format is QGroundControl's documented JSON ("File Formats" in its developer guide):
a top-level object with ``fileType: "Plan"``, ``version: 1``, ``groundStation``, and a
``mission`` object (``version: 2``, ``firmwareType``, ``vehicleType``, ``cruiseSpeed``,
``hoverSpeed``, ``plannedHomePosition: [lat, lon, alt AMSL]`` and ``items``), plus
``geoFence`` and ``rallyPoints``. A mission item is a ``SimpleItem`` with ``command``,
``frame``, ``autoContinue``, ``doJumpId`` and ``params`` (seven numbers, ``null`` for
NaN: params 5-7 are latitude, longitude and altitude). ``ComplexItem``s (surveys,
corridor scans) are refused by name, one line, rather than flown wrongly.

``geoFence`` holds ``circles`` (``{"circle": {"center": [lat, lon], "radius": m},
"inclusion": bool, "version": 1}``) and ``polygons`` (``{"polygon": [[lat, lon], ...],
"inclusion": bool, "version": 1}``); ``rallyPoints`` holds ``points`` (``[lat, lon, alt
above home]``). They are checked on load, read as ``FenceCircle`` / ``FencePolygon`` /
``RallyPoint`` (``fence_zones``, ``rally_points``), turned into the MAVLink fence and rally
plans (``fence_items``, ``rally_items``) and back, and written in the same form.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcs.commands import MissionItem
from mavcommon.dialect import mavlink2 as mavlink

# MAV_CMD numbers of the fence and rally plans (MAVLink common).
FENCE_POLYGON_INCLUSION = 5001
FENCE_POLYGON_EXCLUSION = 5002
FENCE_CIRCLE_INCLUSION = 5003
FENCE_CIRCLE_EXCLUSION = 5004
RALLY_POINT = 5100

PX4_FIRMWARE = 12  # MAV_AUTOPILOT_PX4
QUADROTOR = 2  # MAV_TYPE_QUADROTOR
SUPPORTED_FRAMES = (
    mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_MISSION,
    mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
)


class PlanError(ValueError):
    """A .plan file that cannot be used; the message says where and why."""


@dataclass
class Plan:
    items: list[MissionItem]
    home_lat_deg: float
    home_lon_deg: float
    home_alt_amsl_m: float
    cruise_speed_m_s: float = 15.0
    hover_speed_m_s: float = 5.0
    ground_station: str = "QGroundControl"
    geofence: dict[str, Any] = field(
        default_factory=lambda: {"circles": [], "polygons": [], "version": 2}
    )
    rally_points: dict[str, Any] = field(default_factory=lambda: {"points": [], "version": 2})


@dataclass(frozen=True)
class FenceCircle:
    lat_deg: float
    lon_deg: float
    radius_m: float
    inclusion: bool = True


@dataclass(frozen=True)
class FencePolygon:
    vertices_deg: tuple[tuple[float, float], ...]  # (lat, lon) each
    inclusion: bool = True


FenceZone = FenceCircle | FencePolygon


@dataclass(frozen=True)
class RallyPoint:
    lat_deg: float
    lon_deg: float
    rel_alt_m: float


def _num(v: Any, where: str) -> float:
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise PlanError(f"{where}: expected a number or null, got {v!r}")
    return float(v)


def _json_num(x: float) -> float | int | None:
    if not math.isfinite(x):
        return None
    return int(x) if float(x).is_integer() and abs(x) < 2**31 else x


def from_json(text: str) -> Plan:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanError(f"not JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise PlanError('not a QGroundControl plan: fileType must be "Plan"')
    mission = doc.get("mission")
    if not isinstance(mission, dict):
        raise PlanError("the plan has no mission object")
    home = mission.get("plannedHomePosition")
    if not (isinstance(home, list) and len(home) == 3):
        raise PlanError("mission.plannedHomePosition must be [lat, lon, alt]")
    h = [_num(v, "mission.plannedHomePosition") for v in home]
    items: list[MissionItem] = []
    for i, it in enumerate(mission.get("items", [])):
        where = f"mission.items[{i}]"
        if not isinstance(it, dict):
            raise PlanError(f"{where}: not an object")
        if it.get("type") != "SimpleItem":
            raise PlanError(f"{where}: {it.get('type')!r} items (surveys, scans) are not supported")
        params = it.get("params")
        if not (isinstance(params, list) and len(params) == 7):
            raise PlanError(f"{where}: params must be seven numbers or nulls")
        p = [_num(v, f"{where}.params") for v in params]
        frame = int(_num(it.get("frame"), f"{where}.frame"))
        if frame not in SUPPORTED_FRAMES:
            raise PlanError(f"{where}: frame {frame} is not supported (use 0, 3 or 2)")
        command = int(_num(it.get("command"), f"{where}.command"))
        items.append(MissionItem(command, p[4], p[5], p[6], (p[0], p[1], p[2], p[3]), frame))
    plan = Plan(
        items,
        h[0],
        h[1],
        h[2],
        cruise_speed_m_s=_num(mission.get("cruiseSpeed", 15.0), "mission.cruiseSpeed"),
        hover_speed_m_s=_num(mission.get("hoverSpeed", 5.0), "mission.hoverSpeed"),
        ground_station=str(doc.get("groundStation", "QGroundControl")),
        geofence=doc.get("geoFence") or {"circles": [], "polygons": [], "version": 2},
        rally_points=doc.get("rallyPoints") or {"points": [], "version": 2},
    )
    fence_zones(plan)  # checked now: a bad fence is refused on import, not on upload
    rally_points(plan)
    return plan


def _latlon(v: Any, where: str) -> tuple[float, float]:
    if not (isinstance(v, list) and len(v) >= 2):
        raise PlanError(f"{where}: expected [lat, lon]")
    lat, lon = _num(v[0], where), _num(v[1], where)
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise PlanError(f"{where}: [{lat}, {lon}] is not a latitude and longitude")
    return lat, lon


def fence_zones(plan: Plan) -> list[FenceZone]:
    """The plan's geofence, polygons first (as QGroundControl uploads them)."""
    fence = plan.geofence
    if not isinstance(fence, dict):
        raise PlanError("geoFence must be an object")
    zones: list[FenceZone] = []
    for i, p in enumerate(fence.get("polygons", [])):
        where = f"geoFence.polygons[{i}]"
        verts = p.get("polygon") if isinstance(p, dict) else None
        if not (isinstance(verts, list) and len(verts) >= 3):
            raise PlanError(f"{where}: a polygon needs 3 or more [lat, lon] vertices")
        pts = tuple(_latlon(v, f"{where}.polygon[{k}]") for k, v in enumerate(verts))
        zones.append(FencePolygon(pts, bool(p.get("inclusion", True))))
    for i, c in enumerate(fence.get("circles", [])):
        where = f"geoFence.circles[{i}]"
        circle = c.get("circle") if isinstance(c, dict) else None
        if not isinstance(circle, dict):
            raise PlanError(f"{where}: expected {{circle: {{center, radius}}}}")
        lat, lon = _latlon(circle.get("center"), f"{where}.circle.center")
        radius = _num(circle.get("radius"), f"{where}.circle.radius")
        if not radius > 0.0:
            raise PlanError(f"{where}: radius must be > 0 m, got {radius:g}")
        zones.append(FenceCircle(lat, lon, radius, bool(c.get("inclusion", True))))
    return zones


def rally_points(plan: Plan) -> list[RallyPoint]:
    rally = plan.rally_points
    if not isinstance(rally, dict):
        raise PlanError("rallyPoints must be an object")
    out = []
    for i, p in enumerate(rally.get("points", [])):
        where = f"rallyPoints.points[{i}]"
        if not (isinstance(p, list) and len(p) == 3):
            raise PlanError(f"{where}: expected [lat, lon, alt]")
        lat, lon = _latlon(p, where)
        out.append(RallyPoint(lat, lon, _num(p[2], where)))
    return out


def geofence_json(zones: list[FenceZone]) -> dict[str, Any]:
    circles, polygons = [], []
    for z in zones:
        if isinstance(z, FenceCircle):
            circles.append(
                {
                    "circle": {"center": [z.lat_deg, z.lon_deg], "radius": _json_num(z.radius_m)},
                    "inclusion": z.inclusion,
                    "version": 1,
                }
            )
        else:
            poly = [[lat, lon] for lat, lon in z.vertices_deg]
            polygons.append({"inclusion": z.inclusion, "polygon": poly, "version": 1})
    return {"circles": circles, "polygons": polygons, "version": 2}


def rally_json(points: list[RallyPoint]) -> dict[str, Any]:
    pts = [[p.lat_deg, p.lon_deg, _json_num(p.rel_alt_m)] for p in points]
    return {"points": pts, "version": 2}


def fence_items(zones: list[FenceZone]) -> list[MissionItem]:
    """The MAV_MISSION_TYPE_FENCE plan: a polygon is one item per vertex, each carrying
    the vertex count in param 1; a circle is one item with its radius in param 1."""
    items: list[MissionItem] = []
    for z in zones:
        if isinstance(z, FenceCircle):
            cmd = FENCE_CIRCLE_INCLUSION if z.inclusion else FENCE_CIRCLE_EXCLUSION
            items.append(
                MissionItem(
                    cmd,
                    z.lat_deg,
                    z.lon_deg,
                    0.0,
                    (z.radius_m, 0.0, 0.0, 0.0),
                    mavlink.MAV_FRAME_GLOBAL,
                )
            )
        else:
            cmd = FENCE_POLYGON_INCLUSION if z.inclusion else FENCE_POLYGON_EXCLUSION
            n = float(len(z.vertices_deg))
            for lat, lon in z.vertices_deg:
                items.append(
                    MissionItem(cmd, lat, lon, 0.0, (n, 0.0, 0.0, 0.0), mavlink.MAV_FRAME_GLOBAL)
                )
    return items


def zones_from_items(items: list[MissionItem]) -> list[FenceZone]:
    """A downloaded fence plan back as zones (items it does not know are skipped)."""
    zones: list[FenceZone] = []
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
            zones.append(
                FenceCircle(
                    it.lat_deg, it.lon_deg, it.params[0], it.command == FENCE_CIRCLE_INCLUSION
                )
            )
            i += 1
        elif it.command in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
            n = max(1, int(it.params[0]))
            verts = tuple((v.lat_deg, v.lon_deg) for v in items[i : i + n])
            zones.append(FencePolygon(verts, it.command == FENCE_POLYGON_INCLUSION))
            i += n
        else:
            i += 1
    return zones


def rally_items(points: list[RallyPoint]) -> list[MissionItem]:
    return [
        MissionItem(
            RALLY_POINT,
            p.lat_deg,
            p.lon_deg,
            p.rel_alt_m,
            (0.0, 0.0, 0.0, 0.0),
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        )
        for p in points
    ]


def rally_from_items(items: list[MissionItem]) -> list[RallyPoint]:
    return [
        RallyPoint(it.lat_deg, it.lon_deg, it.rel_alt_m)
        for it in items
        if it.command == RALLY_POINT
    ]


def load(path: Path) -> Plan:
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise PlanError(f"{path}: {exc.strerror or exc}") from None
    try:
        return from_json(text)
    except PlanError as exc:
        raise PlanError(f"{path}: {exc}") from None


def to_json_obj(plan: Plan) -> dict[str, Any]:
    items = []
    for i, it in enumerate(plan.items):
        params = [*it.params, it.lat_deg, it.lon_deg, it.rel_alt_m]
        items.append(
            {
                "type": "SimpleItem",
                "autoContinue": True,
                "command": it.command,
                "doJumpId": i + 1,
                "frame": it.frame,
                "params": [_json_num(float(v)) for v in params],
            }
        )
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": plan.ground_station,
        "mission": {
            "version": 2,
            "firmwareType": PX4_FIRMWARE,
            "vehicleType": QUADROTOR,
            "cruiseSpeed": _json_num(plan.cruise_speed_m_s),
            "hoverSpeed": _json_num(plan.hover_speed_m_s),
            "plannedHomePosition": [
                _json_num(plan.home_lat_deg),
                _json_num(plan.home_lon_deg),
                _json_num(plan.home_alt_amsl_m),
            ],
            "items": items,
        },
        "geoFence": plan.geofence,
        "rallyPoints": plan.rally_points,
    }


def dumps(plan: Plan) -> str:
    return json.dumps(to_json_obj(plan), indent=4)


def save(plan: Plan, path: Path) -> None:
    Path(path).write_text(dumps(plan) + "\n")
