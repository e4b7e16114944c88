"""System test: a MAVSDK mission at ×20 with the default link timeouts.

MAVSDK heartbeats at 1 Hz of wall time, 20 simulated seconds apart at ×20: on the
simulation clock COM_DL_LOSS_T (10 s) would fire between two live beats. Paced runs
measure link ages on the wall clock (``sitl.clock``), so the mission completes with no
failsafe and the flight itself stays on the simulation clock.

The ×1 reference is the same vehicle in lockstep, in process: it is given the frames the
×20 vehicle received, in order, and ticked on its own clock. That is what a ×1 run is,
because pacing only decides when a tick runs, never what it computes (``tests/test_sim.py``
proves the trajectories bit-identical across pacing modes); only the ticks on which the
commands land differ, and a landing point must not depend on those.
"""

from __future__ import annotations

import asyncio
import math
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import SitlFactory, SitlProcess
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from test_failsafes_system import read_tlog

from sitl.plant import I_POS
from sitl.vehicle import SitlVehicle, VehicleConfig

PORT_OFFSET_BASE = 26500
pytestmark = pytest.mark.system

SPEED = 20.0
HOME_LAT_DEG, HOME_LON_DEG = 47.397742, 8.545594
M_PER_DEG_LAT = 111_320.0
LAST_WP_NE_M = (8.0, 6.0)
# The preflight auto-disarm is not a link timeout: it stays on the simulation clock, where
# its 10 s default is half a wall second at x20 between MAVSDK's arm and mission start.
# On the true state (SIM_EST=0): the landing points of the two runs are compared to
# 0.3 m, and on the filter each would carry its own GPS error (0.3 m RMS) sampled at
# other instants, since the commands land on other ticks; pacing is what is tested.
PARAMS = {"COM_DISARM_PRFLT": 20.0, "SIM_EST": 0}  # its maximum: one wall second
# Said by the vehicle when any failsafe fires (docs/autopilot.md, Failsafes).
FAILSAFE_WORDS = ("link lost", "signal lost", "control lost", "Failsafe")


def _latlon(north_m: float, east_m: float) -> tuple[float, float]:
    lat = HOME_LAT_DEG + north_m / M_PER_DEG_LAT
    lon = HOME_LON_DEG + east_m / (M_PER_DEG_LAT * math.cos(math.radians(HOME_LAT_DEG)))
    return lat, lon


async def _fly_mission(sp: SitlProcess) -> tuple[float, float, float]:
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{sp.api_port}")
        system = await asyncio.wait_for(sdk.first_autopilot(timeout_s=20.0), 25.0)
        assert system is not None, "no autopilot discovered"
        action, mission = ActionAsync(system), MissionAsync(system)
        telemetry = TelemetryAsync(system)
        try:
            t0 = time.monotonic()
            while not (await telemetry.health()).is_armable:
                assert time.monotonic() - t0 < 20.0, "never armable"
                await asyncio.sleep(0.05)
            items = []
            for (north, east), act in (
                ((8.0, 0.0), None),
                (LAST_WP_NE_M, MissionItem.VehicleAction.LAND),
            ):
                lat, lon = _latlon(north, east)
                items.append(
                    MissionItem(
                        latitude_deg=lat,
                        longitude_deg=lon,
                        relative_altitude_m=3.0,
                        speed_m_s=4.0,
                        is_fly_through=False,
                        acceptance_radius_m=1.0,
                        vehicle_action=act,
                    )
                )
            await asyncio.wait_for(mission.set_return_to_launch_after_mission(False), 10.0)
            await asyncio.wait_for(mission.upload_mission(MissionPlan(items)), 15.0)
            await asyncio.wait_for(action.set_takeoff_altitude(3.0), 10.0)
            await asyncio.wait_for(action.arm(), 10.0)
            await asyncio.wait_for(mission.start_mission(), 10.0)
            t0 = time.monotonic()
            while await telemetry.armed() or not await mission.is_mission_finished():
                assert time.monotonic() - t0 < 60.0, "mission not flown, landed, disarmed"
                await asyncio.sleep(0.05)
            pv = await telemetry.position_velocity_ned()
            p = pv.position
            return (p.north_m, p.east_m, p.down_m)
        finally:
            for plugin in (action, mission, telemetry):
                plugin.destroy()


def _lockstep_reference(received: list, sim_s: float = 120.0) -> np.ndarray:
    """Fly the frames the sped-up vehicle received, in order, on a lockstep vehicle.

    GCS heartbeats are left out: with none heard the link failsafe cannot fire, so the
    reference depends on nothing but the commands and the mission.
    """
    vehicle = SitlVehicle(VehicleConfig(params=PARAMS))
    peer = ("api", ("127.0.0.1", 14540))
    for _ in range(25):  # 0.1 s for a first estimate and a GPS fix
        vehicle.step()
    for msg in received:
        if msg.get_type() != "HEARTBEAT":
            vehicle.receive(msg.get_msgbuf(), peer)
            vehicle.step()
    armed_once = False
    for _ in range(round(sim_s / 0.004)):
        armed = vehicle.autopilot.status().armed
        armed_once |= armed
        if armed_once and not armed:
            return vehicle.state[I_POS].copy()
        vehicle.step()
    raise AssertionError(f"the lockstep reference did not land and disarm within {sim_s} s")


@pytest.mark.timeout(180)
def test_mavsdk_mission_at_x20_has_no_failsafe_and_lands_where_the_lockstep_run_lands(
    sitl_factory: SitlFactory, tmp_path: Path
):
    log = tmp_path / "x20.tlog"
    # MAVSDK talks to the API link; --log alone records the ground-station link only.
    sp = sitl_factory(speed=SPEED, params=PARAMS, extra=["--log", str(log), "--log-links", "all"])
    fast_ned = asyncio.run(asyncio.wait_for(_fly_mission(sp), 120.0))
    sp.stop()
    assert not [line for line in sp.output if "warning" in line], sp.output

    frames = read_tlog(log.with_name("x20.api.tlog"))  # what MAVSDK sent and was sent
    said = [
        f.msg.text
        for f in [*frames, *read_tlog(log)]  # texts go to every link: both logs must agree
        if f.sent and f.msg.get_type() == "STATUSTEXT"
    ]
    assert not [t for t in said if any(w in t for w in FAILSAFE_WORDS)], said
    assert any("Landing detected" in t or "Disarmed" in t for t in said), said
    # How far apart (simulated) MAVSDK's beats came: 20 s when the vehicle keeps x20, less
    # on a machine too busy for it. Printed, not asserted (``pytest -s``).
    beats = [f.sim_t_s for f in frames if not f.sent and f.msg.get_type() == "HEARTBEAT"]
    print(f"MAVSDK heartbeat gaps at x{SPEED:g} (simulated s): {np.round(np.diff(beats), 2)}")

    ref_ned = _lockstep_reference([f.msg for f in frames if not f.sent])
    assert math.hypot(ref_ned[0] - LAST_WP_NE_M[0], ref_ned[1] - LAST_WP_NE_M[1]) < 1.0, ref_ned
    print(f"landed at x{SPEED:g} {np.round(fast_ned, 3)}, lockstep {np.round(ref_ned, 3)}")
    assert math.dist(fast_ned, ref_ned) < 0.3, (fast_ned, ref_ned)
