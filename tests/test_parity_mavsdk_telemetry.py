"""PX4 parity, MAVSDK Telemetry plugin: what the upstream telemetry* and highres_imu
examples read, checked against the physics of a vehicle at rest and then in the air.

One ``sitl run`` at x4 for the module (offsets 24100-24199).
"""

from __future__ import annotations

import asyncio
import math
import subprocess
from collections.abc import AsyncGenerator, AsyncIterator
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pytest
from conftest import SitlProcess
from mavsdk.asyncio.plugins.telemetry import FixType, FlightMode, LandedState
from parity_support import (
    HOME_LAT_DEG,
    HOME_LON_DEG,
    Drone,
    call,
    connected,
    land_and_disarm,
    ned,
    ready,
    run,
    sample_for,
    shared_sitl,
    takeoff,
)

PORT_OFFSET_BASE = 24100
pytestmark = pytest.mark.system
SPEED = 4.0
G_M_S2 = 9.80665
T = TypeVar("T")

shared = shared_sitl(PORT_OFFSET_BASE, SPEED)


async def first(gen: AsyncGenerator[T, None], wall_s: float = 10.0) -> T:
    """The first value a subscription yields, or fail after ``wall_s``."""
    try:
        return await asyncio.wait_for(anext(gen), wall_s)
    except TimeoutError:
        raise AssertionError(f"no value within {wall_s} s") from None
    finally:
        await gen.aclose()


def _isa_pressure_hpa(alt_amsl_m: float) -> float:
    return 1013.25 * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588


def _quat_norm(q: Any) -> float:
    return math.sqrt(q.w**2 + q.x**2 + q.y**2 + q.z**2)


@pytest.mark.timeout(90)
def test_at_rest_position_home_attitude_battery_gps_health_and_states(shared: SitlProcess):
    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            h = await d.telemetry.health()
            assert h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok
            assert h.is_magnetometer_calibration_ok and h.is_local_position_ok
            assert await d.telemetry.health_all_ok()
            home = await first(d.telemetry.subscribe_home())
            assert abs(home.latitude_deg - HOME_LAT_DEG) < 1e-5
            assert abs(home.longitude_deg - HOME_LON_DEG) < 1e-5
            pos = await first(d.telemetry.subscribe_position())
            assert abs(pos.latitude_deg - home.latitude_deg) < 1e-5  # about a metre
            assert abs(pos.absolute_altitude_m - home.absolute_altitude_m) < 0.5
            assert abs(pos.relative_altitude_m) < 0.3
            att = await first(d.telemetry.subscribe_attitude_euler())
            assert abs(att.roll_deg) < 2.0 and abs(att.pitch_deg) < 2.0  # level on the ground
            q = await first(d.telemetry.subscribe_attitude_quaternion())
            assert _quat_norm(q) == pytest.approx(1.0, abs=1e-3)
            # The quaternion and the Euler angles describe the same heading.
            yaw_q = math.degrees(math.atan2(2 * (q.w * q.z + q.x * q.y),
                                            1 - 2 * (q.y**2 + q.z**2)))  # fmt: skip
            assert abs((yaw_q - att.yaw_deg + 180) % 360 - 180) < 2.0
            bat = await first(d.telemetry.subscribe_battery())
            assert 10.0 < bat.voltage_v < 13.0, bat  # a charged 3S pack
            assert 50.0 < bat.remaining_percent <= 100.0, bat
            gps = await first(d.telemetry.subscribe_gps_info())
            assert gps.fix_type in (FixType.FIX_3D, FixType.FIX_DGPS, FixType.RTK_FLOAT,
                                    FixType.RTK_FIXED) and gps.num_satellites >= 6, gps  # fmt: skip
            assert not await d.telemetry.armed() and not await d.telemetry.in_air()
            assert await d.telemetry.landed_state() == LandedState.ON_GROUND
            assert await d.telemetry.flight_mode() == FlightMode.HOLD

    run(scenario(), 80.0)


@pytest.mark.timeout(120)
def test_in_flight_modes_states_status_text_and_battery_drain(shared: SitlProcess):
    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            modes: list[FlightMode] = []
            states: list[LandedState] = []
            texts: list[str] = []

            async def record(gen: AsyncIterator[T], into: list[T]) -> None:
                async for value in gen:
                    if not into or into[-1] != value:
                        into.append(value)

            tasks = [
                asyncio.create_task(record(d.telemetry.subscribe_flight_mode(), modes)),
                asyncio.create_task(record(d.telemetry.subscribe_landed_state(), states)),
                asyncio.create_task(_texts(d, texts)),
            ]
            try:
                bat0 = await first(d.telemetry.subscribe_battery())
                await takeoff(d, 3.0)
                bat_air = await first(d.telemetry.subscribe_battery())
                assert await d.telemetry.armed() and await d.telemetry.in_air()
                pos = await d.telemetry.position()
                assert pos.relative_altitude_m == pytest.approx(3.0, abs=0.5)
                att = await d.telemetry.attitude_euler()
                assert abs(att.roll_deg) < 5.0 and abs(att.pitch_deg) < 5.0  # hovering
                await land_and_disarm(d)
                bat1 = await first(d.telemetry.subscribe_battery())
                # Hovering draws tens of amps; on the ground, disarmed, next to nothing.
                assert bat_air.current_battery_a > 5.0, bat_air
                assert bat_air.voltage_v < bat0.voltage_v  # sag under load
                assert bat1.remaining_percent <= bat0.remaining_percent
            finally:
                for t in tasks:
                    t.cancel()
                await asyncio.gather(*tasks, return_exceptions=True)
            # The sequence telemetry_takeoff_and_land.py prints.
            assert modes[:3] == [FlightMode.HOLD, FlightMode.TAKEOFF, FlightMode.HOLD], modes
            assert FlightMode.LAND in modes, modes
            for s in (LandedState.TAKING_OFF, LandedState.IN_AIR, LandedState.LANDING):
                assert s in states, states
            assert states[-1] == LandedState.ON_GROUND, states
            assert any("Armed" in t for t in texts) and any("isarmed" in t for t in texts), texts

    run(scenario(), 110.0)


async def _texts(d: Drone, into: list[str]) -> None:
    async for st in d.telemetry.subscribe_status_text():
        into.append(st.text)


# ---- the messages PX4 streams that MAVSDK's optional getters read -------------------


@pytest.mark.timeout(60)
def test_altitude_reports_amsl_and_relative_altitude(shared: SitlProcess):
    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            home = await first(d.telemetry.subscribe_home())
            alt = await first(d.telemetry.subscribe_altitude())
            assert alt.altitude_amsl_m == pytest.approx(home.absolute_altitude_m, abs=0.5)
            assert abs(alt.altitude_relative_m) < 0.3
            assert abs(alt.altitude_local_m) < 0.3

    run(scenario(), 50.0)


@pytest.mark.timeout(90)
def test_odometry_matches_local_position_and_attitude(shared: SitlProcess):
    async def scenario() -> None:
        async with connected(shared, SPEED) as d:
            await takeoff(d, 3.0)
            odo = await first(d.telemetry.subscribe_odometry())
            (n, e, dn), _ = await ned(d)
            p = odo.position_body
            assert math.dist((p.x_m, p.y_m, p.z_m), (n, e, dn)) < 0.3, (p, (n, e, dn))
            assert _quat_norm(odo.q) == pytest.approx(1.0, abs=1e-3)
            v = odo.velocity_body
            assert math.hypot(v.x_m_s, v.y_m_s, v.z_m_s) < 0.5  # hovering
            await land_and_disarm(d)

    run(scenario(), 80.0)


@pytest.mark.timeout(60)
def test_imu_measures_specific_force_and_no_rotation_at_rest(shared: SitlProcess):
    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            samples = await sample_for(d, 1.0, lambda: first(d.telemetry.subscribe_imu()))
            acc = np.mean([[s.acceleration_frd.forward_m_s2, s.acceleration_frd.right_m_s2,
                            s.acceleration_frd.down_m_s2] for s in samples], axis=0)  # fmt: skip
            # An accelerometer at rest reads the reaction to gravity: up, (0, 0, -g) in FRD.
            assert np.allclose(acc, [0.0, 0.0, -G_M_S2], atol=0.3), acc
            gyro = samples[-1].angular_velocity_frd
            assert math.hypot(gyro.forward_rad_s, gyro.right_rad_s, gyro.down_rad_s) < 0.05
            mag = samples[-1].magnetic_field_frd
            assert 0.2 < math.hypot(mag.forward_gauss, mag.right_gauss, mag.down_gauss) < 0.7

    run(scenario(), 50.0)


@pytest.mark.timeout(60)
def test_scaled_pressure_is_the_standard_atmosphere_at_home(shared: SitlProcess):
    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            home = await first(d.telemetry.subscribe_home())
            sp = await first(d.telemetry.subscribe_scaled_pressure())
            expected = _isa_pressure_hpa(home.absolute_altitude_m)
            assert sp.absolute_pressure_hpa == pytest.approx(expected, abs=1.0), sp
            assert -20.0 < sp.temperature_deg < 45.0

    run(scenario(), 50.0)


def test_call_helper_is_bounded() -> None:
    async def never() -> None:
        await asyncio.sleep(10.0)

    with pytest.raises(TimeoutError):
        asyncio.run(call(never(), 0.05))


def _checkout_commit() -> str:
    out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                         capture_output=True, text=True, timeout=10, check=True)  # fmt: skip
    return out.stdout.strip()


@pytest.mark.timeout(60)
def test_info_version_is_px4_1_15_with_the_commit_hash_prefix(shared: SitlProcess):
    """info.get_version(), as the upstream info example prints it: PX4's release and, where
    PX4 puts its git hash, the checkout's commit."""
    commit = _checkout_commit()

    async def scenario() -> None:
        async with connected(shared, SPEED) as d:
            v = await call(d.info.get_version())
            assert (v.flight_sw_major, v.flight_sw_minor, v.flight_sw_patch) == (1, 15, 0)
            # MAVSDK shows only the hash bytes after the three it reads as PX4's vendor
            # version: a prefix of the commit (9 hex digits measured with mavsdk 4.1).
            got = v.flight_sw_git_hash
            assert len(got) >= 8 and commit.startswith(got), (got, commit)

    run(scenario(), 50.0)
