"""PX4 parity, MAVSDK Mission and MissionRaw plugins: the upstream mission.py (v4 and
classic) and mission_raw.py calls, each checked by where the vehicle flew.

One ``sitl run`` at x4 for the module (offsets 24200-24299); every test ends on the
ground, disarmed.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from typing import Any

import pytest
from conftest import SitlProcess
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync, MavlinkMessage
from mavsdk.asyncio.plugins.mission import MissionError, MissionItem, MissionPlan, MissionResult
from mavsdk.asyncio.plugins.mission_raw import MissionItem as RawItem
from mavsdk.asyncio.plugins.mission_raw import MissionRawError, MissionRawResult
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState
from parity_support import (
    Drone,
    call,
    disarmed,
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

PORT_OFFSET_BASE = 24200
pytestmark = pytest.mark.system
SPEED = 4.0
ALT_M = 5.0

shared = shared_sitl(PORT_OFFSET_BASE, SPEED)


def waypoints(points_ne_m: list[tuple[float, float]], **kwargs: Any) -> list[MissionItem]:
    items = []
    for north, east in points_ne_m:
        lat, lon = latlon(north, east)
        fields: dict[str, Any] = dict(latitude_deg=lat, longitude_deg=lon,
                                      relative_altitude_m=ALT_M, speed_m_s=5.0,
                                      is_fly_through=False, acceptance_radius_m=1.0)  # fmt: skip
        fields.update(kwargs)
        items.append(MissionItem(**fields))
    return items


def assert_same_items(got: list[MissionItem], sent: list[MissionItem]) -> None:
    assert len(got) == len(sent)
    for g, s in zip(got, sent, strict=True):
        assert g.latitude_deg == pytest.approx(s.latitude_deg, abs=1e-7)
        assert g.longitude_deg == pytest.approx(s.longitude_deg, abs=1e-7)
        assert g.relative_altitude_m == pytest.approx(s.relative_altitude_m, abs=1e-3)
        assert g.speed_m_s == pytest.approx(s.speed_m_s, abs=1e-3)
        assert g.is_fly_through == s.is_fly_through
        assert g.acceptance_radius_m == pytest.approx(s.acceptance_radius_m, abs=1e-3)
        assert g.vehicle_action == s.vehicle_action


class Track:
    """The closest the vehicle came to each of a list of points, sampled in the background."""

    def __init__(self, d: Drone, points_ne_m: list[tuple[float, float]]) -> None:
        self.closest_m = [math.inf] * len(points_ne_m)
        self._points = points_ne_m
        self._task = asyncio.create_task(self._run(d))

    async def _run(self, d: Drone) -> None:
        while True:
            (n, e, _), _ = await ned(d)
            for i, (pn, pe) in enumerate(self._points):
                self.closest_m[i] = min(self.closest_m[i], math.hypot(n - pn, e - pe))
            await asyncio.sleep(0.01)

    async def stop(self) -> None:
        self._task.cancel()
        await asyncio.gather(self._task, return_exceptions=True)


async def _stopped_and_holding(d: Drone) -> tuple[float, float, float]:
    """After a pause: the vehicle brakes and then holds its position (< 0.5 m over 2 s)."""
    await sim_sleep(d, 5.0)
    (n0, e0, d0), _ = await ned(d)
    held = await sample_for(d, 2.0, lambda: ned(d))
    assert max(math.dist(p, (n0, e0, d0)) for p, _ in held) < 0.5
    return n0, e0, d0


@pytest.mark.timeout(150)
def test_mission_example_upload_download_pause_resume_finish_and_return(shared: SitlProcess):
    square = [(12.0, 0.0), (12.0, 12.0), (0.0, 12.0), (4.0, 4.0)]

    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            items = waypoints(square)
            await call(d.mission.set_return_to_launch_after_mission(True))
            await call(d.mission.upload_mission(MissionPlan(items)))
            plan = await call(d.mission.download_mission())
            assert_same_items(plan.mission_items, items)
            assert await call(d.mission.get_return_to_launch_after_mission())

            progress: list[tuple[int, int]] = []
            paused = asyncio.Event()

            async def watch() -> None:
                async for p in d.mission.subscribe_mission_progress():
                    progress.append((p.current, p.total))
                    if p.current == 2:
                        paused.set()

            watcher = asyncio.create_task(watch())
            track = Track(d, square)
            try:
                # As the example: arm and start from the ground; the mission takes off.
                await call(d.action.set_takeoff_altitude(3.0))
                await call(d.action.arm())
                await call(d.mission.start_mission())
                await until(d, lambda: mode_is(d, FlightMode.MISSION), 3.0, "MISSION mode")
                await asyncio.wait_for(paused.wait(), 60.0)
                await call(d.mission.pause_mission())
                await until(d, lambda: mode_is(d, FlightMode.HOLD), 3.0, "HOLD on pause")
                n, e, _ = await _stopped_and_holding(d)
                # Paused on the leg to the third waypoint: neither there nor back at the start.
                assert math.hypot(n - 0.0, e - 12.0) > 1.0 and math.hypot(n, e) > 3.0, (n, e)
                assert (await call(d.mission.mission_progress())).current == 2
                await call(d.mission.start_mission())  # resume
                await until(d, lambda: d.mission.is_mission_finished(), 60.0, "mission finished")
                await until(d, lambda: disarmed(d), 80.0, "returned, landed and disarmed")
            finally:
                watcher.cancel()
                await asyncio.gather(watcher, return_exceptions=True)
                await track.stop()
            assert all(c < 1.5 for c in track.closest_m), track.closest_m  # every waypoint
            (n, e, dn), _ = await ned(d)
            assert math.hypot(n, e) < 1.0 and abs(dn) < 0.3  # the return landed at home
            # Up to completion (current == total) the progress only moves forward.
            done = progress.index((len(items), len(items)))
            currents = [c for c, _ in progress[: done + 1]]
            assert currents == sorted(currents) and {0, 1, 2, 3} <= set(currents), progress

    run(scenario(), 140.0)


@pytest.mark.timeout(150)
def test_set_current_item_skips_ahead_then_clear_leaves_no_mission(shared: SitlProcess):
    pts = [(15.0, 15.0), (15.0, -15.0), (0.0, -15.0), (0.0, 15.0)]

    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            await call(d.mission.set_return_to_launch_after_mission(False))
            await call(d.mission.upload_mission(MissionPlan(waypoints(pts))))
            await takeoff(d, ALT_M)
            await call(d.mission.set_current_mission_item(2))
            track = Track(d, pts)
            try:
                await call(d.mission.start_mission())

                async def at_item_2() -> bool:
                    (n, e, _), _ = await ned(d)
                    return math.hypot(n - 0.0, e + 15.0) < 1.0

                await until(d, at_item_2, 30.0, "item 2 reached")
                await until(d, lambda: d.mission.is_mission_finished(), 40.0, "finished")
            finally:
                await track.stop()
            # Skipped: items 0 and 1 (15 m north) never approached; 2 and 3 flown.
            assert track.closest_m[0] > 10.0 and track.closest_m[1] > 10.0, track.closest_m
            assert track.closest_m[2] < 1.0 and track.closest_m[3] < 1.5, track.closest_m

            await call(d.mission.clear_mission())
            try:
                left = (await call(d.mission.download_mission())).mission_items
            except MissionError as exc:
                assert exc.result == MissionResult.NO_MISSION_AVAILABLE
                left = []
            assert left == []
            await call(d.action.land())
            await until(d, lambda: disarmed(d), 60.0, "landed")

    run(scenario(), 140.0)


Params4 = tuple[float, float, float, float]


def _raw(seq: int, command: int, north_m: float, east_m: float, z_m: float, *,
         frame: int = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
         params: Params4 = (0.0, 1.0, 0.0, math.nan)) -> RawItem:  # fmt: skip
    lat, lon = latlon(north_m, east_m)
    x, y = (round(lat * 1e7), round(lon * 1e7)) if frame != mav.MAV_FRAME_MISSION else (0, 0)
    return RawItem(seq, frame, command, 1 if seq == 0 else 0, 1, *params, x, y, z_m,
                   mav.MAV_MISSION_TYPE_MISSION)  # fmt: skip


def _raw_fields(item: RawItem) -> tuple[Any, ...]:
    params = tuple("nan" if math.isnan(p) else round(p, 5)
                   for p in (item.param1, item.param2, item.param3, item.param4))  # fmt: skip
    return (item.seq, item.frame, item.command, item.autocontinue, params, item.x, item.y,
            round(item.z, 4), item.mission_type)  # fmt: skip


def _raw_mission() -> list[RawItem]:
    return [
        _raw(0, mav.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 4.0, params=(0.0, 0.0, 0.0, math.nan)),
        _raw(1, mav.MAV_CMD_NAV_WAYPOINT, 10.0, 0.0, 4.0),
        _raw(
            2,
            mav.MAV_CMD_DO_CHANGE_SPEED,
            0.0,
            0.0,
            0.0,
            frame=mav.MAV_FRAME_MISSION,
            params=(1.0, 3.0, -1.0, 0.0),
        ),
        _raw(3, mav.MAV_CMD_NAV_WAYPOINT, 10.0, 10.0, 4.0),
        _raw(4, mav.MAV_CMD_NAV_WAYPOINT, 0.0, 10.0, 4.0),
        _raw(5, mav.MAV_CMD_NAV_LAND, 0.0, 10.0, 0.0, params=(0.0, 0.0, 0.0, math.nan)),
    ]


class Progress:
    """MissionRaw progress (MAVLink seq) collected in the background."""

    def __init__(self, d: Drone) -> None:
        self.seen: list[int] = [-1]
        self._task = asyncio.create_task(self._run(d))

    async def _run(self, d: Drone) -> None:
        async for p in d.mission_raw.subscribe_mission_progress():
            self.seen.append(p.current)

    async def stop(self) -> None:
        self._task.cancel()
        await asyncio.gather(self._task, return_exceptions=True)


async def _mid_leg_4_speeds(d: Drone, progress: Progress) -> list[float]:
    """Horizontal speeds over 0.5 s half way along the 10 m leg to item 4 (north 10 -> 0)."""

    async def mid_leg_4() -> bool:
        (n, _, _), _ = await ned(d)
        return progress.seen[-1] == 4 and n < 6.5

    await until(d, mid_leg_4, 40.0, "half way along the leg to item 4")
    return [math.hypot(v[0], v[1]) for _, v in await sample_for(d, 0.5, lambda: ned(d))]


def _about_3_m_s(speeds: list[float]) -> bool:
    """3 m/s from DO_CHANGE_SPEED, told apart from the 5 m/s cruise (the speed still
    swings a little after the corner at item 3)."""
    return 2.0 < sum(speeds) / len(speeds) < 3.6 and max(speeds) < 4.2


@pytest.mark.timeout(150)
def test_mission_raw_upload_download_equal_fly_pause_resume_and_clear(shared: SitlProcess):
    items = _raw_mission()

    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            await call(d.mission_raw.upload_mission(items))
            got = await call(d.mission_raw.download_mission())
            assert [_raw_fields(i) for i in got] == [_raw_fields(i) for i in items]
            progress = Progress(d)
            try:
                await call(d.action.arm())
                await call(d.mission_raw.start_mission())
                # The legs after DO_CHANGE_SPEED fly at its 3 m/s, not the 5 m/s cruise.
                speeds = await _mid_leg_4_speeds(d, progress)
                assert _about_3_m_s(speeds), speeds
                await call(d.mission_raw.pause_mission())
                await until(d, lambda: mode_is(d, FlightMode.HOLD), 3.0, "HOLD on pause")
                n, _, _ = await _stopped_and_holding(d)
                assert 1.0 < n < 6.5, n  # stopped on the leg
                await call(d.mission_raw.start_mission())
                await until(d, lambda: disarmed(d), 60.0, "landed by the mission's NAV_LAND")
                assert await call(d.mission_raw.is_mission_finished())
            finally:
                await progress.stop()
            (n, e, dn), _ = await ned(d)
            assert math.hypot(n - 0.0, e - 10.0) < 1.0 and abs(dn) < 0.3, (n, e, dn)
            seen = progress.seen
            assert {1, 3, 4, 5} <= set(seen) and seen == sorted(seen), seen

            await call(d.mission_raw.clear_mission())
            try:
                left = await call(d.mission_raw.download_mission())
            except MissionRawError as exc:
                assert exc.result == MissionRawResult.NO_MISSION_AVAILABLE
                left = []
            assert left == []

    run(scenario(), 140.0)


@pytest.mark.timeout(150)
def test_mission_speed_change_survives_pause_and_resume(shared: SitlProcess):
    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            await call(d.mission_raw.upload_mission(_raw_mission()))
            progress = Progress(d)
            try:
                await call(d.action.arm())
                await call(d.mission_raw.start_mission())

                async def on_leg_3() -> bool:
                    return progress.seen[-1] == 3

                await until(d, on_leg_3, 40.0, "on the leg to item 3")
                await call(d.mission_raw.pause_mission())
                await _stopped_and_holding(d)
                await call(d.mission_raw.start_mission())
                speeds = await _mid_leg_4_speeds(d, progress)
                assert _about_3_m_s(speeds), speeds
            finally:
                await progress.stop()

    run(scenario(), 140.0)


def _land_start_over_gcs_link(sp: SitlProcess, wall_s: float = 10.0) -> tuple[int, list[str]]:
    """MAVProxy's ``land``: DO_LAND_START in a COMMAND_LONG to component 0, on the GCS
    link. Returns the ACK's result and the STATUSTEXTs that came with it."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{sp.gcs_port}", source_system=255,
                                      source_component=190)  # fmt: skip
    try:
        assert conn.wait_heartbeat(timeout=wall_s) is not None, "no heartbeat on the GCS link"
        conn.mav.command_long_send(sp.sysid, 0, mav.MAV_CMD_DO_LAND_START, 0, 0, 0, 0, 0, 0, 0, 0)
        texts: list[str] = []
        deadline = time.monotonic() + wall_s
        while time.monotonic() < deadline:
            m = conn.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=1.0)
            if m is None:
                continue
            if m.get_type() == "STATUSTEXT":
                texts.append(m.text)
            elif m.command == mav.MAV_CMD_DO_LAND_START:
                # The refusal's reason follows its ACK at once.
                extra = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=1.0)
                return int(m.result), texts + ([extra.text] if extra is not None else [])
        raise AssertionError("no COMMAND_ACK for DO_LAND_START")
    finally:
        conn.close()


def _landing_mission() -> list[RawItem]:
    # Out north to 30 m and east; the landing sequence (marker at 3) comes back to (0, 10).
    return [
        _raw(0, mav.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 4.0, params=(0.0, 0.0, 0.0, math.nan)),
        _raw(1, mav.MAV_CMD_NAV_WAYPOINT, 30.0, 0.0, 4.0),
        _raw(2, mav.MAV_CMD_NAV_WAYPOINT, 30.0, 10.0, 4.0),
        _raw(
            3,
            mav.MAV_CMD_DO_LAND_START,
            0.0,
            0.0,
            0.0,
            frame=mav.MAV_FRAME_MISSION,
            params=(0.0, 0.0, 0.0, 0.0),
        ),
        _raw(4, mav.MAV_CMD_NAV_WAYPOINT, 0.0, 10.0, 4.0),
        _raw(5, mav.MAV_CMD_NAV_LAND, 0.0, 10.0, 0.0, params=(0.0, 0.0, 0.0, math.nan)),
    ]


@pytest.mark.timeout(150)
def test_do_land_start_jumps_to_the_landing_sequence_and_lands_there(shared: SitlProcess):
    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            await call(d.mission_raw.upload_mission(_landing_mission()))
            progress = Progress(d)
            north_max = [0.0]
            try:
                await call(d.action.arm())
                await call(d.mission_raw.start_mission())

                async def out_on_leg_1() -> bool:
                    (n, _, _), _ = await ned(d)
                    return progress.seen[-1] == 1 and n > 6.0

                await until(d, out_on_leg_1, 40.0, "flying out on the leg to item 1")
                result, texts = await asyncio.to_thread(_land_start_over_gcs_link, shared)
                assert result == mav.MAV_RESULT_ACCEPTED, (result, texts)

                async def down() -> bool:
                    (n, _, _), _ = await ned(d)
                    north_max[0] = max(north_max[0], n)
                    return await disarmed(d)

                await until(d, down, 60.0, "landed by the landing sequence")
                assert await mode_is(d, FlightMode.MISSION) or await disarmed(d)
            finally:
                await progress.stop()
            # Items 1 and 2 were never reached: it turned back, and landed at item 5.
            assert 2 not in progress.seen, progress.seen
            assert {4, 5} <= set(progress.seen), progress.seen
            assert north_max[0] < 25.0, north_max[0]
            (n, e, dn), _ = await ned(d)
            assert math.hypot(n, e - 10.0) < 1.0 and abs(dn) < 0.3, (n, e, dn)

    run(scenario(), 140.0)


@pytest.mark.timeout(90)
def test_do_land_start_without_a_landing_sequence_is_refused_with_the_reason(shared: SitlProcess):
    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            no_landing = [
                _raw(0, mav.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 4.0, params=(0.0, 0.0, 0.0, math.nan)),
                _raw(1, mav.MAV_CMD_NAV_WAYPOINT, 10.0, 0.0, 4.0),
            ]
            await call(d.mission_raw.upload_mission(no_landing))
            mode_before = await d.telemetry.flight_mode()
            result, texts = await asyncio.to_thread(_land_start_over_gcs_link, shared)
            assert result == mav.MAV_RESULT_DENIED, (result, texts)
            assert any("no landing sequence" in t for t in texts), texts
            await sim_sleep(d, 1.0)
            assert await d.telemetry.flight_mode() == mode_before
            assert not await d.telemetry.armed()
            await call(d.mission_raw.clear_mission())

    run(scenario(), 80.0)


async def _arm_as_a_ground_station(d: Drone, sysid: int) -> int:
    """ARM_DISARM sent as it is, as QGroundControl's arm does, through MAVSDK's MavlinkDirect;
    returns the ACK's result. (MAVSDK's ``action.arm()`` first switches PX4 out of MISSION
    into HOLD, so with it no vehicle, PX4 included, takes off into the mission.)"""
    direct = MavlinkDirectAsync(d.system)
    try:
        fields = {"target_system": sysid, "target_component": 1,
                  "command": mav.MAV_CMD_COMPONENT_ARM_DISARM, "confirmation": 0,
                  "param1": 1.0, "param2": 0.0, "param3": 0.0, "param4": 0.0,
                  "param5": 0.0, "param6": 0.0, "param7": 0.0}  # fmt: skip
        msg = MavlinkMessage(message_name="COMMAND_LONG", target_system_id=sysid,
                             target_component_id=1, fields_json=json.dumps(fields))  # fmt: skip
        ack = await call(direct.send_command(msg))
        return int(json.loads(ack.fields_json)["result"])
    finally:
        direct.destroy()


@pytest.mark.timeout(150)
def test_mission_started_while_disarmed_takes_off_into_it_when_armed(shared: SitlProcess):
    """As PX4: AUTO.MISSION is accepted on the ground while disarmed and the vehicle stays
    there; arming in it with a valid mission takes off into the mission."""
    pts = [(10.0, 0.0), (10.0, 10.0)]

    async def scenario() -> None:
        async with ready(shared, SPEED) as d:
            await call(d.mission.set_return_to_launch_after_mission(False))
            land = MissionItem.VehicleAction.LAND
            items = waypoints(pts[:1]) + waypoints(pts[1:], vehicle_action=land)
            await call(d.mission.upload_mission(MissionPlan(items)))
            await call(d.mission.start_mission())
            await until(d, lambda: mode_is(d, FlightMode.MISSION), 3.0, "MISSION mode")
            # Disarmed in MISSION: nothing moves and the mission has not begun.
            on_ground = await sample_for(d, 2.0, lambda: ned(d))
            first_p = on_ground[0][0]
            assert all(abs(p[2]) < 0.2 and math.dist(p, first_p) < 0.2 for p, _ in on_ground)
            assert not await d.telemetry.armed()
            assert await d.telemetry.landed_state() == LandedState.ON_GROUND
            track = Track(d, pts)
            heights: list[float] = []

            async def finished() -> bool:
                (_, _, dn), _ = await ned(d)
                heights.append(-dn)
                return await d.mission.is_mission_finished()

            try:
                # Arming alone, no take-off command: the mission takes off.
                assert await _arm_as_a_ground_station(d, shared.sysid) == mav.MAV_RESULT_ACCEPTED
                await until(d, finished, 60.0, "mission finished")
                await until(d, lambda: disarmed(d), 60.0, "landed at the mission's last item")
            finally:
                await track.stop()
            assert all(c < 1.5 for c in track.closest_m), track.closest_m
            assert max(heights, default=0.0) > ALT_M - 0.5, max(heights, default=0.0)
            (n, e, dn), _ = await ned(d)
            assert math.hypot(n - 10.0, e - 10.0) < 1.0 and abs(dn) < 0.3, (n, e, dn)

    run(scenario(), 140.0)
