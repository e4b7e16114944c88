"""Click to fly: a click on the ground plane becomes a confirmed DO_REPOSITION at the
current altitude. Geometry by its properties, the page with a stand-in browser and a
fake link, and the real vehicle flying to the point."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.client import GcsClient, local_to_global
from gcs.commands import Outcome
from gcs.link import UdpLink, parse_endpoint
from gcs.view import ground_point
from mavcommon.dialect import mavlink2 as mavlink
from tests.conftest import SitlFactory
from tests.test_gcs_feedback import Vehicle, page  # noqa: F401  (the fixture)
from tests.test_gcs_viser_ws import BrowserStandIn

PORT_OFFSET_BASE = 23500
HOME = (47.397742, 8.545594)


def _haversine_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * 6_371_000.0 * math.asin(math.sqrt(a))


@settings(max_examples=100, deadline=None)
@given(st.floats(-300, 300), st.floats(-300, 300))
def test_a_local_point_maps_to_the_lat_lon_that_far_from_home(n: float, e: float):
    home_ned = np.array([2.0, -3.0, 0.0])
    lat, lon = local_to_global(np.array([n, e, 0.0]), home_ned, *HOME)
    want = math.hypot(n - 2.0, e + 3.0)
    assert _haversine_m(*HOME, lat, lon) == pytest.approx(want, abs=0.02 + 1e-4 * want)
    assert (lat >= HOME[0]) == (n >= 2.0) and (lon >= HOME[1]) == (e >= -3.0)


def test_a_clicks_ray_meets_the_ground_or_nothing():
    assert ground_point((0.0, 0.0, 10.0), (0.6, 0.0, -0.8)) == pytest.approx((7.5, 0.0))
    assert ground_point((1.0, 2.0, 5.0), (0.0, 0.0, -1.0)) == pytest.approx((1.0, 2.0))
    assert ground_point((0.0, 0.0, 10.0), (1.0, 0.0, 0.2)) is None  # the sky
    assert ground_point(None, None) is None


def _home(v: Vehicle) -> None:
    v.link.inject(
        mavlink.MAVLink_home_position_message(
            round(HOME[0] * 1e7), round(HOME[1] * 1e7), 488000, 0.0, 0.0, 0.0, [1, 0, 0, 0],
            0, 0, 0,
        )
    )  # fmt: skip
    v.run(0.05)


def test_reposition_is_a_command_int_at_the_current_altitude(page):  # noqa: F811
    c, link, _view, v = page
    _home(v)
    v.state(armed=False, landed=1)
    r = c.reposition(10.0, 5.0)
    assert r.outcome is Outcome.DENIED and "take off" in r.reason
    v.state(armed=True, landed=2, alt_m=5.0)
    link.clear_sent()
    r = c.reposition(10.0, 5.0)
    v.run(0.1)
    (cmd,) = link.sent_of_type("COMMAND_INT")
    assert cmd.command == mavlink.MAV_CMD_DO_REPOSITION and cmd.frame == mavlink.MAV_FRAME_GLOBAL
    lat, lon = local_to_global(np.array([10.0, 5.0, 0.0]), np.zeros(3), *HOME)
    assert (cmd.x, cmd.y) == (round(lat * 1e7), round(lon * 1e7))
    assert math.isnan(cmd.z) and cmd.param2 == mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    link.inject(mavlink.MAVLink_command_ack_message(cmd.command, mavlink.MAV_RESULT_ACCEPTED))
    v.run(0.05)
    assert r.ok


def test_a_click_asks_first_and_cancel_sends_nothing(page):  # noqa: F811
    c, link, view, v = page
    _home(v)
    v.state(armed=True, landed=2, alt_m=5.0)
    browser = BrowserStandIn(view.port)
    try:
        deadline = time.monotonic() + 20
        while not view.server.get_clients() and time.monotonic() < deadline:
            time.sleep(0.05)
        (client,) = view.server.get_clients().values()
        # The checkbox arms and disarms the ground click (off by default).
        assert not view.fly.click_to_fly.value
        view.fly.click_to_fly.value = True
        view.fly.click_to_fly.value = False
        link.clear_sent()
        view.confirm_fly_to(client, c, (5.0, 10.0))
        assert view.fly_to_dialog is not None
        cancel, fly = view.fly_to_dialog
        cancel.value = True
        time.sleep(0.3)
        assert not link.sent_of_type("COMMAND_INT")
        view.confirm_fly_to(client, c, (5.0, 10.0))
        _cancel, fly = view.fly_to_dialog
        fly.value = True
        deadline = time.monotonic() + 5
        while not link.sent_of_type("COMMAND_INT") and time.monotonic() < deadline:
            time.sleep(0.05)
        (cmd,) = link.sent_of_type("COMMAND_INT")
        lat, lon = local_to_global(np.array([10.0, 5.0, 0.0]), np.zeros(3), *HOME)
        assert (cmd.x, cmd.y) == (round(lat * 1e7), round(lon * 1e7))
        assert "fly to 10.0 m N, 5.0 m E" in view.answer.markdown.content
    finally:
        browser.close()


@pytest.fixture
def vehicle(sitl_factory: SitlFactory) -> Iterator[GcsClient]:
    sp = sitl_factory(speed=2.0, params={"MIS_TAKEOFF_ALT": 3.0})
    client = GcsClient(UdpLink(parse_endpoint(f"udpin://127.0.0.1:{sp.gcs_port}")))
    client.start()
    try:
        assert client.wait_for(lambda: client.model.connected, 60), "no vehicle"
        assert client.wait_for(lambda: client.model.has_home, 40), "no home"
        # Ready to arm as a ground station sees it: SYS_STATUS's pre-arm bit.
        prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        assert client.wait_for(lambda: bool(client.model.sensors_health & prearm), 20), "not ready"
        yield client
    finally:
        client.close()


def test_the_real_vehicle_flies_to_the_clicked_point_and_keeps_its_altitude(vehicle: GcsClient):
    c = vehicle
    m = c.model
    for step in (c.arm, lambda: c.takeoff(3.0)):
        r = step()
        assert c.wait_for(lambda r=r: r.done, 5) and r.ok, r.summary()
    assert c.wait_for(lambda: m.rel_alt_m > 2.6 and m.mode == "AUTO.LOITER", 40)
    alt0 = m.rel_alt_m
    target = m.pos_ned_m[:2] + np.array([8.0, -4.0])
    r = c.reposition(float(target[0]), float(target[1]))
    assert c.wait_for(lambda: r.done, 5) and r.ok, r.summary()
    assert c.wait_for(lambda: float(np.linalg.norm(m.pos_ned_m[:2] - target)) < 0.5, 40), (
        f"at {m.pos_ned_m[:2]}, not {target}"
    )
    assert abs(m.rel_alt_m - alt0) < 0.5
