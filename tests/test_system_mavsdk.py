"""System tests: the real ``sitl run`` process flown by the real MAVSDK (``mavsdk.asyncio``).

Each test starts its own SITL on offsets 20000-20099 (see ``PORT_OFFSET_BASE``) and connects
as MAVSDK does to PX4 SITL, ``udpin://`` on the API port. Runs are sped up (x4-x10) except the
1x reference of the speed-invariance test; MAVSDK's own timeouts are wall-clock, which is why
the speed stays moderate. Every wait is bounded; the fixture stops every process by its PID.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Any

import pytest
from conftest import SitlFactory, SitlProcess
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.manual_control import ManualControlAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.offboard import (
    Attitude,
    AttitudeRate,
    OffboardAsync,
    PositionNedYaw,
    VelocityNedYaw,
)
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

from controllers.airframe import DEFAULT_AIRFRAME

PORT_OFFSET_BASE = 20000
pytestmark = pytest.mark.system

HOME_LAT_DEG, HOME_LON_DEG = 47.397742, 8.545594
M_PER_DEG_LAT = 111_320.0  # spherical Earth: good to 0.5 % at these few-metre offsets
SPEED = 4.0


def _latlon(north_m: float, east_m: float) -> tuple[float, float]:
    lat = HOME_LAT_DEG + north_m / M_PER_DEG_LAT
    lon = HOME_LON_DEG + east_m / (M_PER_DEG_LAT * math.cos(math.radians(HOME_LAT_DEG)))
    return lat, lon


@dataclass
class Drone:
    action: ActionAsync
    telemetry: TelemetryAsync
    mission: MissionAsync
    offboard: OffboardAsync
    manual: ManualControlAsync
    param: ParamAsync

    def destroy(self) -> None:
        for plugin in (
            self.action,
            self.telemetry,
            self.mission,
            self.offboard,
            self.manual,
            self.param,
        ):
            plugin.destroy()


@asynccontextmanager
async def connected(sp: SitlProcess) -> AsyncIterator[Drone]:
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{sp.api_port}")
        system = await asyncio.wait_for(sdk.first_autopilot(timeout_s=20.0), 25.0)
        assert system is not None, "no autopilot discovered"
        drone = Drone(
            ActionAsync(system),
            TelemetryAsync(system),
            MissionAsync(system),
            OffboardAsync(system),
            ManualControlAsync(system),
            ParamAsync(system),
        )
        try:
            yield drone
        finally:
            drone.destroy()


async def until(pred: Callable[[], Awaitable[bool]], timeout_s: float, what: str) -> float:
    """Poll ``pred`` until true; return the wall seconds it took; fail after ``timeout_s``."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if await pred():
            return time.monotonic() - t0
        await asyncio.sleep(0.05)
    raise AssertionError(f"{what} not reached within {timeout_s} s (wall)")


async def healthy(d: Drone) -> None:
    async def ok() -> bool:
        h = await d.telemetry.health()
        return bool(h.is_global_position_ok and h.is_home_position_ok and h.is_armable)

    await until(ok, 15.0, "health ok")


async def takeoff(d: Drone, alt_m: float) -> None:
    await healthy(d)
    await asyncio.wait_for(d.action.set_takeoff_altitude(alt_m), 10.0)
    await asyncio.wait_for(d.action.arm(), 10.0)
    await asyncio.wait_for(d.action.takeoff(), 10.0)

    async def at_altitude_holding() -> bool:
        pos = await d.telemetry.position()
        mode = await d.telemetry.flight_mode()
        return abs(pos.relative_altitude_m - alt_m) < 0.5 and mode == FlightMode.HOLD

    await until(at_altitude_holding, 30.0, f"take-off to {alt_m} m and hold")


async def land_and_disarm(d: Drone, timeout_s: float = 40.0) -> None:
    await asyncio.wait_for(d.action.land(), 10.0)
    await until(_disarmed(d), timeout_s, "landed and disarmed")


def _disarmed(d: Drone) -> Callable[[], Awaitable[bool]]:
    async def pred() -> bool:
        return not await d.telemetry.armed()

    return pred


async def ned(d: Drone) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    pv = await d.telemetry.position_velocity_ned()
    p, v = pv.position, pv.velocity
    return (p.north_m, p.east_m, p.down_m), (v.north_m_s, v.east_m_s, v.down_m_s)


async def sample_for(sim_s: float, speed: float, fn: Callable[[], Awaitable[Any]]) -> list[Any]:
    """Collect ``fn()`` results over ``sim_s`` simulated seconds (wall = sim / speed)."""
    out: list[Any] = []
    t_end = time.monotonic() + sim_s / speed
    while time.monotonic() < t_end:
        out.append(await fn())
        await asyncio.sleep(0.02)
    return out


def run(coro: Awaitable[None], timeout_s: float) -> None:
    async def bounded() -> None:
        await asyncio.wait_for(coro, timeout_s)

    asyncio.run(bounded())


# --------------------------------------------------------------------------------------


@pytest.mark.timeout(90)
def test_connects_healthy_arms_and_takes_off_to_the_takeoff_altitude(sitl_factory: SitlFactory):
    sp = sitl_factory(speed=SPEED)

    async def scenario() -> None:
        async with connected(sp) as d:
            await healthy(d)
            assert not await d.telemetry.armed()
            await takeoff(d, 4.0)
            # The take-off altitude went through the parameter table, as PX4.
            assert await d.param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(4.0)
            samples = await sample_for(2.0, SPEED, d.telemetry.position)
            alts = [s.relative_altitude_m for s in samples]
            assert max(abs(a - 4.0) for a in alts) < 0.5, alts
            await land_and_disarm(d)
            (_, _, down_m), _ = await ned(d)
            assert abs(down_m) < 0.3  # back on the ground at home

    run(scenario(), 80.0)


@pytest.mark.timeout(120)
def test_four_waypoint_mission_finishes_then_rtl_lands_and_disarms(sitl_factory: SitlFactory):
    sp = sitl_factory(speed=8.0, params={"RTL_RETURN_ALT": 6.0})
    square_m = [(15.0, 0.0), (15.0, 15.0), (0.0, 15.0), (5.0, 5.0)]

    async def scenario() -> None:
        async with connected(sp) as d:
            await healthy(d)
            items = []
            for north, east in square_m:
                lat, lon = _latlon(north, east)
                items.append(
                    MissionItem(
                        latitude_deg=lat,
                        longitude_deg=lon,
                        relative_altitude_m=6.0,
                        speed_m_s=5.0,
                        is_fly_through=False,
                        acceptance_radius_m=1.0,
                    )
                )
            await asyncio.wait_for(d.mission.set_return_to_launch_after_mission(False), 10.0)
            await asyncio.wait_for(d.mission.upload_mission(MissionPlan(items)), 15.0)
            await takeoff(d, 3.0)
            await asyncio.wait_for(d.mission.start_mission(), 10.0)
            passed: set[tuple[int, int]] = set()

            async def finished() -> bool:
                (n, e, _), _ = await ned(d)
                for wn, we in square_m:
                    if math.hypot(n - wn, e - we) < 2.0:
                        passed.add((round(wn), round(we)))
                return bool(await d.mission.is_mission_finished())

            await until(finished, 40.0, "mission finished")
            # Every waypoint was actually visited, and the vehicle stopped at the last one.
            assert len(passed) == 4, passed
            (n, e, down), _ = await ned(d)
            assert math.hypot(n - 5.0, e - 5.0) < 2.0 and abs(-down - 6.0) < 1.0
            await asyncio.wait_for(d.action.return_to_launch(), 10.0)

            async def rtl() -> bool:
                return await d.telemetry.flight_mode() == FlightMode.RETURN_TO_LAUNCH

            await until(rtl, 5.0, "RTL mode")
            await until(_disarmed(d), 40.0, "RTL landed and disarmed")
            (n, e, down), _ = await ned(d)
            assert math.hypot(n, e) < 1.0 and abs(down) < 0.3

    run(scenario(), 110.0)


@pytest.mark.timeout(150)
def test_offboard_position_velocity_and_rate_thrust_track_their_setpoints(
    sitl_factory: SitlFactory,
):
    sp = sitl_factory(speed=SPEED)
    hover_01 = DEFAULT_AIRFRAME.weight_n / DEFAULT_AIRFRAME.max_thrust_n()

    async def scenario() -> None:
        async with connected(sp) as d:
            await takeoff(d, 3.0)
            # MAVSDK's own example shape: one setpoint, then start() straight away.
            await d.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -3.0, 0.0))
            await asyncio.wait_for(d.offboard.start(), 10.0)

            # Position: a 5 m step north overshoots by less than 10 %, stays on the line and
            # at height, and 8 s later is within 0.3 m (6 %) and still closing. (The cascade
            # has a slow velocity-integrator tail, time constant about 5 s.)
            await d.offboard.set_position_ned(PositionNedYaw(5.0, 0.0, -3.0, 0.0))
            transient = await sample_for(8.0, SPEED, lambda: ned(d))
            assert max(p[0] for p, _ in transient) < 5.5
            assert max(abs(p[1]) for p, _ in transient) < 0.3
            assert max(abs(p[2] + 3.0) for p, _ in transient) < 0.3
            held = await sample_for(2.0, SPEED, lambda: ned(d))
            errs = [math.dist(p, (5.0, 0.0, -3.0)) for p, _ in held]
            assert max(errs) < 0.3 and errs[-1] < errs[0], errs

            # Velocity: 2 m/s east. Drag needs integral action to hold the speed, so after
            # the transient (about three time constants of the 0.2 rad/s integral pole
            # plus the 1.2 rad/s loop) the speed is within 0.15 m/s (7.5 %), height held.
            # The wait is wall time: 10 s of it leaves margin for a loaded machine on which
            # the vehicle falls behind its ×4 schedule.
            await d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 2.0, 0.0, 0.0))
            await asyncio.sleep(10.0 / SPEED)
            cruise = await sample_for(2.0, SPEED, lambda: ned(d))
            assert all(abs(v[1] - 2.0) < 0.15 and abs(v[0]) < 0.15 for _, v in cruise), cruise
            assert all(abs(p[2] + 3.0) < 0.3 for p, _ in cruise)

            # Rates and thrust: 30 deg/s yaw with thrust above hover climbs while yawing.
            (_, _, down0), _ = await ned(d)
            await d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            await asyncio.sleep(2.0 / SPEED)
            (_, _, down0), _ = await ned(d)
            await d.offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 30.0, hover_01 + 0.08))
            # The rate loop's designed 5 % settling time is 0.79 s; sample after twice that.
            await asyncio.sleep(1.6 / SPEED)
            rates = await sample_for(1.5, SPEED, d.telemetry.attitude_angular_velocity_body)
            yaw_dps = [math.degrees(r.yaw_rad_s) for r in rates]
            assert all(abs(y - 30.0) < 3.0 for y in yaw_dps), yaw_dps
            (_, _, down1), vel = await ned(d)
            assert down1 < down0 - 0.5 and vel[2] < -0.3  # climbing: thrust above weight

            # Thrust below hover accelerates downwards: the climb rate falls.
            await d.offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, hover_01 - 0.08))
            await asyncio.sleep(1.0 / SPEED)
            _, vel_after = await ned(d)
            assert vel_after[2] - vel[2] > 0.5, (vel, vel_after)
            (n, e, _), _ = await ned(d)
            await d.offboard.set_position_ned(PositionNedYaw(n, e, -3.0, 0.0))
            await asyncio.sleep(3.0 / SPEED)
            await land_and_disarm(d)

    run(scenario(), 140.0)


@pytest.mark.timeout(120)
def test_manual_position_control_stick_forward_moves_north_centred_holds(
    sitl_factory: SitlFactory,
):
    sp = sitl_factory(speed=SPEED)
    sticks = {"x": 0.0, "y": 0.0, "z": 0.5, "r": 0.0}

    async def stream(d: Drone, stop: asyncio.Event) -> None:
        # 50 Hz wall = 12.5 Hz simulated at x4: above MAVSDK's 10 Hz rule and well inside
        # COM_RC_LOSS_T (0.5 s simulated).
        while not stop.is_set():
            await d.manual.set_manual_control_input(sticks["x"], sticks["y"], sticks["z"], 0.0)
            await asyncio.sleep(0.02)

    async def scenario() -> None:
        async with connected(sp) as d:
            await takeoff(d, 3.0)
            stop = asyncio.Event()
            task = asyncio.create_task(stream(d, stop))
            try:
                await asyncio.sleep(0.2)
                await asyncio.wait_for(d.manual.start_position_control(), 10.0)

                async def posctl() -> bool:
                    return await d.telemetry.flight_mode() == FlightMode.POSCTL

                await until(posctl, 5.0, "POSCTL")
                # Centred sticks: the position holds (drift < 0.3 m over 3 s).
                (n0, e0, d0), _ = await ned(d)
                held = await sample_for(3.0, SPEED, lambda: ned(d))
                assert max(math.dist(p, (n0, e0, d0)) for p, _ in held) < 0.3
                # Half stick forward with yaw 0: the vehicle moves north, not east.
                sticks["x"] = 0.5
                await asyncio.sleep(3.0 / SPEED)
                (n1, e1, d1), v1 = await ned(d)
                assert n1 - n0 > 3.0 and v1[0] > 1.0, (n1 - n0, v1)
                assert abs(e1 - e0) < 0.5 and abs(d1 - d0) < 0.5
                # Centred again: it stops and holds.
                sticks["x"] = 0.0
                await asyncio.sleep(3.0 / SPEED)
                (n2, e2, d2), _ = await ned(d)
                later = await sample_for(2.0, SPEED, lambda: ned(d))
                assert max(math.dist(p, (n2, e2, d2)) for p, _ in later) < 0.3
                assert await d.telemetry.flight_mode() == FlightMode.POSCTL
            finally:
                stop.set()
                await asyncio.wait_for(task, 5.0)
            await land_and_disarm(d)

    run(scenario(), 110.0)


async def _roll_rise_time_s(d: Drone, roll_deg: float, thrust_01: float) -> float:
    """Simulated seconds from a roll-attitude step to 90 % of it (ATTITUDE timestamps)."""
    t_start_us = (await d.telemetry.attitude_euler()).timestamp_us
    await d.offboard.set_attitude(Attitude(roll_deg, 0.0, 0.0, thrust_01))
    t_end = time.monotonic() + 10.0
    while time.monotonic() < t_end:
        att = await d.telemetry.attitude_euler()
        if att.roll_deg >= 0.9 * roll_deg:
            return (att.timestamp_us - t_start_us) * 1e-6
        await asyncio.sleep(0.005)
    raise AssertionError(f"roll never reached 90 % of {roll_deg} deg")


@pytest.mark.timeout(150)
def test_attitude_gain_set_through_params_changes_the_response(sitl_factory: SitlFactory):
    sp = sitl_factory(speed=2.0)
    hover_01 = DEFAULT_AIRFRAME.weight_n / DEFAULT_AIRFRAME.max_thrust_n()
    roll_deg = 10.0
    level_thrust = hover_01 / math.cos(math.radians(roll_deg))

    async def step_and_return(d: Drone) -> float:
        rise_s = await _roll_rise_time_s(d, roll_deg, level_thrust)
        (n, e, _), _ = await ned(d)
        await d.offboard.set_position_ned(PositionNedYaw(n, e, -3.0, 0.0))
        await asyncio.sleep(3.0 / 2.0)
        return rise_s

    async def scenario() -> None:
        async with connected(sp) as d:
            k_default = await d.param.get_param_float("MC_ROLL_P")
            assert k_default > 0
            assert await d.param.get_param_int("SIM_ATT_CTRL") == 0  # P on attitude error
            await takeoff(d, 3.0)
            await d.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -3.0, 0.0))
            await asyncio.wait_for(d.offboard.start(), 10.0)
            await asyncio.sleep(1.0)
            fast_s = await step_and_return(d)
            k_low = k_default / 4.0
            await asyncio.wait_for(d.param.set_param_float("MC_ROLL_P", k_low), 10.0)
            assert await d.param.get_param_float("MC_ROLL_P") == pytest.approx(k_low, rel=1e-6)
            slow_s = await step_and_return(d)
            # First-order attitude loop: rise time ~ 1/K, so a quarter of the gain must be
            # clearly slower (2x leaves room for the rate loop and telemetry sampling).
            assert slow_s > 2.0 * fast_s, (fast_s, slow_s)
            await land_and_disarm(d)

    run(scenario(), 140.0)


async def _fly_short_mission(sp: SitlProcess) -> tuple[tuple[float, float, float], bool]:
    async with connected(sp) as d:
        await healthy(d)
        items = []
        for north, east, action in ((8.0, 0.0, None), (8.0, 6.0, MissionItem.VehicleAction.LAND)):
            lat, lon = _latlon(north, east)
            items.append(
                MissionItem(
                    latitude_deg=lat,
                    longitude_deg=lon,
                    relative_altitude_m=3.0,
                    speed_m_s=4.0,
                    is_fly_through=False,
                    acceptance_radius_m=1.0,
                    vehicle_action=action,
                )
            )
        await asyncio.wait_for(d.mission.set_return_to_launch_after_mission(False), 10.0)
        await asyncio.wait_for(d.mission.upload_mission(MissionPlan(items)), 15.0)
        await asyncio.wait_for(d.action.set_takeoff_altitude(3.0), 10.0)
        await asyncio.wait_for(d.action.arm(), 10.0)
        await asyncio.wait_for(d.mission.start_mission(), 10.0)

        async def armed_then_disarmed() -> bool:
            return not await d.telemetry.armed() and await d.mission.is_mission_finished()

        await until(armed_then_disarmed, 60.0, "mission flown, landed, disarmed")
        pos, _ = await ned(d)
        return pos, bool(await d.telemetry.armed())


@pytest.mark.timeout(150)
def test_mission_at_speed_10_ends_where_the_1x_run_ends(sitl_factory: SitlFactory):
    # MAVSDK heartbeats are 1 Hz wall, 10 s simulated at x10: widen the link-loss window.
    params = {"COM_DL_LOSS_T": 60.0}
    fast = sitl_factory(speed=10.0, params=params)
    fast_pos, fast_armed = asyncio.run(asyncio.wait_for(_fly_short_mission(fast), 70.0))
    fast.stop()
    real = sitl_factory(speed=1.0, params=params)
    real_pos, real_armed = asyncio.run(asyncio.wait_for(_fly_short_mission(real), 70.0))
    assert not fast_armed and not real_armed
    # Landed at the last waypoint (8 N, 6 E) both times, and at the same spot.
    assert math.hypot(real_pos[0] - 8.0, real_pos[1] - 6.0) < 1.0, real_pos
    assert math.dist(fast_pos, real_pos) < 0.3, (fast_pos, real_pos)
