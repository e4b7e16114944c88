"""MAVSDK's failure plugin over UDP against ``sitl run`` flying on its navigation filter.

``drone.failure.inject`` sends MAV_CMD_INJECT_FAILURE as it does to PX4: refused while
SYS_FAILURE_EN is 0; GPS off dead reckons and then lands (PX4's position-loss failsafe
without sticks); a 20 m GPS jump is rejected by the filter's innovation gate.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager

import pytest
from conftest import SitlFactory, SitlProcess
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.failure import FailureAsync, FailureError, FailureType, FailureUnit
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

PORT_OFFSET_BASE = 27100
SPEED = 4.0
FILTER = {"SIM_EST": 1, "SYS_FAILURE_EN": 1}


@asynccontextmanager
async def connected(
    sp: SitlProcess,
) -> AsyncIterator[tuple[ActionAsync, TelemetryAsync, FailureAsync]]:
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{sp.api_port}")
        system = await asyncio.wait_for(sdk.first_autopilot(timeout_s=20.0), 25.0)
        assert system is not None, "no autopilot discovered"
        plugins = (ActionAsync(system), TelemetryAsync(system), FailureAsync(system))
        try:
            yield plugins
        finally:
            for p in plugins:
                p.destroy()


async def until(pred: Callable[[], Awaitable[bool]], timeout_s: float, what: str) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if await pred():
            return
        await asyncio.sleep(0.05)
    raise AssertionError(f"{what} not reached within {timeout_s} s (wall)")


async def hover(action: ActionAsync, tel: TelemetryAsync, alt_m: float = 5.0) -> None:
    async def armable() -> bool:
        h = await tel.health()
        return bool(h.is_global_position_ok and h.is_home_position_ok and h.is_armable)

    await until(armable, 20.0, "filter converged and armable")
    await asyncio.wait_for(action.set_takeoff_altitude(alt_m), 10.0)
    await asyncio.wait_for(action.arm(), 10.0)
    await asyncio.wait_for(action.takeoff(), 10.0)

    async def holding() -> bool:
        pos = await tel.position()
        return (
            abs(pos.relative_altitude_m - alt_m) < 0.7
            and await tel.flight_mode() == FlightMode.HOLD
        )

    await until(holding, 30.0, "take-off and hold")
    await asyncio.sleep(2.0 / SPEED)


async def north_east(tel: TelemetryAsync) -> tuple[float, float]:
    p = (await tel.position_velocity_ned()).position
    return p.north_m, p.east_m


def run(coro: Awaitable[None], timeout_s: float) -> None:
    async def bounded() -> None:
        await asyncio.wait_for(coro, timeout_s)

    asyncio.run(bounded())


@pytest.mark.timeout(90)
def test_injection_is_refused_while_sys_failure_en_is_0(sitl_factory: SitlFactory):
    sp = sitl_factory(speed=SPEED, params={"SIM_EST": 1})

    async def scenario() -> None:
        async with connected(sp) as (_action, _tel, failure):
            with pytest.raises(FailureError):
                await asyncio.wait_for(
                    failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0), 10.0
                )

    run(scenario(), 60.0)


@pytest.mark.timeout(150)
def test_gps_glitch_of_20_m_is_rejected_and_gps_off_dead_reckons_then_lands(
    sitl_factory: SitlFactory,
):
    sp = sitl_factory(speed=SPEED, params=FILTER)

    async def scenario() -> None:
        async with connected(sp) as (action, tel, failure):
            await hover(action, tel)
            n0, e0 = await north_east(tel)
            await asyncio.wait_for(
                failure.inject(FailureUnit.SENSOR_GPS, FailureType.WRONG, 0), 10.0
            )
            moved = 0.0
            # 2.5 simulated seconds of the glitch: long enough for a filter that followed
            # it to have moved metres (GPS at 10 Hz), and well inside the filter's 5 s
            # no-aiding timeout, past which it gives the position up ("GPS lost", then
            # LAND). With 4 s the polls and the next injection's round trip on a loaded
            # machine ran past 5 simulated seconds once.
            t_end = time.monotonic() + 2.5 / SPEED
            while time.monotonic() < t_end:
                n, e = await north_east(tel)
                moved = max(moved, math.hypot(n - n0, e - e0))
                await asyncio.sleep(0.02)
            assert moved < 1.0
            assert await tel.flight_mode() == FlightMode.HOLD
            await asyncio.wait_for(failure.inject(FailureUnit.SENSOR_GPS, FailureType.OK, 0), 10.0)
            await asyncio.sleep(1.0 / SPEED)

            await asyncio.wait_for(failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0), 10.0)
            # Dead reckoning: still holding a second (simulated) later ...
            await asyncio.sleep(1.0 / SPEED)
            assert await tel.flight_mode() == FlightMode.HOLD
            assert (await tel.gps_info()).fix_type.value < 3

            # ... then the position is given up and the vehicle lands, as PX4 without sticks.
            async def landing() -> bool:
                return await tel.flight_mode() == FlightMode.LAND

            await until(landing, 15.0 / SPEED + 10.0, "position-loss landing")

    run(scenario(), 140.0)
