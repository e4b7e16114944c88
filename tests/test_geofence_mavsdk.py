"""Geofence and rally points with the real MAVSDK client: MAVSDK's geofence plugin and
MissionRaw's rally upload, PX4's GF_* parameters, and what the vehicle did on a breach.

One ``sitl run`` at x4 for the module (offsets 24600-24699); every test ends landed.
"""

from __future__ import annotations

import asyncio
import math

import pytest
from conftest import SitlProcess
from mavsdk.asyncio.plugins.geofence import (
    Circle,
    FenceType,
    GeofenceAsync,
    GeofenceData,
    Point,
    Polygon,
)
from mavsdk.asyncio.plugins.mission_raw import MissionItem as RawItem
from mavsdk.asyncio.plugins.telemetry import FlightMode
from parity_support import (
    Drone,
    StatusTexts,
    call,
    connected,
    disarmed,
    latlon,
    mode_is,
    ned,
    run,
    sample_for,
    shared_sitl,
    sim_sleep,
    takeoff,
    until,
)

from mavcommon.dialect import mavlink2 as mav

PORT_OFFSET_BASE = 24600
pytestmark = pytest.mark.system
SPEED = 4.0

shared = shared_sitl(PORT_OFFSET_BASE, SPEED)


def _point(north_m: float, east_m: float) -> Point:
    return Point(*latlon(north_m, east_m))


def _square(half_m: float, fence_type: FenceType) -> Polygon:
    corners = [(-half_m, -half_m), (half_m, -half_m), (half_m, half_m), (-half_m, half_m)]
    return Polygon([_point(n, e) for n, e in corners], fence_type)


async def _goto(d: Drone, north_m: float, east_m: float, up_m: float) -> None:
    home = await d.telemetry.home()
    lat, lon = latlon(north_m, east_m)
    await call(d.action.goto_location(lat, lon, home.absolute_altitude_m + up_m, 0.0))


async def _held(d: Drone) -> tuple[float, float, float]:
    """Where the vehicle holds: the first 2 s window in which it stays within 0.5 m."""
    for _ in range(10):
        held = [p for p, _ in await sample_for(d, 2.0, lambda: ned(d))]
        if held and max(math.dist(p, held[0]) for p in held) < 0.5:
            return held[-1]
    raise AssertionError("the vehicle did not settle into a hold within 20 s")


@pytest.mark.timeout(150)
def test_mavsdk_geofence_upload_is_enforced_with_hold_at_the_boundary(shared: SitlProcess):
    async def scenario() -> None:
        async with connected(shared, SPEED) as d:
            fence = GeofenceAsync(d.system)
            texts = StatusTexts(d)
            try:
                # A 30 m square to stay in, a 4 m circle inside it to stay out of.
                keep_out = Circle(_point(-8.0, 0.0), 4.0, FenceType.EXCLUSION)
                data = GeofenceData([_square(15.0, FenceType.INCLUSION)], [keep_out])
                await call(fence.upload_geofence(data))
                got = await call(d.mission_raw.download_geofence())
                vertex = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
                circle = mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
                assert [i.command for i in got] == [vertex] * 4 + [circle]
                assert got[4].param1 == pytest.approx(4.0)
                assert await call(d.param.get_param_int("GF_ACTION")) == 2  # PX4: hold
                await takeoff(d, 4.0)
                # Inside the fence nothing happens.
                await _goto(d, 8.0, 8.0, 4.0)
                await sim_sleep(d, 6.0)
                assert await mode_is(d, FlightMode.HOLD)
                assert "Geofence violated" not in texts.seen
                # Out through the north edge (15 m): the breach holds it just outside.
                await _goto(d, 40.0, 8.0, 4.0)

                async def breached() -> bool:
                    return "Geofence violated" in texts.seen

                await until(d, breached, 30.0, "Geofence violated")
                n, e, _ = await _held(d)
                assert await mode_is(d, FlightMode.HOLD)
                assert 14.0 < n < 19.0, (n, e)  # held at the edge, not at the 40 m target
                # Back inside, then into the exclusion circle: a second breach acts again.
                await _goto(d, 0.0, 0.0, 4.0)
                await sim_sleep(d, 10.0)
                texts.seen.clear()
                await _goto(d, -12.0, 0.0, 4.0)
                await until(d, breached, 30.0, "Geofence violated in the exclusion circle")
                n, e, _ = await _held(d)
                assert math.hypot(n + 8.0, e) < 5.5 and n > -12.0 + 1.0, (n, e)
                await call(fence.clear_geofence())
                assert await call(d.mission_raw.download_geofence()) == []
            finally:
                await texts.stop()
                fence.destroy()
            await _goto(d, 0.0, 0.0, 4.0)  # the next test's home, where it arms again
            await _held(d)
            await call(d.action.land())
            await until(d, lambda: disarmed(d), 40.0, "landed")

    run(scenario(), 140.0)


@pytest.mark.timeout(150)
def test_max_horizontal_distance_with_return_action_returns(shared: SitlProcess):
    async def scenario() -> None:
        async with connected(shared, SPEED) as d:
            texts = StatusTexts(d)
            try:
                await call(d.param.set_param_int("GF_ACTION", 3))
                await call(d.param.set_param_float("GF_MAX_HOR_DIST", 12.0))
                await takeoff(d, 4.0)
                (n0, e0, _), _ = await ned(d)  # home: where it armed
                await _goto(d, 30.0, e0, 4.0)

                farthest_m = 0.0

                async def returning() -> bool:
                    # The farthest point on the way out, sampled while waiting: by the time
                    # a client sees the mode the vehicle may already have turned back.
                    nonlocal farthest_m
                    (n, _, _), _ = await ned(d)
                    farthest_m = max(farthest_m, n - n0)
                    return await mode_is(d, FlightMode.RETURN_TO_LAUNCH)

                await until(d, returning, 30.0, "RTL on the distance breach")
                assert any(t.startswith("Maximum distance from home reached (12.0")
                           for t in texts.seen), texts.seen  # fmt: skip
                await asyncio.sleep(0.5)  # past the turn: the farthest point is behind
                (n, _, _), _ = await ned(d)
                farthest_m = max(farthest_m, n - n0)
                assert 12.0 < farthest_m < 16.0, (farthest_m, n, n0)
                await until(d, lambda: disarmed(d), 80.0, "home and landed")
                (n, e, _), _ = await ned(d)
                assert math.hypot(n - n0, e - e0) < 1.0, (n, e)
            finally:
                await texts.stop()
                await call(d.param.set_param_float("GF_MAX_HOR_DIST", 0.0))
                await call(d.param.set_param_int("GF_ACTION", 2))

    run(scenario(), 140.0)


def _rally(seq: int, north_m: float, east_m: float) -> RawItem:
    lat, lon = latlon(north_m, east_m)
    return RawItem(seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_NAV_RALLY_POINT, 0, 1,
                   0.0, 0.0, 0.0, 0.0, round(lat * 1e7), round(lon * 1e7), 0.0,
                   mav.MAV_MISSION_TYPE_RALLY)  # fmt: skip


@pytest.mark.timeout(150)
def test_rtl_goes_to_the_nearest_rally_point_when_it_is_nearer_than_home(shared: SitlProcess):
    async def scenario() -> None:
        async with connected(shared, SPEED) as d:
            rally = [_rally(0, 24.0, 0.0), _rally(1, -30.0, 0.0)]
            await call(d.mission_raw.upload_rally_points(rally))
            got = await call(d.mission_raw.download_rallypoints())
            assert [(i.x, i.y) for i in got] == [(i.x, i.y) for i in rally]
            await takeoff(d, 4.0)
            await _goto(d, 18.0, 4.0, 4.0)
            await _held(d)
            await call(d.action.return_to_launch())
            await until(d, lambda: disarmed(d), 80.0, "landed by the return")
            (n, e, dn), _ = await ned(d)
            assert math.hypot(n - 24.0, e) < 1.0 and abs(dn) < 0.3, (n, e, dn)

    run(scenario(), 140.0)
