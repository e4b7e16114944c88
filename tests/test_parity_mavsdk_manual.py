"""PX4 parity, MAVSDK ManualControl plugin: the upstream manual_control.py calls
(set_manual_control_input streamed, start_position_control, start_altitude_control),
each stick checked by what the vehicle then did.

One ``sitl run`` at x4 for the module (offsets 24500-24599). The sticks are streamed at
50 Hz wall (12.5 Hz simulated), inside COM_RC_LOSS_T.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import pytest
from conftest import SitlProcess
from mavsdk.asyncio.plugins.manual_control import ManualControlError, ManualControlResult
from mavsdk.asyncio.plugins.telemetry import FlightMode
from parity_support import (
    Drone,
    call,
    connected,
    land_and_disarm,
    mode_is,
    ned,
    run,
    sample_for,
    shared_sitl,
    sim_sleep,
    takeoff,
    until,
)

PORT_OFFSET_BASE = 24500
pytestmark = pytest.mark.system
SPEED = 4.0

shared = shared_sitl(PORT_OFFSET_BASE, SPEED)


class Sticks:
    """x forward, y right, z throttle (0.5 centre), r yaw: what the example sends."""

    def __init__(self) -> None:
        self.x, self.y, self.z, self.r = 0.0, 0.0, 0.5, 0.0


@asynccontextmanager
async def streaming(d: Drone) -> AsyncIterator[Sticks]:
    sticks = Sticks()
    stop = asyncio.Event()

    async def stream() -> None:
        while not stop.is_set():
            await d.manual.set_manual_control_input(sticks.x, sticks.y, sticks.z, sticks.r)
            await asyncio.sleep(0.02)

    task = asyncio.create_task(stream())
    try:
        await asyncio.sleep(0.2)
        yield sticks
    finally:
        stop.set()
        await asyncio.wait_for(task, 5.0)


async def _body_axes(d: Drone, north: float, east: float) -> tuple[float, float]:
    """A horizontal NED vector in heading-aligned (forward, right) axes."""
    yaw = math.radians((await d.telemetry.attitude_euler()).yaw_deg)
    c, s = math.cos(yaw), math.sin(yaw)
    return north * c + east * s, -north * s + east * c


async def _holds(d: Drone, sim_s: float, tol_m: float) -> None:
    (n0, e0, d0), _ = await ned(d)
    held = await sample_for(d, sim_s, lambda: ned(d))
    worst = max(math.dist(p, (n0, e0, d0)) for p, _ in held)
    assert worst < tol_m, worst


@pytest.mark.timeout(60)
def test_position_control_needs_an_input_first(shared: SitlProcess):
    async def scenario() -> None:
        async with connected(shared, SPEED) as d:
            with pytest.raises(ManualControlError) as err:
                await call(d.manual.start_position_control())
            assert err.value.result == ManualControlResult.INPUT_NOT_SET

    run(scenario(), 50.0)


@pytest.mark.timeout(120)
def test_position_control_sticks_move_yaw_and_hold(shared: SitlProcess):
    async def scenario() -> None:
        async with connected(shared, SPEED) as d:
            await takeoff(d, 4.0)
            async with streaming(d) as sticks:
                await call(d.manual.start_position_control())
                await until(d, lambda: mode_is(d, FlightMode.POSCTL), 3.0, "POSCTL")
                await _holds(d, 2.0, 0.3)
                # Right stick: to the right of the heading, at the same height.
                (n0, e0, d0), _ = await ned(d)
                sticks.y = 0.5
                await sim_sleep(d, 3.0)
                (n1, e1, d1), _ = await ned(d)
                fwd, right = await _body_axes(d, n1 - n0, e1 - e0)
                assert right > 3.0 and abs(fwd) < 0.7 and abs(d1 - d0) < 0.5, (fwd, right)
                sticks.y = 0.0
                # Yaw stick: the heading turns, the position stays.
                yaw0 = (await d.telemetry.attitude_euler()).yaw_deg
                sticks.r = 0.5
                await sim_sleep(d, 2.0)
                turned = (await d.telemetry.attitude_euler()).yaw_deg - yaw0
                assert (turned + 180.0) % 360.0 - 180.0 > 20.0, turned
                sticks.r = 0.0
                await sim_sleep(d, 3.0)
                await _holds(d, 2.0, 0.3)
            await land_and_disarm(d)

    run(scenario(), 110.0)


@pytest.mark.timeout(120)
def test_altitude_control_throttle_climbs_descends_and_centre_holds(shared: SitlProcess):
    async def scenario() -> None:
        async with connected(shared, SPEED) as d:
            await takeoff(d, 4.0)
            async with streaming(d) as sticks:
                await call(d.manual.start_altitude_control())
                await until(d, lambda: mode_is(d, FlightMode.ALTCTL), 3.0, "ALTCTL")
                alts = [-p[2] for p, _ in await sample_for(d, 3.0, lambda: ned(d))]
                assert max(alts) - min(alts) < 0.3, alts  # centred throttle holds height
                sticks.z = 0.9
                await sim_sleep(d, 1.5)
                _, v = await ned(d)
                assert v[2] < -0.5, v  # climbing
                sticks.z = 0.5
                await sim_sleep(d, 2.0)
                alts = [-p[2] for p, _ in await sample_for(d, 2.0, lambda: ned(d))]
                assert max(alts) - min(alts) < 0.3 and min(alts) > 5.0, alts
                sticks.z = 0.2
                await sim_sleep(d, 1.5)
                _, v = await ned(d)
                assert v[2] > 0.3, v  # descending
                sticks.z = 0.5
                # Pitch forward: ALTCTL tilts, so the vehicle accelerates along its heading.
                sticks.x = 0.4
                await sim_sleep(d, 2.0)
                _, v = await ned(d)
                fwd, right = await _body_axes(d, v[0], v[1])
                assert fwd > 1.0 and abs(right) < 0.5 * fwd, (fwd, right)
                sticks.x = 0.0
                await call(d.action.hold())
            await land_and_disarm(d)

    run(scenario(), 110.0)
