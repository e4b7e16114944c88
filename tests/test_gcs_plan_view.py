"""The Plan tab: a mission, geofence and rally points drawn by clicking the ground, moved
by dragging, altitudes per item; exported as a .plan; on the real vehicle uploaded,
downloaded, drawn with its current item, and flown.

The browser's side is the stand-in of ``test_gcs_viser_ws`` speaking viser's WebSocket
protocol: clicks are ``ScenePointerMessage`` rays, drags ``TransformControlsUpdateMessage``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from gcs import plan as qgc
from gcs.client import GcsClient
from gcs.instruments import read
from gcs.link import UdpLink, parse_endpoint
from gcs.plan_draft import DraftError, Home, PlanDraft
from gcs.view import GcsView
from gcs.view.plan import ClickAction
from mavcommon.dialect import mavlink2 as mavlink
from tests.conftest import SitlFactory
from tests.test_gcs_feedback import page  # noqa: F401  (the fixture)
from tests.test_gcs_viser_ws import BrowserStandIn

PORT_OFFSET_BASE = 24100
HOME = (47.397742, 8.545594)


def _until(pred: Callable[[], bool], timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


def _haversine_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * 6_371_000.0 * math.asin(math.sqrt(a))


def click(browser: BrowserStandIn, north_m: float, east_m: float) -> None:
    """A click whose ray comes down slanted onto the ground at (north, east)."""
    origin = (east_m - 6.0, north_m - 8.0, 20.0)
    browser._send(
        {
            "type": "ScenePointerMessage",
            "event_type": "click",
            "ray_origin": origin,
            "ray_direction": tuple(float(x) for x in np.array([6.0, 8.0, -20.0]) / math.sqrt(500)),
            "screen_pos": ((0.5, 0.5),),
            "modifier": None,
        }
    )


def drag(browser: BrowserStandIn, name: str, enu: tuple[float, float, float]) -> None:
    browser._send(
        {
            "type": "TransformControlsUpdateMessage",
            "name": name,
            "wxyz": (1.0, 0.0, 0.0, 0.0),
            "position": enu,
        }
    )


def test_draft_edits_refuse_what_cannot_fly():
    d = PlanDraft()
    home = Home((0.0, 0.0, 0.0), *HOME, 488.0)
    with pytest.raises(DraftError, match="no waypoints"):
        d.to_plan(home)
    with pytest.raises(DraftError, match="altitude"):
        d.add_waypoint(1.0, 2.0, 0.0)
    with pytest.raises(DraftError, match="finite"):
        d.add_waypoint(math.nan, 2.0, 5.0)
    d.add_fence_vertex(0.0, 0.0)
    d.add_fence_vertex(1.0, 0.0)
    with pytest.raises(DraftError, match="3 or more"):
        d.close_fence()
    with pytest.raises(DraftError, match="no waypoint 3"):
        d.set_altitude(2, 5.0)


def test_a_draft_goes_to_a_plan_about_home_and_back():
    home = Home((2.0, -3.0, -0.5), *HOME, 488.0)
    d = PlanDraft()
    for n, e, alt in [(10.0, 0.0, 5.0), (10.0, 10.0, 6.0), (0.0, 10.0, 7.0)]:
        d.add_waypoint(n, e, alt)
    for n, e in [(-20.0, -20.0), (30.0, -20.0), (30.0, 30.0), (-20.0, 30.0)]:
        d.add_fence_vertex(n, e)
    d.close_fence(inclusion=True)
    d.add_fence_circle(5.0, 5.0, 2.0, inclusion=False)
    d.add_rally_point(-5.0, 5.0, 10.0)
    p = d.to_plan(home)
    assert [it.command for it in p.items] == [22, 16, 16, 16, 20]
    assert p.items[0].rel_alt_m == 5.0  # takes off to the first waypoint's altitude
    wp = p.items[2]
    want = math.hypot(10.0 - 2.0, 10.0 + 3.0)  # from home, not from the local origin
    assert _haversine_m(*HOME, wp.lat_deg, wp.lon_deg) == pytest.approx(want, abs=0.01)
    assert wp.rel_alt_m == 6.0
    doc = json.loads(qgc.dumps(p))
    assert len(doc["geoFence"]["polygons"][0]["polygon"]) == 4
    assert doc["geoFence"]["circles"][0]["inclusion"] is False
    assert len(doc["rallyPoints"]["points"]) == 1
    back = PlanDraft.from_plan(qgc.from_json(qgc.dumps(p)), home)
    assert np.allclose(back.waypoints, d.waypoints, atol=1e-6)
    assert np.allclose(back.rally, d.rally, atol=1e-6)
    assert back.zones[0].vertices_ne_m is not None
    assert np.allclose(back.zones[0].vertices_ne_m, d.zones[0].vertices_ne_m or [], atol=1e-6)


def _home(link, v) -> None:
    link.inject(
        mavlink.MAVLink_home_position_message(
            round(HOME[0] * 1e7), round(HOME[1] * 1e7), 488000, 0.0, 0.0, 0.0, [1, 0, 0, 0],
            0, 0, 0,
        )
    )  # fmt: skip
    v.run(0.05)


def test_clicks_build_the_draft_a_drag_moves_a_waypoint_and_altitude_is_per_item(page):  # noqa: F811
    _c, link, view, v = page
    _home(link, v)
    v.state(armed=False, landed=1)
    view.refresh()
    browser = BrowserStandIn(view.port)
    try:
        assert _until(lambda: len(view.server.get_clients()) == 1)
        panel = view.plan
        browser.set(panel.clicks, ClickAction.WAYPOINT.value)
        assert _until(lambda: panel.clicks.value == ClickAction.WAYPOINT.value)
        for n, e in [(10.0, 0.0), (10.0, 10.0), (0.0, 10.0)]:
            click(browser, n, e)
        assert _until(lambda: len(panel.draft.waypoints) == 3), panel.draft.waypoints
        assert np.allclose([w[:2] for w in panel.draft.waypoints], [[10, 0], [10, 10], [0, 10]])
        view.refresh()
        assert panel.item.options == ("1", "2", "3")
        # Drag the second waypoint's gizmo (viser's world is east, north, up).
        drag(browser, "/plan/draft/wp1", (12.0, 11.0, 5.0))
        assert _until(lambda: panel.draft.waypoints[1][:2] == [11.0, 12.0]), panel.draft.waypoints
        browser.set(panel.item, "2")
        assert _until(lambda: panel.item.value == "2")
        browser.set(panel.item_alt, 7.5)
        assert _until(lambda: panel.draft.waypoints[1][2] == 7.5), (
            panel.draft.waypoints,
            view.answer.markdown.content,
            panel.item.value,
            panel.item_alt.value,
        )
        assert [w[2] for w in panel.draft.waypoints] == [5.0, 7.5, 5.0]
        # A fence polygon by four clicks and Close, and a rally point.
        browser.set(panel.clicks, ClickAction.FENCE_VERTEX.value)
        assert _until(lambda: panel.clicks.value == ClickAction.FENCE_VERTEX.value)
        for n, e in [(-20.0, -20.0), (30.0, -20.0), (30.0, 30.0), (-20.0, 30.0)]:
            click(browser, n, e)
        assert _until(lambda: len(panel.draft.open_fence_ne_m) == 4)
        browser.press(panel.btn_close_fence)
        assert _until(lambda: len(panel.draft.zones) == 1)
        browser.set(panel.clicks, ClickAction.RALLY.value)
        assert _until(lambda: panel.clicks.value == ClickAction.RALLY.value)
        click(browser, -5.0, 5.0)
        assert _until(lambda: len(panel.draft.rally) == 1)
        view.refresh()
        assert "3 waypoints, 1 fence zones" in panel.summary.content
        doc = json.loads(panel.export_text())
        items = doc["mission"]["items"]
        assert [it["command"] for it in items] == [22, 16, 16, 16, 20]
        lat, lon, alt = items[2]["params"][4:]
        assert _haversine_m(*HOME, lat, lon) == pytest.approx(math.hypot(11, 12), abs=0.01)
        assert alt == 7.5
        assert len(doc["geoFence"]["polygons"][0]["polygon"]) == 4
        # Ticking click-to-fly takes the clicks from the plan (one use at a time).
        browser.set(view.fly.click_to_fly, True)
        assert _until(lambda: panel.clicks.value == ClickAction.OFF.value)
        # Upload sends the fence first (four vertices), as QGroundControl does.
        link.clear_sent()
        browser.press(panel.btn_upload)
        assert _until(lambda: bool(link.sent_of_type("MISSION_COUNT")))
        (count,) = link.sent_of_type("MISSION_COUNT")
        assert (count.mission_type, count.count) == (mavlink.MAV_MISSION_TYPE_FENCE, 4)
    finally:
        browser.close()


def _held(c: GcsClient) -> qgc.Plan | None:
    return c.vehicle_plan  # read after the download, which the client thread finished


@pytest.fixture
def live(sitl_factory: SitlFactory) -> Iterator[tuple[GcsClient, GcsView, BrowserStandIn]]:
    sp = sitl_factory(speed=2.0)
    client = GcsClient(UdpLink(parse_endpoint(f"udpin://127.0.0.1:{sp.gcs_port}")))
    client.start()
    view = GcsView(client, host="127.0.0.1", port=0)
    view.start()
    browser = None
    try:
        assert client.wait_for(lambda: client.model.connected, 60), "no vehicle"
        assert client.wait_for(lambda: client.model.has_home, 40), "no home"
        assert client.wait_for(lambda: client.model.gps_fix == "3D", 20), "no GPS"
        browser = BrowserStandIn(view.port)
        assert _until(lambda: len(view.server.get_clients()) == 1, 20)
        yield client, view, browser
    finally:
        if browser is not None:
            browser.close()
        view.close()
        client.close()


def test_a_mission_clicked_on_the_page_uploads_downloads_and_flies(live):
    c, view, browser = live
    m = c.model
    panel = view.plan
    assert m.home_ned_m is not None
    hn, he = float(m.home_ned_m[0]), float(m.home_ned_m[1])
    browser.set(panel.clicks, ClickAction.WAYPOINT.value)
    assert _until(lambda: panel.clicks.value == ClickAction.WAYPOINT.value)
    legs = [(hn + 8.0, he), (hn + 8.0, he + 8.0), (hn, he + 8.0)]
    for n, e in legs:
        click(browser, n, e)
    assert _until(lambda: len(panel.draft.waypoints) == 3)
    browser.press(panel.btn_upload)
    assert c.wait_for(lambda: c.vehicle_plan is not None, 30), [r.summary() for r in c.requests]
    c.vehicle_plan = None
    browser.press(panel.btn_download)
    assert c.wait_for(lambda: c.vehicle_plan is not None, 30), [r.summary() for r in c.requests]
    got = _held(c)
    assert got is not None and [it.command for it in got.items] == [22, 16, 16, 16, 20]
    # As an operator waits for "Ready to fly": the navigation filter converges first.
    assert c.wait_for(lambda: read(c.model).ready, 30), read(c.model).readiness
    r = c.arm()
    assert c.wait_for(lambda: r.done, 5) and r.ok, r.summary()
    browser.press(panel.btn_fly)
    assert c.wait_for(lambda: m.mode == "AUTO.MISSION", 30), (m.mode, c.requests[-1].summary())
    for k, (n, e) in enumerate(legs):
        ok = c.wait_for(lambda n=n, e=e: float(np.linalg.norm(m.pos_ned_m[:2] - (n, e))) < 1.5, 60)
        assert ok, f"never near waypoint {k + 1} at {(n, e)}; at {m.pos_ned_m[:2]}"
        # The current item is highlighted where the vehicle's plan has it.
        seq = m.mission_seq
        assert _until(lambda: panel.current_item_position_enu is not None, 5)
        pos = panel.current_item_position_enu
        assert pos is not None and seq >= 1
    assert c.wait_for(lambda: m.mode in ("AUTO.RTL", "AUTO.LAND") or not m.armed, 60), m.mode
