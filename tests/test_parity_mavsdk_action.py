"""PX4 parity, MAVSDK Action plugin: the calls of the upstream takeoff_and_land, goto,
do_orbit and kill examples, each checked by what the vehicle then did.

One ``sitl run`` at x4 serves the tests that end landed and disarmed; the kill test falls
out of the sky and gets its own. Offsets 24000-24099.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import time
from typing import Any

import pytest
from conftest import SitlFactory, SitlProcess
from mavsdk.asyncio.plugins.action import ActionError, ActionResult, OrbitYawBehavior
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState
from parity_support import (
    Drone,
    StatusTexts,
    call,
    connected,
    disarmed,
    land_and_disarm,
    latlon,
    mode_is,
    ned,
    ready,
    run,
    sample_for,
    shared_sitl,
    sim_sleep,
    takeoff,
    until,
)
from pymavlink import mavutil

from mavcommon.dialect import mavlink2 as mav

PORT_OFFSET_BASE = 24000
pytestmark = pytest.mark.system
SPEED = 4.0

shared = shared_sitl(PORT_OFFSET_BASE, SPEED)


async def _heading_deg(d: Drone) -> float:
    return (await d.telemetry.attitude_euler()).yaw_deg


def _angle_diff_deg(a: float, b: float) -> float:
    return (a - b + 180.0) % 360.0 - 180.0


@pytest.mark.timeout(120)
def test_takeoff_and_land_example_climbs_to_the_takeoff_altitude_and_lands(shared: SitlProcess):
    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            # The v4 example reads both altitudes first: PX4's defaults.
            assert await call(d.action.get_takeoff_altitude()) == pytest.approx(2.5)
            assert await call(d.action.get_return_to_launch_altitude()) == pytest.approx(30.0)
            assert not await d.telemetry.in_air()
            assert await d.telemetry.landed_state() == LandedState.ON_GROUND
            await takeoff(d, 4.0)
            assert await d.telemetry.in_air()

            async def in_air_state() -> bool:
                return await d.telemetry.landed_state() == LandedState.IN_AIR

            # EXTENDED_SYS_STATE comes at 5 Hz simulated; the hold shows in a heartbeat at once.
            await until(d, in_air_state, 1.0, "landed state IN_AIR after the take-off")
            assert await call(d.param.get_param_float("MIS_TAKEOFF_ALT")) == pytest.approx(4.0)
            alts = [p.relative_altitude_m for p in await sample_for(d, 2.0, d.telemetry.position)]
            assert max(abs(a - 4.0) for a in alts) < 0.5, alts
            await call(d.action.land())
            states: set[LandedState] = set()

            async def down() -> bool:
                states.add(await d.telemetry.landed_state())
                return await disarmed(d)

            await until(d, down, 40.0, "landed and disarmed")
            assert LandedState.LANDING in states, states
            assert await d.telemetry.landed_state() == LandedState.ON_GROUND
            (n, e, dn), _ = await ned(d)
            assert math.hypot(n, e) < 0.5 and abs(dn) < 0.3  # straight down at home

    run(scenario(), 110.0)


@pytest.mark.timeout(150)
def test_goto_hold_and_rtl_at_the_set_return_altitude(shared: SitlProcess):
    async def scenario() -> None:
        async with connected(shared, SPEED) as d:
            await takeoff(d, 3.0)
            home = await d.telemetry.home()
            # goto.py: a global target, AMSL altitude, a heading.
            lat, lon = latlon(12.0, 6.0)
            await call(d.action.goto_location(lat, lon, home.absolute_altitude_m + 5.0, 90.0))

            async def arrived() -> bool:
                (n, e, dn), v = await ned(d)
                return math.dist((n, e, -dn), (12.0, 6.0, 5.0)) < 0.5 and math.hypot(*v) < 0.3

            await until(d, arrived, 40.0, "goto target reached")
            assert abs(_angle_diff_deg(await _heading_deg(d), 90.0)) < 5.0
            assert await mode_is(d, FlightMode.HOLD)

            # set_return_to_launch_altitude writes RTL_RETURN_ALT; the return climbs to it.
            await call(d.action.set_return_to_launch_altitude(9.0))
            assert await call(d.action.get_return_to_launch_altitude()) == pytest.approx(9.0)
            assert await call(d.param.get_param_float("RTL_RETURN_ALT")) == pytest.approx(9.0)
            await call(d.action.return_to_launch())
            await until(d, lambda: mode_is(d, FlightMode.RETURN_TO_LAUNCH), 3.0, "RTL mode")

            async def heading_home() -> bool:
                (n, e, _), v = await ned(d)
                return -(v[0] * n + v[1] * e) / max(math.hypot(n, e), 1e-3) > 1.0

            await until(d, heading_home, 30.0, "returning home at more than 1 m/s")
            # hold() interrupts the return (in PX4 it would not stop a goto: that is HOLD).
            await call(d.action.hold())
            await until(d, lambda: mode_is(d, FlightMode.HOLD), 3.0, "HOLD mode")
            await sim_sleep(d, 4.0)
            (n0, e0, d0), _ = await ned(d)
            held = await sample_for(d, 2.0, lambda: ned(d))
            assert max(math.dist(p, (n0, e0, d0)) for p, _ in held) < 0.3
            assert math.hypot(n0, e0) > 3.0 and -d0 > 4.0, (n0, e0, d0)  # stopped on the way

            await call(d.action.return_to_launch())
            top = [0.0]

            async def home_and_disarmed() -> bool:
                top[0] = max(top[0], (await d.telemetry.position()).relative_altitude_m)
                return await disarmed(d)

            await until(d, home_and_disarmed, 80.0, "RTL landed and disarmed")
            assert top[0] > 8.5, top[0]
            (n, e, dn), _ = await ned(d)
            assert math.hypot(n, e) < 1.0 and abs(dn) < 0.3

    run(scenario(), 140.0)


@pytest.mark.timeout(120)
def test_land_or_rtl_while_disarmed_is_accepted_said_and_never_leaves_it_unarmable(
    shared: SitlProcess,
):
    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            texts = StatusTexts(d)
            heights: list[float] = []

            async def mode_on_ground(mode: FlightMode) -> bool:
                heights.append(-(await ned(d))[0][2])
                return await mode_is(d, mode)

            try:
                # LAND while disarmed: accepted as PX4, and the vehicle says arming needs a
                # mode change; the refused arm says so again.
                await call(d.action.land())
                await until(d, lambda: mode_on_ground(FlightMode.LAND), 3.0, "LAND mode")
                with pytest.raises(ActionError) as err:
                    await call(d.action.arm())
                assert err.value.result == ActionResult.COMMAND_DENIED
                assert not await d.telemetry.armed()
                # Any other mode makes it armable again: it flies.
                await call(d.action.hold())
                await until(d, lambda: mode_on_ground(FlightMode.HOLD), 3.0, "HOLD mode")
                await takeoff(d, 3.0)
                await land_and_disarm(d)
                # RTL while disarmed: MAVSDK's arm() switches PX4 to HOLD first and arms.
                await call(d.action.return_to_launch())
                await until(d, lambda: mode_on_ground(FlightMode.RETURN_TO_LAUNCH), 3.0, "RTL")
                await call(d.action.arm())
                assert await d.telemetry.armed()
                await until(d, lambda: mode_on_ground(FlightMode.HOLD), 3.0, "HOLD after arm")
                await call(d.action.disarm())
                await until(d, lambda: disarmed(d), 3.0, "disarmed")
            finally:
                await texts.stop()
            assert any("switch mode to arm" in t for t in texts.seen), texts.seen
            assert any("Arming denied" in t and "LAND" in t for t in texts.seen), texts.seen
            assert max(heights) < 0.2, max(heights)  # never moved for LAND or RTL on the ground

    run(scenario(), 110.0)


@pytest.mark.timeout(120)
def test_kill_stops_the_motors_in_flight(sitl_factory: SitlFactory):
    sp = sitl_factory(speed=SPEED)

    async def scenario() -> None:
        async with connected(sp, SPEED) as d:
            await takeoff(d, 3.0)
            await call(d.action.kill())
            await until(d, lambda: disarmed(d), 1.0, "disarmed by kill")
            # Unpowered: it falls, faster than any commanded descent.
            await until(d, lambda: _falling(d), 1.0, "falling at more than 2 m/s")

            async def on_ground() -> bool:
                return (await d.telemetry.position()).relative_altitude_m < 0.3

            await until(d, on_ground, 5.0, "on the ground")
            assert not await d.telemetry.armed()

    run(scenario(), 110.0)


async def _falling(d: Drone) -> bool:
    _, v = await ned(d)
    return v[2] > 2.0


@pytest.mark.timeout(120)
def test_do_orbit_circles_the_centre_at_the_radius(sitl_factory: SitlFactory):
    sp = sitl_factory(speed=SPEED)

    async def scenario() -> None:
        async with connected(sp, SPEED) as d:
            await takeoff(d, 5.0)
            home = await d.telemetry.home()
            lat, lon = latlon(10.0, 0.0)
            # do_orbit.py: radius 10 m, 2 m/s, facing the centre, around a point.
            await call(d.action.do_orbit(10.0, 2.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                                         lat, lon, home.absolute_altitude_m + 5.0))  # fmt: skip
            await sim_sleep(d, 10.0)
            track = await sample_for(d, 10.0, lambda: ned(d))
            radii = [math.hypot(p[0] - 10.0, p[1]) for p, _ in track]
            assert all(abs(r - 10.0) < 1.0 for r in radii), radii
            bearings = [math.atan2(p[1], p[0] - 10.0) for p, _ in track]
            swept = abs(sum(_angle_diff_deg(math.degrees(b), math.degrees(a))
                            for a, b in itertools.pairwise(bearings)))  # fmt: skip
            assert swept > 90.0, swept  # 20 m travelled on a 10 m circle is ~115 deg
            # Positive radius: clockwise seen from above, so the bearing from the centre grows.
            assert _angle_diff_deg(math.degrees(bearings[-1]), math.degrees(bearings[0])) > 0
            # HOLD_FRONT_TO_CIRCLE_CENTER: the nose points at the centre all the way round.
            (n, e, _), _ = await ned(d)
            to_centre_deg = math.degrees(math.atan2(-e, 10.0 - n))
            assert abs(_angle_diff_deg(await _heading_deg(d), to_centre_deg)) < 10.0
            speeds = [math.hypot(v[0], v[1]) for _, v in track]
            assert abs(sum(speeds) / len(speeds) - 2.0) < 0.3, speeds
            # ORBIT_EXECUTION_STATUS on the ground-station link: the orbit as flown.
            status = await asyncio.to_thread(_orbit_status, sp, 10.0)
            assert status is not None, "no ORBIT_EXECUTION_STATUS while orbiting"
            assert status.radius == pytest.approx(10.0)
            assert (status.x * 1e-7, status.y * 1e-7) == pytest.approx((lat, lon), abs=2e-6)
            assert status.z == pytest.approx(home.absolute_altitude_m + 5.0, abs=0.5)
            await land_and_disarm(d)
            assert await asyncio.to_thread(_orbit_status, sp, 2.0) is None  # only while orbiting

    run(scenario(), 110.0)


@pytest.mark.timeout(120)
def test_do_orbit_counter_clockwise_from_off_the_circle_tangent_heading(sitl_factory: SitlFactory):
    sp = sitl_factory(speed=SPEED)

    async def scenario() -> None:
        async with connected(sp, SPEED) as d:
            await takeoff(d, 4.0)
            home = await d.telemetry.home()
            lat, lon = latlon(0.0, 20.0)
            # Negative radius: counter-clockwise. 3 m/s on 6 m would need 1.5 m/s^2; fine.
            # The vehicle is 14 m off the circle: it flies there first, then circles.
            await call(d.action.do_orbit(-6.0, 3.0, OrbitYawBehavior.HOLD_FRONT_TANGENT_TO_CIRCLE,
                                         lat, lon, home.absolute_altitude_m + 6.0))  # fmt: skip

            async def on_circle() -> bool:
                (n, e, dn), _ = await ned(d)
                return abs(math.hypot(n, e - 20.0) - 6.0) < 1.0 and abs(-dn - 6.0) < 0.5

            await until(d, on_circle, 30.0, "on the 6 m circle at 6 m")
            await sim_sleep(d, 4.0)
            track = await sample_for(d, 6.0, lambda: ned(d))
            radii = [math.hypot(p[0], p[1] - 20.0) for p, _ in track]
            assert all(abs(r - 6.0) < 1.0 for r in radii), radii
            bearings = [math.degrees(math.atan2(p[1] - 20.0, p[0])) for p, _ in track]
            swept = sum(_angle_diff_deg(b, a) for a, b in itertools.pairwise(bearings))
            assert swept < -90.0, swept  # 18 m on a 6 m circle is ~170 deg, anticlockwise
            # HOLD_FRONT_TANGENT_TO_CIRCLE: the nose points along the direction of flight.
            _, v = await ned(d)
            course_deg = math.degrees(math.atan2(v[1], v[0]))
            assert abs(_angle_diff_deg(await _heading_deg(d), course_deg)) < 15.0
            status = await asyncio.to_thread(_orbit_status, sp, 10.0)
            assert status is not None and status.radius == pytest.approx(-6.0)
            await land_and_disarm(d)

    run(scenario(), 110.0)


def _orbit_status(sp: SitlProcess, wall_s: float) -> Any:
    """The first ORBIT_EXECUTION_STATUS on the ground-station link within ``wall_s``."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{sp.gcs_port}", source_system=251,
                                      source_component=190)  # fmt: skip
    try:
        return conn.recv_match(type="ORBIT_EXECUTION_STATUS", blocking=True, timeout=wall_s)
    finally:
        conn.close()


def _mavproxy_arm_and_takeoff(sp: SitlProcess, alt_param7_m: float,
                              wall_s: float = 10.0) -> tuple[list[int], list[str]]:  # fmt: skip
    """MAVProxy's ``arm throttle`` and ``takeoff 5`` as COMMAND_LONGs on the GCS link:
    the two ACK results and the STATUSTEXTs seen meanwhile."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{sp.gcs_port}", source_system=255,
                                      source_component=190)  # fmt: skip
    results: list[int] = []
    texts: list[str] = []
    nan = math.nan
    try:
        assert conn.wait_heartbeat(timeout=wall_s) is not None, "no heartbeat on the GCS link"
        for command, params in ((mav.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0)),
                                (mav.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, nan, nan, nan,
                                                           alt_param7_m))):  # fmt: skip
            conn.mav.command_long_send(sp.sysid, 0, command, 0, *params)
            deadline = time.monotonic() + wall_s
            while time.monotonic() < deadline:
                m = conn.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=1.0)
                if m is None:
                    continue
                if m.get_type() == "STATUSTEXT":
                    texts.append(m.text)
                elif m.command == command:
                    results.append(int(m.result))
                    break
        # The take-off's messages follow its ACK.
        end = time.monotonic() + 1.0
        while (m := conn.recv_match(type="STATUSTEXT", blocking=True, timeout=0.2)) is not None:
            texts.append(m.text)
            if time.monotonic() > end:
                break
        return results, texts
    finally:
        conn.close()


@pytest.mark.timeout(120)
def test_mavproxy_takeoff_5_is_raised_to_mis_takeoff_alt_and_climbs(shared: SitlProcess):
    """``takeoff 5`` sends 5 m AMSL, far below home: PX4 takes off to MIS_TAKEOFF_ALT and
    says so, rather than refusing."""

    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            minimum_m = await call(d.param.get_param_float("MIS_TAKEOFF_ALT"))
            results, texts = await asyncio.to_thread(_mavproxy_arm_and_takeoff, shared, 5.0)
            assert results == [mav.MAV_RESULT_ACCEPTED] * 2, (results, texts)
            assert f"Using minimum takeoff altitude: {minimum_m:.2f} m" in texts, texts

            async def holding_at_minimum() -> bool:
                alt = (await d.telemetry.position()).relative_altitude_m
                return abs(alt - minimum_m) < 0.3 and await mode_is(d, FlightMode.HOLD)

            await until(d, holding_at_minimum, 30.0, f"hold at {minimum_m} m")
            await land_and_disarm(d)

    run(scenario(), 110.0)
