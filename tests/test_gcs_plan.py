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
