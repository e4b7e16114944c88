"""What the PX4-parity system tests share: a MAVSDK v4 session and waits on simulated time.

The tests fly the real ``sitl run`` process with the real ``mavsdk.asyncio`` client, as the
upstream MAVSDK examples do. Waits are budgeted in *simulated* seconds, read from the
vehicle's own ATTITUDE timestamps (``time_boot_ms``), so a loaded machine on which the
vehicle falls behind its ``--speed`` schedule does not fail a test; a wall-clock cap
(several times the budget at the nominal speed) still bounds every wait.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import AsyncIterator, Awaitable, Callable, Iterator
from contextlib import asynccontextmanager, contextmanager
from dataclasses import dataclass
from typing import Any

import pytest
from conftest import OffsetAllocator, SitlProcess, start_sitl
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.info import InfoAsync
from mavsdk.asyncio.plugins.manual_control import ManualControlAsync
from mavsdk.asyncio.plugins.mission import MissionAsync
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
from pymavlink import mavutil

from mavcommon.params import decode_param

HOME_LAT_DEG, HOME_LON_DEG = 47.397742, 8.545594
M_PER_DEG_LAT = 111_320.0  # spherical Earth: good to 0.5 % at these few-metre offsets
# A wait may take this many times its simulated budget in wall time (at the nominal speed)
# before it fails: the vehicle lags its schedule on a loaded machine.
WALL_SLACK = 4.0
CALL_TIMEOUT_S = 15.0  # one MAVSDK call (its own retries end after 2-3 s)


def latlon(north_m: float, east_m: float) -> tuple[float, float]:
    lat = HOME_LAT_DEG + north_m / M_PER_DEG_LAT
    lon = HOME_LON_DEG + east_m / (M_PER_DEG_LAT * math.cos(math.radians(HOME_LAT_DEG)))
    return lat, lon


@dataclass
class Drone:
    speed: float
    action: ActionAsync
    telemetry: TelemetryAsync
    mission: MissionAsync
    mission_raw: MissionRawAsync
    offboard: OffboardAsync
    manual: ManualControlAsync
    param: ParamAsync
    info: InfoAsync
    system: Any = None  # the MAVSDK system, for plugins a test builds itself

    def plugins(self) -> tuple[Any, ...]:
        return (self.action, self.telemetry, self.mission, self.mission_raw, self.offboard,
                self.manual, self.param, self.info)  # fmt: skip


@asynccontextmanager
async def connected(sp: SitlProcess, speed: float, port: int | None = None) -> AsyncIterator[Drone]:
    """A MAVSDK ground station on the API link (or on ``port``, e.g. a relay's)."""
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port or sp.api_port}")
        system = await asyncio.wait_for(sdk.first_autopilot(timeout_s=20.0), 25.0)
        assert system is not None, "no autopilot discovered"
        drone = Drone(speed, ActionAsync(system), TelemetryAsync(system), MissionAsync(system),
                      MissionRawAsync(system), OffboardAsync(system), ManualControlAsync(system),
                      ParamAsync(system), InfoAsync(system), system)  # fmt: skip
        try:
            yield drone
        finally:
            # A test that failed in the air leaves a shared vehicle landed for the next one.
            with contextlib.suppress(Exception):
                if await asyncio.wait_for(drone.telemetry.armed(), 2.0):
                    await asyncio.wait_for(land_and_disarm(drone), 60.0 / speed + 10.0)
            for plugin in drone.plugins():
                plugin.destroy()


@asynccontextmanager
async def ready(sp: SitlProcess, speed: float, port: int | None = None) -> AsyncIterator[Drone]:
    """``connected`` and then ``healthy``: what an upstream example waits for before it flies."""
    async with connected(sp, speed, port) as drone:
        await healthy(drone)
        yield drone


async def call(aw: Awaitable[Any], timeout_s: float = CALL_TIMEOUT_S) -> Any:
    return await asyncio.wait_for(aw, timeout_s)


async def sim_now_s(d: Drone) -> float:
    """The vehicle's simulated time: the boot timestamp of its latest ATTITUDE."""
    stamp_us = (await d.telemetry.attitude_euler()).timestamp_us
    if stamp_us == 0:
        # Nothing cached yet (a fresh connection): wait for the first ATTITUDE.
        gen = d.telemetry.subscribe_attitude_euler()
        try:
            stamp_us = (await asyncio.wait_for(anext(gen), 10.0)).timestamp_us
        finally:
            await gen.aclose()
    return stamp_us * 1e-6


async def until(d: Drone, pred: Callable[[], Awaitable[bool]], sim_s: float, what: str) -> float:
    """Poll ``pred`` until true; fail after ``sim_s`` simulated seconds (or the wall cap).

    Returns the simulated seconds it took.
    """
    t0_sim = await sim_now_s(d)
    wall_end = time.monotonic() + WALL_SLACK * sim_s / d.speed + 5.0
    while True:
        if await pred():
            return await sim_now_s(d) - t0_sim
        elapsed = await sim_now_s(d) - t0_sim
        if elapsed > sim_s or time.monotonic() > wall_end:
            raise AssertionError(f"{what} not reached within {sim_s} s simulated ({elapsed:.1f})")
        await asyncio.sleep(0.02)


async def sim_sleep(d: Drone, sim_s: float) -> None:
    """Sleep ``sim_s`` simulated seconds (bounded by the wall cap)."""
    t0 = await sim_now_s(d)
    wall_end = time.monotonic() + WALL_SLACK * sim_s / d.speed + 5.0
    while await sim_now_s(d) - t0 < sim_s and time.monotonic() < wall_end:
        await asyncio.sleep(0.01)


async def sample_for(d: Drone, sim_s: float, fn: Callable[[], Awaitable[Any]]) -> list[Any]:
    """``fn()`` results over ``sim_s`` simulated seconds."""
    out: list[Any] = []
    t0 = await sim_now_s(d)
    wall_end = time.monotonic() + WALL_SLACK * sim_s / d.speed + 5.0
    while await sim_now_s(d) - t0 < sim_s and time.monotonic() < wall_end:
        out.append(await fn())
        await asyncio.sleep(0.02)
    return out


async def ned(d: Drone) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    pv = await d.telemetry.position_velocity_ned()
    p, v = pv.position, pv.velocity
    return (p.north_m, p.east_m, p.down_m), (v.north_m_s, v.east_m_s, v.down_m_s)


async def mode_is(d: Drone, mode: FlightMode) -> bool:
    return await d.telemetry.flight_mode() == mode


async def healthy(d: Drone) -> None:
    async def ok() -> bool:
        h = await d.telemetry.health()
        return bool(h.is_global_position_ok and h.is_home_position_ok and h.is_armable)

    await until(d, ok, 30.0, "health ok (position, home, armable)")


async def disarmed(d: Drone) -> bool:
    return not await d.telemetry.armed()


async def takeoff(d: Drone, alt_m: float) -> None:
    """Arm and take off to ``alt_m``, as the upstream examples do; wait for the hold."""
    await healthy(d)
    await call(d.action.set_takeoff_altitude(alt_m))
    await call(d.action.arm())
    await call(d.action.takeoff())

    async def at_altitude_holding() -> bool:
        pos = await d.telemetry.position()
        return abs(pos.relative_altitude_m - alt_m) < 0.5 and await mode_is(d, FlightMode.HOLD)

    await until(d, at_altitude_holding, 30.0, f"take-off to {alt_m} m and hold")


async def land_and_disarm(d: Drone, sim_s: float = 60.0) -> None:
    await call(d.action.land())
    await until(d, lambda: disarmed(d), sim_s, "landed and disarmed")


def run(coro: Awaitable[None], timeout_s: float) -> None:
    async def bounded() -> None:
        await asyncio.wait_for(coro, timeout_s)

    asyncio.run(bounded())


@contextmanager
def module_sitl(base: int, **kwargs: Any) -> Iterator[SitlProcess]:
    """One SITL for a module's tests that leave it landed and disarmed; stopped by PID."""
    sp = start_sitl(OffsetAllocator(base, width=50).next(), **kwargs)
    try:
        yield sp
    finally:
        sp.stop()


def shared_sitl(port_offset_base: int, speed: float, **kwargs: Any) -> Any:
    """A module-scoped fixture: one ``sitl run`` for a test module, on the offsets from
    ``port_offset_base + 50``. Assign it to a module-level name (``shared = shared_sitl(...)``):
    the tests ask for it by that name."""

    @pytest.fixture(scope="module")
    def shared() -> Iterator[SitlProcess]:
        with module_sitl(port_offset_base + 50, speed=speed, **kwargs) as sp:
            yield sp

    return shared


class StatusTexts:
    """STATUSTEXTs collected in the background."""

    def __init__(self, d: Drone) -> None:
        self.seen: list[str] = []
        self._task = asyncio.create_task(self._run(d))

    async def _run(self, d: Drone) -> None:
        async for st in d.telemetry.subscribe_status_text():
            self.seen.append(st.text)

    async def stop(self) -> None:
        self._task.cancel()
        await asyncio.gather(self._task, return_exceptions=True)


def reference_params(sp: SitlProcess, timeout_s: float = 20.0) -> dict[str, float | int]:
    """Every parameter, read with pymavlink over the clean GCS link."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{sp.gcs_port}", source_system=250,
                                      source_component=190)  # fmt: skip
    try:
        conn.wait_heartbeat(timeout=10)
        conn.mav.param_request_list_send(sp.sysid, 1)
        values: dict[int, tuple[str, float | int]] = {}
        count = None
        deadline = time.monotonic() + timeout_s
        while (count is None or len(values) < count) and time.monotonic() < deadline:
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            if m is None:
                continue
            count = m.param_count
            values[m.param_index] = (m.param_id, decode_param(m.param_type, m.param_value))
        assert count is not None and len(values) == count, (count, len(values))
        return dict(values.values())
    finally:
        conn.close()


async def all_params(d: Drone) -> dict[str, float | int]:
    ap = await call(d.param.get_all_params(), 60.0)
    out: dict[str, float | int] = {p.name: p.value for p in ap.int_params}
    out.update({p.name: p.value for p in ap.float_params})
    return out


def assert_params_equal(got: dict[str, float | int], want: dict[str, float | int]) -> None:
    assert set(got) == set(want), set(got) ^ set(want)
    for name, value in want.items():
        assert math.isclose(got[name], value, rel_tol=1e-6, abs_tol=1e-12), (name, got[name])
