"""System test: one MAVSDK instance on the swarm's shared ground-station port addresses
each vehicle in turn (``mavsdk.asyncio``: one ``System`` per autopilot it discovers).

Each of five vehicles gets a different take-off altitude written through its own
``System`` and reads back its own value, never a neighbour's; each reports its own home,
on the spawn line. Offsets 27400-27499 belong to this module; every wait is bounded and
the swarm is stopped by its PID.
"""

from __future__ import annotations

import asyncio
import math

import pytest
from conftest import OffsetAllocator
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from test_swarm_system import COUNT, _ne, _until, start_swarm

PORT_OFFSET_BASE = 27400
pytestmark = pytest.mark.system
SPACING_M = 5.0

_alloc = OffsetAllocator(PORT_OFFSET_BASE, width=100)


def _takeoff_alt_m(sysid: int) -> float:
    return 2.0 + 0.5 * sysid  # a different value for every vehicle


@pytest.mark.timeout(150)
def test_one_mavsdk_on_the_shared_port_writes_and_reads_each_vehicles_own_parameter_and_home():
    swarm = start_swarm(_alloc.next(instances=COUNT), "--spawn", f"line:{SPACING_M:g}")

    async def scenario() -> tuple[dict[int, float], dict[int, tuple[float, float]]]:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as sdk:
            await sdk.add_any_connection(f"udpin://127.0.0.1:{swarm.gcs_port}")

            async def all_seen() -> bool:
                systems = await sdk.get_systems()
                return len([s for s in systems if await s.has_autopilot()]) == COUNT

            await _until(all_seen, 30.0, "five autopilots discovered")
            systems = {await s.get_system_id(): s for s in await sdk.get_systems()}
            params = {sid: ParamAsync(s) for sid, s in systems.items()}
            tele = {sid: TelemetryAsync(s) for sid, s in systems.items()}
            try:
                for sid, p in params.items():
                    await asyncio.wait_for(
                        p.set_param_float("MIS_TAKEOFF_ALT", _takeoff_alt_m(sid)), 15.0
                    )
                read = {
                    sid: await asyncio.wait_for(p.get_param_float("MIS_TAKEOFF_ALT"), 15.0)
                    for sid, p in params.items()
                }
                homes: dict[int, tuple[float, float]] = {}
                for sid, t in tele.items():

                    async def home_ok(t: TelemetryAsync = t) -> bool:
                        return bool((await t.health()).is_home_position_ok)

                    await _until(home_ok, 30.0, f"system {sid} home")
                    h = await asyncio.wait_for(t.home(), 10.0)
                    homes[sid] = _ne(h.latitude_deg, h.longitude_deg)
                return read, homes
            finally:
                for plugin in (*params.values(), *tele.values()):
                    plugin.destroy()

    try:
        read, homes = asyncio.run(asyncio.wait_for(scenario(), 120.0))
    finally:
        swarm.stop()
    assert sorted(read) == list(range(1, COUNT + 1))
    for sid, value in read.items():
        assert value == pytest.approx(_takeoff_alt_m(sid)), (sid, read)
        n, e = homes[sid]
        assert math.hypot(n - SPACING_M * (sid - 1), e) < 0.3, (sid, homes[sid])
