"""QGroundControl .plan files: a plan as QGroundControl writes it (tests/data, built from
its documented format) imports, exports back equal, and flies on the real vehicle."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from gcs import plan as qgc
from gcs.client import GcsClient
from gcs.commands import Outcome
from gcs.link import UdpLink, parse_endpoint
from mavcommon.dialect import mavlink2 as mavlink
from tests.conftest import SitlFactory

PORT_OFFSET_BASE = 23600
SAMPLE = Path(__file__).parent / "data" / "three_waypoints.plan"
ITEM_KEYS = ("type", "command", "frame", "doJumpId", "autoContinue")


def test_a_qgroundcontrol_plan_imports_with_its_items_and_home():
    p = qgc.load(SAMPLE)
    assert [it.command for it in p.items] == [22, 16, 16, 16, 20]
    assert (p.home_lat_deg, p.home_lon_deg, p.home_alt_amsl_m) == (47.397742, 8.545594, 488.0)
    wp = p.items[2]
    assert (wp.lat_deg, wp.lon_deg, wp.rel_alt_m) == (47.397832, 8.545727, 6.0)
    assert math.isnan(wp.params[3])  # QGroundControl's null: yaw unchanged
    assert wp.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT


def test_export_gives_back_the_same_mission(tmp_path: Path):
    original = json.loads(SAMPLE.read_text())
    out = tmp_path / "out.plan"
    qgc.save(qgc.load(SAMPLE), out)
    back = json.loads(out.read_text())
    assert back["fileType"] == "Plan" and back["version"] == 1
    m0, m1 = original["mission"], back["mission"]
    for key in ("version", "firmwareType", "vehicleType", "cruiseSpeed", "hoverSpeed"):
        assert m1[key] == m0[key], key
    assert m1["plannedHomePosition"] == m0["plannedHomePosition"]
    assert len(m1["items"]) == len(m0["items"])
    for a, b in zip(m0["items"], m1["items"], strict=True):
        assert {k: a[k] for k in ITEM_KEYS} == {k: b[k] for k in ITEM_KEYS}
        assert a["params"] == b["params"]  # null stays null, numbers bit for bit
    assert back["geoFence"] == original["geoFence"]
    assert back["rallyPoints"] == original["rallyPoints"]
    # And once more: a written plan reads back as the same plan (compared as text: NaN
    # params are not equal to themselves).
    assert qgc.dumps(qgc.load(out)) == qgc.dumps(qgc.load(SAMPLE))


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("{", "not JSON"),
        ('{"fileType": "Mission"}', 'fileType must be "Plan"'),
        ('{"fileType": "Plan"}', "no mission object"),
        ('{"fileType": "Plan", "mission": {"plannedHomePosition": [1, 2]}}', "[lat, lon, alt]"),
        (
            '{"fileType": "Plan", "mission": {"plannedHomePosition": [1, 2, 3], '
            '"items": [{"type": "ComplexItem"}]}}',
            "items[0]: 'ComplexItem' items",
        ),
        (
            '{"fileType": "Plan", "mission": {"plannedHomePosition": [1, 2, 3], '
            '"items": [{"type": "SimpleItem", "params": [1, 2]}]}}',
            "params must be seven",
        ),
        (
            '{"fileType": "Plan", "mission": {"plannedHomePosition": [1, 2, 3], '
            '"items": [{"type": "SimpleItem", "frame": 3, "command": 16, '
            '"params": [0, 0, 0, 0, "north", 0, 0]}]}}',
            "expected a number or null",
        ),
    ],
)
def test_a_plan_that_cannot_be_used_is_one_clear_error(text: str, needle: str):
    with pytest.raises(qgc.PlanError) as exc:
        qgc.from_json(text)
    assert needle in str(exc.value) and "\n" not in str(exc.value)


def test_a_missing_file_names_itself(tmp_path: Path):
    with pytest.raises(qgc.PlanError, match=r"nope\.plan"):
        qgc.load(tmp_path / "nope.plan")


@pytest.fixture
def vehicle(sitl_factory: SitlFactory) -> Iterator[GcsClient]:
    sp = sitl_factory(speed=2.0)
    client = GcsClient(UdpLink(parse_endpoint(f"udpin://127.0.0.1:{sp.gcs_port}")))
    client.start()
    try:
        assert client.wait_for(lambda: client.model.connected, 60), "no vehicle"
        assert client.wait_for(lambda: client.model.has_home, 40), "no home"
        assert client.wait_for(lambda: client.model.gps_fix == "3D", 20), "no GPS"
        # Ready to arm as a ground station sees it: SYS_STATUS's pre-arm bit.
        prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        assert client.wait_for(lambda: bool(client.model.sensors_health & prearm), 20), "not ready"
        yield client
    finally:
        client.close()


def test_the_sample_plan_flies_through_its_waypoints_on_the_real_vehicle(vehicle: GcsClient):
    c = vehicle
    m = c.model
    p = qgc.load(SAMPLE)
    r = c.fly_plan(p)
    assert r.outcome is Outcome.DENIED and "arm first" in r.reason
    r = c.arm()
    assert c.wait_for(lambda: r.done, 5) and r.ok, r.summary()
    r = c.fly_plan(p)
    assert c.wait_for(lambda: r.done, 15) and r.ok, r.summary()
    assert c.wait_for(lambda: m.mode == "AUTO.MISSION", 5), m.mode
    # Each waypoint, as local north/east from home (10 m legs): the vehicle passes it.
    home = np.array([p.home_lat_deg, p.home_lon_deg])
    seen = []
    for it in p.items[1:4]:
        d_n = math.radians(it.lat_deg - home[0]) * 6_371_000.0
        d_e = math.radians(it.lon_deg - home[1]) * 6_371_000.0 * math.cos(math.radians(home[0]))
        assert m.home_ned_m is not None
        target = m.home_ned_m[:2] + np.array([d_n, d_e])
        ok = c.wait_for(lambda t=target: float(np.linalg.norm(m.pos_ned_m[:2] - t)) < 1.5, 60)
        seen.append(ok)
        assert ok, f"never within 1.5 m of waypoint {target}; at {m.pos_ned_m[:2]}"
    assert all(seen)
    assert c.wait_for(lambda: m.mode in ("AUTO.RTL", "AUTO.LAND") or not m.armed, 60), m.mode


FENCED = Path(__file__).parent / "data" / "fence_rally.plan"


def test_a_plan_with_geofence_and_rally_points_reads_and_writes_back_equal(tmp_path: Path):
    p = qgc.load(FENCED)
    zones = qgc.fence_zones(p)
    assert [type(z).__name__ for z in zones] == ["FencePolygon", "FenceCircle"]
    poly, circle = zones
    assert isinstance(poly, qgc.FencePolygon) and poly.inclusion and len(poly.vertices_deg) == 4
    assert isinstance(circle, qgc.FenceCircle) and not circle.inclusion
    assert circle.radius_m == 5.0
    assert [r.rel_alt_m for r in qgc.rally_points(p)] == [10.0, 10.0]
    # The MAVLink fence plan: one item per polygon vertex carrying the count, one circle.
    items = qgc.fence_items(zones)
    assert [it.command for it in items] == [5001] * 4 + [5004]
    assert all(it.params[0] == 4 for it in items[:4]) and items[4].params[0] == 5.0
    assert qgc.zones_from_items(items) == zones
    rally = qgc.rally_items(qgc.rally_points(p))
    assert qgc.rally_from_items(rally) == qgc.rally_points(p)
    # Sections rebuilt from the typed zones are the file's, key for key.
    original = json.loads(FENCED.read_text())
    assert qgc.geofence_json(zones) == original["geoFence"]
    assert qgc.rally_json(qgc.rally_points(p)) == original["rallyPoints"]
    out = tmp_path / "back.plan"
    qgc.save(p, out)
    back = json.loads(out.read_text())
    assert back["geoFence"] == original["geoFence"]
    assert back["rallyPoints"] == original["rallyPoints"]


@pytest.mark.parametrize(
    ("fence", "needle"),
    [
        ('{"polygons": [{"polygon": [[1, 2], [1, 3]]}]}', "3 or more"),
        ('{"circles": [{"circle": {"center": [1, 2], "radius": 0}}]}', "radius must be > 0"),
        ('{"circles": [{"circle": {"center": [91, 2], "radius": 5}}]}', "not a latitude"),
        ('{"circles": [{"radius": 5}]}', "expected {circle"),
    ],
)
def test_a_bad_geofence_is_refused_on_import(fence: str, needle: str):
    text = (
        '{"fileType": "Plan", "mission": {"plannedHomePosition": [1, 2, 3], "items": []}, '
        f'"geoFence": {fence}}}'
    )
    with pytest.raises(qgc.PlanError) as exc:
        qgc.from_json(text)
    assert needle in str(exc.value) and "\n" not in str(exc.value)


def test_the_fenced_plan_uploads_downloads_equal_flies_and_its_fence_holds(vehicle: GcsClient):
    c = vehicle
    m = c.model
    p = qgc.load(FENCED)
    r = c.upload_plan(p)
    assert c.wait_for(lambda: r.done, 30) and r.ok, r.summary()
    # What the vehicle holds, read back over the mission protocol, is the file's plan.
    r = c.download_plan()
    assert c.wait_for(lambda: r.done, 30) and r.ok, r.summary()
    got = c.vehicle_plan
    assert got is not None
    assert [(it.command, it.frame) for it in got.items] == [
        (it.command, it.frame) for it in p.items
    ]
    for a, b in zip(got.items, p.items, strict=True):
        if math.isfinite(b.lat_deg) and b.command != 20:
            assert abs(a.lat_deg - b.lat_deg) < 1e-7 and abs(a.lon_deg - b.lon_deg) < 1e-7
            assert a.rel_alt_m == pytest.approx(b.rel_alt_m)
    zones_back = qgc.fence_zones(got)
    for a, b in zip(zones_back, qgc.fence_zones(p), strict=True):
        assert type(a) is type(b) and a.inclusion == b.inclusion
    assert _close_fences(zones_back, qgc.fence_zones(p)), zones_back
    assert [(round(x.lat_deg, 7), round(x.lon_deg, 7)) for x in qgc.rally_points(got)] == [
        (x.lat_deg, x.lon_deg) for x in qgc.rally_points(p)
    ]
    # It flies: arm, fly the plan, reach the last waypoint.
    r = c.arm()
    assert c.wait_for(lambda: r.done, 5) and r.ok, r.summary()
    r = c.fly_plan(p)
    assert c.wait_for(lambda: r.done, 30) and r.ok, r.summary()
    assert c.wait_for(lambda: m.mode == "AUTO.MISSION", 5), m.mode
    assert c.wait_for(lambda: m.mission_seq >= 3, 90), m.mission_seq
    # Out through the fence's east side (about 25 m east of home): the vehicle breaches
    # and holds (GF_ACTION = 2) with PX4's message.
    assert m.home_ned_m is not None
    r = c.reposition(float(m.home_ned_m[0]), float(m.home_ned_m[1]) + 45.0)
    assert c.wait_for(lambda: r.done, 10) and r.ok, r.summary()
    assert c.wait_for(lambda: any("Geofence violated" in s.text for s in m.statustexts), 60), [
        s.text for s in m.statustexts
    ][-5:]
    assert c.wait_for(lambda: m.mode == "AUTO.LOITER", 10), m.mode
    assert float(m.pos_ned_m[1] - m.home_ned_m[1]) < 40.0  # stopped short of the point


def _close_fences(a: list[qgc.FenceZone], b: list[qgc.FenceZone]) -> bool:
    """Equal to the 1e-7 degree (1 cm) the MAVLink fence items carry."""
    for za, zb in zip(a, b, strict=True):
        if isinstance(za, qgc.FencePolygon) and isinstance(zb, qgc.FencePolygon):
            pa, pb = np.array(za.vertices_deg), np.array(zb.vertices_deg)
            if pa.shape != pb.shape or np.max(np.abs(pa - pb)) > 1.5e-7:
                return False
        elif isinstance(za, qgc.FenceCircle) and isinstance(zb, qgc.FenceCircle):
            if abs(za.lat_deg - zb.lat_deg) > 1.5e-7 or za.radius_m != zb.radius_m:
                return False
        else:
            return False
    return True
