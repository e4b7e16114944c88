"""PX4 parity, MAVSDK Offboard plugin: the five upstream offboard examples
(offboard_position_ned, offboard_velocity_ned, offboard_velocity_body, offboard_attitude,
offboard_position_velocity_ned) and attitude rate, each step checked by what the vehicle
then did. Setpoint sequences follow the examples, shortened.

One ``sitl run`` at x4 for the module (offsets 24400-24499).
"""

from __future__ import annotations

import math

import pytest
from conftest import SitlProcess
from mavsdk.asyncio.plugins.offboard import (
    Attitude,
    AttitudeRate,
    PositionNedYaw,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk.asyncio.plugins.telemetry import FlightMode
from parity_support import (
    Drone,
    call,
    connected,
    land_and_disarm,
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

from controllers.airframe import DEFAULT_AIRFRAME

PORT_OFFSET_BASE = 24400
pytestmark = pytest.mark.system
SPEED = 4.0
HOVER_01 = DEFAULT_AIRFRAME.weight_n / DEFAULT_AIRFRAME.max_thrust_n()

shared = shared_sitl(PORT_OFFSET_BASE, SPEED)


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


async def _yaw_deg(d: Drone) -> float:
    return (await d.telemetry.attitude_euler()).yaw_deg


async def reach(d: Drone, target_ned: tuple[float, float, float], sim_s: float,
                yaw_deg: float | None = None) -> None:  # fmt: skip
    async def there() -> bool:
        p, v = await ned(d)
        ok = math.dist(p, target_ned) < 0.4 and math.hypot(*v) < 0.3
        return ok and (yaw_deg is None or abs(_wrap_deg(await _yaw_deg(d) - yaw_deg)) < 5.0)

    await until(d, there, sim_s, f"offboard position {target_ned} yaw {yaw_deg}")


async def stop_and_land(d: Drone) -> None:
    await call(d.offboard.stop())
    await until(d, lambda: mode_is(d, FlightMode.HOLD), 3.0, "HOLD after offboard.stop()")
    await land_and_disarm(d)


@pytest.mark.timeout(120)
def test_offboard_position_ned_example_from_the_ground(shared: SitlProcess):
    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            await call(d.action.arm())
            await call(d.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0)))
            await call(d.offboard.start())
            await until(d, lambda: mode_is(d, FlightMode.OFFBOARD), 3.0, "OFFBOARD")
            await call(d.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -5.0, 0.0)))
            await reach(d, (0.0, 0.0, -5.0), 20.0)
            await call(d.offboard.set_position_ned(PositionNedYaw(5.0, 0.0, -5.0, 90.0)))
            await reach(d, (5.0, 0.0, -5.0), 20.0, yaw_deg=90.0)
            await call(d.offboard.set_position_ned(PositionNedYaw(5.0, 10.0, -5.0, 90.0)))
            await reach(d, (5.0, 10.0, -5.0), 20.0, yaw_deg=90.0)
            await call(d.offboard.set_position_ned(PositionNedYaw(0.0, 10.0, -5.0, 180.0)))
            await reach(d, (0.0, 10.0, -5.0), 20.0, yaw_deg=180.0)
            await stop_and_land(d)

    run(scenario(), 110.0)


@pytest.mark.timeout(120)
def test_offboard_velocity_ned_example(shared: SitlProcess):
    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            await call(d.action.arm())
            await call(d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0)))
            await call(d.offboard.start())
            # Climb at 2 m/s (MPC_Z_VEL_MAX_UP is 3 m/s).
            await call(d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -2.0, 0.0)))
            await sim_sleep(d, 2.0)
            climb = await sample_for(d, 1.0, lambda: ned(d))
            assert all(abs(v[2] + 2.0) < 0.3 for _, v in climb), climb
            await call(d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 90.0)))
            await until(d, lambda: _yaw_near(d, 90.0), 10.0, "yaw 90")
            # 2 m/s north, facing east.
            await call(d.offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 90.0)))
            await sim_sleep(d, 6.0)
            cruise = await sample_for(d, 1.0, lambda: ned(d))
            assert all(abs(v[0] - 2.0) < 0.25 and abs(v[1]) < 0.25 for _, v in cruise), cruise
            assert abs(_wrap_deg(await _yaw_deg(d) - 90.0)) < 5.0
            await call(d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 90.0)))
            await until(d, lambda: _still(d), 10.0, "stopped")
            await stop_and_land(d)

    run(scenario(), 110.0)


async def _yaw_near(d: Drone, yaw_deg: float) -> bool:
    return abs(_wrap_deg(await _yaw_deg(d) - yaw_deg)) < 3.0


async def _still(d: Drone) -> bool:
    _, v = await ned(d)
    return math.hypot(*v) < 0.2


@pytest.mark.timeout(120)
def test_offboard_velocity_body_example_turns_while_flying_forward(shared: SitlProcess):
    async def scenario() -> None:
        async with connected(shared, SPEED) as d:
            await takeoff(d, 5.0)
            await call(d.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0)))
            await call(d.offboard.start())
            # Forward 3 m/s with a 30 deg/s yaw rate: a circle, speed along the heading.
            await call(d.offboard.set_velocity_body(VelocityBodyYawspeed(3.0, 0.0, 0.0, 30.0)))
            await sim_sleep(d, 5.0)
            for _ in range(5):
                _, v = await ned(d)
                yaw = math.radians(await _yaw_deg(d))
                forward = v[0] * math.cos(yaw) + v[1] * math.sin(yaw)
                rate = (await d.telemetry.attitude_angular_velocity_body()).yaw_rad_s
                assert abs(forward - 3.0) < 0.5, (v, yaw)
                assert abs(math.degrees(rate) - 30.0) < 5.0, rate
                await sim_sleep(d, 0.5)
            # Straight up at 1 m/s, no turn.
            await call(d.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, -1.0, 0.0)))
            await sim_sleep(d, 4.0)
            up = await sample_for(d, 1.0, lambda: ned(d))
            assert all(abs(v[2] + 1.0) < 0.2 and math.hypot(v[0], v[1]) < 0.4 for _, v in up)
            await call(d.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0)))
            await until(d, lambda: _still(d), 10.0, "stopped")
            await stop_and_land(d)

    run(scenario(), 110.0)


@pytest.mark.timeout(120)
def test_offboard_attitude_example_rolls_and_drifts_sideways(shared: SitlProcess):
    async def scenario() -> None:
        async with connected(shared, SPEED) as d:
            await takeoff(d, 5.0)
            await call(d.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, HOVER_01)))
            await call(d.offboard.start())
            for roll_deg, sign in ((20.0, 1.0), (-20.0, -1.0)):
                thrust = HOVER_01 / math.cos(math.radians(roll_deg))
                _, v0 = await ned(d)
                await call(d.offboard.set_attitude(Attitude(roll_deg, 0.0, 0.0, thrust)))
                await sim_sleep(d, 1.0)
                att = await d.telemetry.attitude_euler()
                assert abs(att.roll_deg - roll_deg) < 2.0 and abs(att.pitch_deg) < 2.0, att
                await sim_sleep(d, 1.0)
                _, v1 = await ned(d)
                # Rolled right (positive) the thrust accelerates it east; left, west.
                assert sign * (v1[1] - v0[1]) > 1.5 and abs(v1[0] - v0[0]) < 0.5, (v0, v1)
                await call(d.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, HOVER_01)))
                await sim_sleep(d, 0.5)
            # Hand back to position control to stop the drift before leaving offboard.
            (n, e, _), _ = await ned(d)
            await call(d.offboard.set_position_ned(PositionNedYaw(n, e, -5.0, 0.0)))
            await until(d, lambda: _still(d), 15.0, "stopped")
            await stop_and_land(d)

    run(scenario(), 110.0)


@pytest.mark.timeout(120)
def test_offboard_attitude_rate_yaws_at_the_commanded_rate(shared: SitlProcess):
    async def scenario() -> None:
        async with connected(shared, SPEED) as d:
            await takeoff(d, 5.0)
            await call(d.offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, HOVER_01)))
            await call(d.offboard.start())
            await call(d.offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, -45.0, HOVER_01)))
            await sim_sleep(d, 1.6)
            rates = await sample_for(d, 1.0, d.telemetry.attitude_angular_velocity_body)
            assert all(abs(math.degrees(r.yaw_rad_s) + 45.0) < 4.0 for r in rates), rates
            (n, e, _), _ = await ned(d)
            await call(d.offboard.set_position_ned(PositionNedYaw(n, e, -5.0, 0.0)))
            await until(d, lambda: _still(d), 15.0, "stopped")
            await stop_and_land(d)

    run(scenario(), 110.0)


async def _pos_vel(
    d: Drone, pos_ned_m: tuple[float, float, float], vel_ned_m_s: tuple[float, float, float]
) -> None:
    await call(d.offboard.set_position_velocity_ned(
        PositionNedYaw(*pos_ned_m, 0.0), VelocityNedYaw(*vel_ned_m_s, 0.0)))  # fmt: skip


@pytest.mark.timeout(120)
def test_offboard_position_velocity_ned_example(shared: SitlProcess):
    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            await call(d.action.arm())
            await call(d.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0)))
            await call(d.offboard.start())
            # As the example: up to 10 m with a 1 m/s feed-forward climb (here 5 m).
            await _pos_vel(d, (0.0, 0.0, -5.0), (0.0, 0.0, -1.0))
            await reach(d, (0.0, 0.0, -5.0), 20.0)
            # Then 8 m north with a 1 m/s feed-forward, facing north.
            await _pos_vel(d, (8.0, 0.0, -5.0), (1.0, 0.0, 0.0))
            await sim_sleep(d, 2.0)
            _, v = await ned(d)
            assert v[0] > 0.5, v  # on its way north
            # The feed-forward is a velocity along the path: held, the target is passed
            # and the position error brings it back; it ends at the target.
            await _pos_vel(d, (8.0, 0.0, -5.0), (0.0, 0.0, 0.0))
            await reach(d, (8.0, 0.0, -5.0), 25.0)
            await stop_and_land(d)

    run(scenario(), 110.0)


async def _steady_descent_m_s(d: Drone, request_m_s: float) -> tuple[float, float]:
    """Mean and peak descent speed over 1.5 s, 2 s after asking for ``request_m_s`` down."""
    await call(d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, request_m_s, 0.0)))
    await sim_sleep(d, 2.0)
    down = [v[2] for _, v in await sample_for(d, 1.5, lambda: ned(d))]
    return sum(down) / len(down), max(down)


@pytest.mark.timeout(120)
def test_offboard_descent_velocity_is_limited_by_mpc_z_vel_max_dn(shared: SitlProcess):
    async def scenario() -> None:
        async with connected(shared, SPEED) as d:
            await takeoff(d, 15.0)
            limit_m_s = await call(d.param.get_param_float("MPC_Z_VEL_MAX_DN"))
            await call(d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0)))
            await call(d.offboard.start())
            await until(d, lambda: mode_is(d, FlightMode.OFFBOARD), 3.0, "OFFBOARD")
            try:
                # Twice the limit asked for: the vehicle descends at the limit, as PX4.
                mean, peak = await _steady_descent_m_s(d, 2.0 * limit_m_s)
                assert abs(mean - limit_m_s) < 0.15 and peak < limit_m_s + 0.3, (mean, peak)
                # The limit is the parameter's: a lower one takes effect in flight.
                await call(d.param.set_param_float("MPC_Z_VEL_MAX_DN", 1.0))
                mean, peak = await _steady_descent_m_s(d, 2.0 * limit_m_s)
                assert abs(mean - 1.0) < 0.15 and peak < 1.3, (mean, peak)
            finally:
                await call(d.param.set_param_float("MPC_Z_VEL_MAX_DN", limit_m_s))
            await call(d.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0)))
            await until(d, lambda: _still(d), 10.0, "stopped")
            await stop_and_land(d)

    run(scenario(), 110.0)
