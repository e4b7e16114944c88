"""PX4 parity, MAVSDK Param plugin: the upstream params.py / all_params.py /
upload_params.py calls, checked against the vehicle's table and its behaviour.

One ``sitl run`` at x4 for the module (offsets 24300-24399).
"""

from __future__ import annotations

import pytest
from conftest import SitlProcess
from mavsdk.asyncio.plugins.param import ParamError, ParamResult
from mavsdk.asyncio.plugins.telemetry import FixType, FlightMode
from parity_support import (
    all_params,
    assert_params_equal,
    call,
    connected,
    healthy,
    land_and_disarm,
    mode_is,
    ready,
    reference_params,
    run,
    shared_sitl,
    until,
)

from sitl.params import PARAM_TABLE, ParamType

PORT_OFFSET_BASE = 24300
pytestmark = pytest.mark.system
SPEED = 4.0

shared = shared_sitl(PORT_OFFSET_BASE, SPEED)


@pytest.mark.timeout(90)
def test_get_all_params_is_the_whole_table_with_its_types(shared: SitlProcess):
    want = reference_params(shared)

    async def scenario() -> None:
        async with connected(shared, SPEED) as d:
            ap = await call(d.param.get_all_params(), 30.0)
            ints = {p.name for p in ap.int_params}
            floats = {p.name for p in ap.float_params}
            table_ints = {p.name for p in PARAM_TABLE if p.type is ParamType.INT32}
            table_floats = {p.name for p in PARAM_TABLE if p.type is ParamType.REAL32}
            assert ints == table_ints and floats == table_floats
            assert_params_equal(await all_params(d), want)

    run(scenario(), 80.0)


@pytest.mark.timeout(90)
def test_int_param_set_and_get_changes_the_vehicle_gps_outage(shared: SitlProcess):
    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            assert await call(d.param.get_param_int("SIM_GPS_BLOCK")) == 0
            await call(d.param.set_param_int("SIM_GPS_BLOCK", 1))
            assert await call(d.param.get_param_int("SIM_GPS_BLOCK")) == 1

            async def no_fix() -> bool:
                gps = await d.telemetry.gps_info()
                h = await d.telemetry.health()
                return gps.fix_type in (FixType.NO_GPS, FixType.NO_FIX, FixType.FIX_2D) and (
                    not h.is_global_position_ok
                )

            await until(d, no_fix, 5.0, "GPS fix lost")
            await call(d.param.set_param_int("SIM_GPS_BLOCK", 0))
            await healthy(d)  # the fix and the global position are back

    run(scenario(), 80.0)


@pytest.mark.timeout(90)
def test_float_param_set_and_get_sets_the_takeoff_height(shared: SitlProcess):
    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            await call(d.param.set_param_float("MIS_TAKEOFF_ALT", 3.5))
            assert await call(d.param.get_param_float("MIS_TAKEOFF_ALT")) == pytest.approx(3.5)
            assert await call(d.action.get_takeoff_altitude()) == pytest.approx(3.5)
            await call(d.action.arm())
            await call(d.action.takeoff())

            async def there() -> bool:
                alt = (await d.telemetry.position()).relative_altitude_m
                return abs(alt - 3.5) < 0.3 and await mode_is(d, FlightMode.HOLD)

            await until(d, there, 30.0, "hold at the MIS_TAKEOFF_ALT just written")
            await land_and_disarm(d)

    run(scenario(), 80.0)


@pytest.mark.timeout(60)
def test_wrong_type_is_refused_and_the_value_is_kept(shared: SitlProcess):
    async def scenario() -> None:
        async with connected(shared, SPEED) as d:
            before = await call(d.param.get_param_float("MPC_XY_CRUISE"))
            with pytest.raises(ParamError) as err:
                await call(d.param.set_param_int("MPC_XY_CRUISE", 3))
            assert err.value.result == ParamResult.WRONG_TYPE
            assert await call(d.param.get_param_float("MPC_XY_CRUISE")) == before

    run(scenario(), 50.0)
