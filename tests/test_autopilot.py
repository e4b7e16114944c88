"""Autopilot mode logic, missions and failsafes against a point-mass stand-in vehicle.

The stand-in tracks position setpoints through a first-order velocity lag, which is
enough to exercise the mode logic; the real flight stack is tested elsewhere.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.frames import euler_to_quat, quat_to_euler
from controllers.setpoints import (
    AttitudeSetpoint,
    RateSetpoint,
    Setpoint,
    TrajectorySetpoint,
    VehicleEstimate,
)
from sitl.autopilot import (
    MISSION_STATE_ACTIVE,
    MISSION_STATE_COMPLETE,
    MISSION_STATE_NO_MISSION,
    MISSION_STATE_NOT_STARTED,
    Autopilot,
    AuxTelemetry,
)
from sitl.geo import LocalTangentPlane
from sitl.vehicle_api import FlightMode, GeoPoint, LandedState, MissionItem

HOME = GeoPoint(47.397742, 8.545594, 488.0)
DT = 0.004
HOVER = 0.4


class PointMass:
    """Vehicle stand-in: velocity follows a commanded velocity with a 0.25 s lag."""

    tau_s = 0.25
    kp_pos = 1.5

    def __init__(self, ground_down_m: float = 0.0) -> None:
        self.ground = ground_down_m
        self.pos = np.array([0.0, 0.0, ground_down_m])
        self.vel = np.zeros(3)
        self.yaw = 0.0
        self.thrust = 0.0

    def step(self, sp: Setpoint | None, dt: float) -> None:
        on_ground = self.pos[2] >= self.ground - 1e-9
        if sp is None:
            v_cmd = np.array([0.0, 0.0, 5.0])
            self.thrust = 0.0
        elif isinstance(sp, TrajectorySetpoint):
            v_cmd = np.zeros(3)
            vel_ff = np.zeros(3) if sp.vel_ned_m_s is None else np.asarray(sp.vel_ned_m_s)
            for i in range(3):
                p = sp.pos_ned_m[i]
                ff = vel_ff[i] if math.isfinite(vel_ff[i]) else 0.0
                v_cmd[i] = ff + self.kp_pos * (p - self.pos[i]) if math.isfinite(p) else ff
            if sp.tilt_rp_rad is not None:
                v_cmd[:2] = 0.0
            if sp.yaw_rad is not None:
                self.yaw = sp.yaw_rad
            pushing_down = v_cmd[2] > 0 and on_ground
            self.thrust = 0.05 if pushing_down else HOVER - 0.05 * (v_cmd[2] - self.vel[2])
        elif isinstance(sp, AttitudeSetpoint):
            self.thrust = sp.thrust_01
            v_cmd = np.array([0.0, 0.0, -(sp.thrust_01 - HOVER) * 10.0])
            self.yaw = quat_to_euler(list(sp.q_wxyz))[2]
        else:
            self.thrust = sp.thrust_01
            v_cmd = np.array([0.0, 0.0, 1.0 if sp.thrust_01 < 0.1 else 0.0])
        self.vel += (v_cmd - self.vel) * (dt / self.tau_s)
        self.pos += self.vel * dt
        if self.pos[2] > self.ground:
            self.pos[2] = self.ground
            self.vel[2] = min(self.vel[2], 0.0)
            self.vel[:2] = 0.0

    def estimate(self, t_s: float) -> VehicleEstimate:
        return VehicleEstimate(
            t_s=t_s,
            pos_ned_m=self.pos.copy(),
            vel_ned_m_s=self.vel.copy(),
            q_wxyz=euler_to_quat(0.0, 0.0, self.yaw),
            rate_frd_rad_s=np.zeros(3),
        )


class Sim:
    """Lockstep loop: autopilot tick, then the stand-in vehicle, at 250 Hz."""

    def __init__(self, params: dict[str, float] | None = None, dt: float = DT) -> None:
        self.ap = Autopilot(HOME, params or {})
        self.veh = PointMass()
        self.aux = AuxTelemetry()
        self.dt = dt
        self.k = 0
        self.sp: Setpoint | None = None
        self.events: list[tuple[str, int, str]] = []
        self.gcs_period_s: float | None = None
        self.stick: tuple[float, float, float, float] | None = None
        self.offboard: Setpoint | None = None
        self.stream_period_s = 0.05
        self.tick()

    @property
    def t(self) -> float:
        return self.k * self.dt

    def tick(self) -> None:
        t = self.t
        if self.gcs_period_s is not None and (self.k % round(self.gcs_period_s / self.dt)) == 0:
            self.ap.gcs_heartbeat(t)
        if self.stick is not None and self.k % 10 == 0:
            self.ap.manual_input(*self.stick, t)
        if self.offboard is not None and self.k % round(self.stream_period_s / self.dt) == 0:
            self.ap.offboard_setpoint(self.offboard, t)
        self.aux.thrust_cmd_01 = self.veh.thrust
        self.sp = self.ap.tick(t, self.veh.estimate(t), self.aux)
        self.events += self.ap.pop_events()
        self.veh.step(self.sp, self.dt)
        self.k += 1

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / self.dt)):
            self.tick()

    def run_until(self, cond: Callable[[], bool], timeout_s: float) -> float:
        for _ in range(round(timeout_s / self.dt)):
            if cond():
                return self.t
            self.tick()
        raise AssertionError(f"condition not met within {timeout_s} s (t={self.t:.3f})")

    def texts(self) -> list[str]:
        return [text for kind, _, text in self.events if kind == "statustext"]

    def reached(self) -> list[int]:
        return [int(text) for kind, _, text in self.events if kind == "mission_item_reached"]

    def takeoff_to_hold(self, alt_m: float | None = None) -> None:
        assert self.ap.arm(self.t).ok
        assert self.ap.takeoff(self.t, alt_m).ok
        self.run_until(lambda: self.ap.status().mode is FlightMode.AUTO_LOITER, 30.0)
        self.run(1.0)


def _height(sim: Sim) -> float:
    return -float(sim.veh.pos[2])


def _wp(seq: int, north_m: float, east_m: float, alt_m: float, **kw: float) -> MissionItem:
    g = LocalTangentPlane(HOME).to_geo([north_m, east_m, 0.0])
    hold = kw.get("hold_s", 0.0)
    radius = kw.get("radius_m", 1.0)
    return MissionItem(
        seq, 16, (hold, radius, 0.0, math.nan), g.lat_deg, g.lon_deg, alt_m, alt_relative=True
    )


def _item(seq: int, cmd: int, params: tuple[float, float, float, float]) -> MissionItem:
    return MissionItem(seq, cmd, params, math.nan, math.nan, math.nan)


# ------------------------------------------------------------------- arming --
def test_arming_denied_without_3d_gps_fix() -> None:
    sim = Sim()
    sim.aux.gps_fix_type = 2
    sim.tick()
    result = sim.ap.arm(sim.t)
    assert not result.ok and "GPS" in result.reason
    assert ("statustext", 2, result.reason) in sim.ap.pop_events()
    assert not sim.ap.status().armed


def test_arming_denied_when_gps_blocked_by_sim_param() -> None:
    sim = Sim({"SIM_GPS_BLOCK": 1.0})
    assert not sim.ap.arm(sim.t).ok
    assert sim.ap.status().gps_fix_type == 0


def test_arming_denied_when_battery_critical() -> None:
    sim = Sim()
    sim.aux.battery_remaining_pct = 6.0
    sim.tick()
    result = sim.ap.arm(sim.t)
    assert not result.ok and "battery" in result.reason
    assert not sim.ap.status().prearm_ok


def test_arming_denied_in_modes_that_cannot_arm() -> None:
    sim = Sim()
    assert sim.ap.set_mode(FlightMode.AUTO_MISSION, sim.t).reason  # no mission: mode refused
    assert sim.ap.set_mode(FlightMode.POSCTL, sim.t).ok  # disarmed: allowed, arming checks sticks
    result = sim.ap.arm(sim.t)
    assert not result.ok and "manual control" in result.reason
    sim.stick = (0.0, 0.0, 0.5, 0.0)
    sim.run(0.1)
    assert sim.ap.arm(sim.t).ok


def test_disarm_refused_in_air_unless_forced() -> None:
    sim = Sim()
    sim.takeoff_to_hold()
    refused = sim.ap.disarm(sim.t)
    assert not refused.ok and "not landed" in refused.reason
    assert sim.ap.status().armed
    assert sim.ap.disarm(sim.t, force=True).ok
    assert not sim.ap.status().armed
    sim.tick()
    assert sim.sp is None


def test_auto_disarm_after_com_disarm_prflt_without_takeoff() -> None:
    sim = Sim()
    assert sim.ap.arm(sim.t).ok
    armed_at = sim.t
    t_disarm = sim.run_until(lambda: not sim.ap.status().armed, 15.0)
    assert t_disarm - armed_at == pytest.approx(10.0, abs=DT + 1e-9)


# ------------------------------------------------------- takeoff and hold --
def test_takeoff_climbs_to_mis_takeoff_alt_then_loiters() -> None:
    sim = Sim()
    assert sim.ap.arm(sim.t).ok
    assert sim.ap.takeoff(sim.t).ok
    sim.tick()
    assert sim.ap.status().landed_state is LandedState.TAKEOFF
    assert sim.ap.status().mode is FlightMode.AUTO_TAKEOFF
    sim.run_until(lambda: sim.ap.status().mode is FlightMode.AUTO_LOITER, 20.0)
    assert sim.ap.status().landed_state is LandedState.IN_AIR
    sim.run(5.0)
    assert _height(sim) == pytest.approx(2.5, abs=0.1)
    assert np.linalg.norm(sim.veh.pos[:2]) < 0.05
    assert sim.ap.status().armed  # no auto-disarm while holding in the air


def test_takeoff_with_explicit_altitude_and_climb_speed_limit() -> None:
    sim = Sim()
    assert sim.ap.arm(sim.t).ok
    assert sim.ap.takeoff(sim.t, 6.0).ok
    climb_rates = []
    while sim.ap.status().mode is FlightMode.AUTO_TAKEOFF and sim.t < 30:
        sim.tick()
        if isinstance(sim.sp, TrajectorySetpoint) and sim.sp.vel_ned_m_s is not None:
            climb_rates.append(-sim.sp.vel_ned_m_s[2])
    sim.run(4.0)
    assert _height(sim) == pytest.approx(6.0, abs=0.1)
    assert max(climb_rates) <= 1.5 + 1e-9  # MPC_TKO_SPEED
    assert max(climb_rates) > 1.4


def test_takeoff_denied_when_disarmed_or_with_bad_altitude() -> None:
    sim = Sim()
    assert not sim.ap.takeoff(sim.t).ok
    assert sim.ap.arm(sim.t).ok
    assert not sim.ap.takeoff(sim.t, -3.0).ok
    assert sim.ap.status().mode is FlightMode.AUTO_LOITER


def test_hold_keeps_position_latched_at_mode_entry() -> None:
    sim = Sim()
    sim.takeoff_to_hold()
    sim.ap.reposition(LocalTangentPlane(HOME).to_geo([10.0, 0.0, -2.5]), None, sim.t)
    sim.run(1.0)
    assert sim.ap.set_mode(FlightMode.AUTO_LOITER, sim.t).ok
    assert sim.ap.set_mode(FlightMode.AUTO_RTL, sim.t).ok
    sim.run(0.5)
    assert sim.ap.set_mode(FlightMode.AUTO_LOITER, sim.t).ok
    latched = sim.veh.pos.copy()
    sim.run(5.0)
    assert np.linalg.norm(sim.veh.pos - latched) < 0.5


def test_reposition_flies_to_target_and_holds_there() -> None:
    sim = Sim()
    sim.takeoff_to_hold()
    target = LocalTangentPlane(HOME).to_geo([20.0, -10.0, -5.0])
    assert sim.ap.reposition(target, math.radians(90.0), sim.t).ok
    sim.run(20.0)
    assert np.allclose(sim.veh.pos, [20.0, -10.0, -5.0], atol=0.1)
    assert sim.veh.yaw == pytest.approx(math.pi / 2)
    assert sim.ap.status().mode is FlightMode.AUTO_LOITER


# ----------------------------------------------------------------- mission --
def _square_mission() -> list[MissionItem]:
    return [
        _wp(0, 20.0, 0.0, 10.0),
        _item(1, 178, (1.0, 3.0, -1.0, 0.0)),  # DO_CHANGE_SPEED 3 m/s
        _wp(2, 20.0, 20.0, 10.0, hold_s=1.0),
        _item(3, 1000, (0.0, 0.0, math.nan, math.nan)),  # gimbal: skipped
        _wp(4, 0.0, 20.0, 10.0),
        _wp(5, 0.0, 0.0, 5.0),
    ]


def test_four_waypoint_mission_reaches_each_item_once_and_completes() -> None:
    sim = Sim()
    assert sim.ap.set_mission(_square_mission()).ok
    assert sim.ap.status().mission_state == MISSION_STATE_NOT_STARTED
    sim.takeoff_to_hold(10.0)
    assert sim.ap.set_mode(FlightMode.AUTO_MISSION, sim.t).ok
    sim.tick()
    assert sim.ap.status().mission_state == MISSION_STATE_ACTIVE
    speeds_after_change: list[float] = []
    while sim.ap.status().mission_state != MISSION_STATE_COMPLETE and sim.t < 120:
        sim.tick()
        sp = sim.sp
        if 1 in sim.reached() and isinstance(sp, TrajectorySetpoint) and sp.vel_ned_m_s is not None:
            speeds_after_change.append(float(np.linalg.norm(sp.vel_ned_m_s[:2])))
    status = sim.ap.status()
    assert status.mission_state == MISSION_STATE_COMPLETE
    assert sim.reached() == [0, 1, 2, 3, 4, 5]
    assert status.mission_current_seq == 5
    assert status.mode is FlightMode.AUTO_LOITER
    assert any("cmd 1000 skipped" in t for t in sim.texts())
    assert max(speeds_after_change) <= 3.0 + 1e-9
    sim.run(5.0)
    assert np.allclose(sim.veh.pos, [0.0, 0.0, -5.0], atol=0.3)


def _leg_speeds_m_s(sim: Sim, until: Callable[[], bool], timeout_s: float) -> list[float]:
    speeds: list[float] = []
    end = sim.t + timeout_s
    while not until() and sim.t < end:
        sim.tick()
        sp = sim.sp
        if isinstance(sp, TrajectorySetpoint) and sp.vel_ned_m_s is not None:
            speeds.append(float(np.linalg.norm(sp.vel_ned_m_s[:2])))
    assert until(), f"not reached within {timeout_s} s"
    return speeds


@pytest.mark.parametrize("resume", ["pause", "set_current"])
def test_mission_resumed_past_a_speed_change_flies_at_its_speed(resume: str) -> None:
    sim = Sim()
    assert sim.ap.set_mission(_square_mission()).ok
    sim.takeoff_to_hold(10.0)
    if resume == "pause":
        assert sim.ap.set_mode(FlightMode.AUTO_MISSION, sim.t).ok
        sim.run_until(lambda: sim.ap.status().mission_current_seq == 4, 60.0)
        sim.run(2.0)
        assert sim.ap.set_mode(FlightMode.AUTO_LOITER, sim.t).ok
        sim.run(3.0)
    else:
        assert sim.ap.set_mission_current(4).ok
    assert sim.ap.set_mode(FlightMode.AUTO_MISSION, sim.t).ok
    speeds = _leg_speeds_m_s(sim, lambda: 4 in sim.reached(), 60.0)
    # DO_CHANGE_SPEED (item 1) still holds on the leg to item 4: 3 m/s, not the 5 m/s cruise.
    assert 2.9 < max(speeds) <= 3.0 + 1e-9, max(speeds)


def test_mission_legs_are_acceleration_limited_and_cruise_at_mpc_xy_cruise() -> None:
    sim = Sim({"MPC_XY_CRUISE": 4.0})
    assert sim.ap.set_mission([_wp(0, 60.0, 0.0, 3.0), _wp(1, 0.0, 0.0, 3.0)]).ok
    sim.takeoff_to_hold(3.0)
    assert sim.ap.set_mode(FlightMode.AUTO_MISSION, sim.t).ok
    vel: list[np.ndarray] = []
    while sim.ap.status().mission_state != MISSION_STATE_COMPLETE and sim.t < 60:
        sim.tick()
        if isinstance(sim.sp, TrajectorySetpoint) and sim.sp.vel_ned_m_s is not None:
            vel.append(np.array(sim.sp.vel_ned_m_s))
    v = np.array(vel)
    speed = np.linalg.norm(v[:, :2], axis=1)
    accel = np.linalg.norm(np.diff(v[:, :2], axis=0), axis=1) / DT
    assert speed.max() == pytest.approx(4.0, abs=1e-6)
    assert accel.max() <= 3.0 + 1e-6  # MPC_ACC_HOR


def test_arming_in_mission_mode_takes_off_first() -> None:
    sim = Sim()
    assert sim.ap.set_mission([_wp(0, 10.0, 0.0, 4.0), _wp(1, 10.0, 10.0, 4.0)]).ok
    assert sim.ap.set_mode(FlightMode.AUTO_MISSION, sim.t).ok
    assert sim.ap.arm(sim.t).ok
    sim.tick()
    assert sim.ap.status().landed_state is LandedState.TAKEOFF
    sim.run(1.0)
    assert np.linalg.norm(sim.veh.pos[:2]) < 0.1  # vertical climb before the first leg
    sim.run_until(lambda: sim.ap.status().mission_state == MISSION_STATE_COMPLETE, 60.0)
    assert sim.reached() == [0, 1]


def test_mission_with_takeoff_and_land_items_lands_and_disarms() -> None:
    sim = Sim()
    items = [
        MissionItem(0, 22, (math.nan, math.nan, math.nan, math.nan), math.nan, math.nan, 5.0),
        _wp(1, 10.0, 0.0, 5.0),
        MissionItem(2, 21, (0.0, 0.0, 0.0, math.nan), math.nan, math.nan, 0.0),
    ]
    assert sim.ap.set_mission(items).ok
    assert sim.ap.set_mode(FlightMode.AUTO_MISSION, sim.t).ok
    assert sim.ap.arm(sim.t).ok
    sim.run_until(lambda: not sim.ap.status().armed, 60.0)
    assert sim.reached() == [0, 1, 2]
    assert sim.ap.status().mission_state == MISSION_STATE_COMPLETE
    assert np.allclose(sim.veh.pos, [10.0, 0.0, 0.0], atol=0.3)


def test_mission_ending_in_rtl_returns_home() -> None:
    sim = Sim({"RTL_RETURN_ALT": 8.0})
    items = [_wp(0, 15.0, 0.0, 5.0), _item(1, 20, (0.0, 0.0, 0.0, 0.0))]
    assert sim.ap.set_mission(items).ok
    sim.takeoff_to_hold(5.0)
    assert sim.ap.set_mode(FlightMode.AUTO_MISSION, sim.t).ok
    sim.run_until(lambda: sim.ap.status().mode is FlightMode.AUTO_RTL, 30.0)
    assert sim.ap.status().mission_state == MISSION_STATE_COMPLETE
    sim.run_until(lambda: not sim.ap.status().armed, 90.0)
    assert np.linalg.norm(sim.veh.pos) < 0.3


@pytest.mark.parametrize(
    ("item", "why"),
    [
        (MissionItem(0, 16, (0, 1, 0, math.nan), 123.0, 8.5, 10.0), "latitude"),
        (MissionItem(0, 16, (0, 1, 0, math.nan), math.nan, 8.5, 10.0), "finite"),
        (MissionItem(0, 16, (0, 1, 0, math.nan), 47.9, 8.5, 10.0), "MIS_DIST_1WP"),
        (MissionItem(0, 16, (-5, 1, 0, math.nan), 47.3978, 8.5456, 10.0), "hold time"),
        (MissionItem(0, 16, (0, -1, 0, math.nan), 47.3978, 8.5456, 10.0), "radius"),
        (MissionItem(0, 16, (0, 1, 0, math.nan), 47.3978, 8.5456, -50.0), "below ground"),
        (MissionItem(0, 178, (1, -7, -1, 0), math.nan, math.nan, math.nan), "speed"),
        (MissionItem(0, 17, (0, 0, 0, 0), 47.3978, 8.5456, 10.0), "not supported"),
        (MissionItem(3, 16, (0, 1, 0, math.nan), 47.3978, 8.5456, 10.0), "seq"),
    ],
)
def test_set_mission_refuses_absurd_items_with_a_reason(item: MissionItem, why: str) -> None:
    sim = Sim()
    assert sim.ap.set_mission([_wp(0, 1.0, 1.0, 5.0)]).ok
    result = sim.ap.set_mission([item])
    assert not result.ok and why in result.reason
    assert sim.ap.status().mission_count == 1  # previous mission kept


def test_empty_mission_clears_and_mission_mode_is_refused() -> None:
    sim = Sim()
    assert sim.ap.set_mission([]).ok
    assert sim.ap.status().mission_state == MISSION_STATE_NO_MISSION
    assert not sim.ap.set_mode(FlightMode.AUTO_MISSION, sim.t).ok
    assert not sim.ap.set_mission_current(0).ok


# ---------------------------------------------------------------- RTL, land --
def test_rtl_climbs_to_return_alt_flies_home_lands_and_disarms() -> None:
    sim = Sim({"RTL_RETURN_ALT": 12.0})
    sim.takeoff_to_hold(4.0)
    sim.ap.reposition(LocalTangentPlane(HOME).to_geo([30.0, 15.0, -4.0]), None, sim.t)
    sim.run(15.0)
    assert sim.ap.set_mode(FlightMode.AUTO_RTL, sim.t).ok
    max_sp_height = 0.0
    far_when_high = []
    while sim.ap.status().armed and sim.t < 120:
        sim.tick()
        if isinstance(sim.sp, TrajectorySetpoint) and math.isfinite(sim.sp.pos_ned_m[2]):
            max_sp_height = max(max_sp_height, -float(sim.sp.pos_ned_m[2]))
        if _height(sim) > 11.0 and not far_when_high:
            far_when_high.append(float(np.linalg.norm(sim.veh.pos[:2])))
    assert max_sp_height == pytest.approx(12.0, abs=1e-6)
    assert far_when_high[0] > 30.0  # climbed before flying home
    assert np.linalg.norm(sim.veh.pos[:2]) < 0.3
    assert _height(sim) < 0.01
    assert not sim.ap.status().armed


def test_land_descends_at_mpc_land_speed_and_disarms_after_touchdown() -> None:
    sim = Sim()
    sim.takeoff_to_hold(4.0)
    assert sim.ap.land(sim.t).ok
    sim.run(0.5)
    assert sim.ap.status().landed_state is LandedState.LANDING
    descent = []
    while sim.ap.status().landed_state is LandedState.LANDING and sim.t < 40:
        sim.tick()
        descent.append((_height(sim), float(sim.veh.vel[2])))
    touchdown_t = sim.t
    mid = [vz for h, vz in descent if 1.5 < h < 3.0]
    low = [vz for h, vz in descent if 0.2 < h < 0.8]
    assert np.mean(mid) == pytest.approx(0.7, abs=0.05)  # MPC_LAND_SPEED
    assert np.mean(low) < 0.45  # slower near the ground (crawl)
    assert sim.ap.status().landed_state is LandedState.ON_GROUND
    t_disarm = sim.run_until(lambda: not sim.ap.status().armed, 5.0)
    assert t_disarm - touchdown_t == pytest.approx(2.0, abs=2 * DT)  # COM_DISARM_LAND
    assert "Landing detected" in sim.texts()


# ---------------------------------------------------------------- offboard --
def test_offboard_refused_without_stream_and_accepted_after_one_second() -> None:
    sim = Sim({"COM_OF_STREAM_T": 1.0})
    sim.takeoff_to_hold()
    assert not sim.ap.set_mode(FlightMode.OFFBOARD, sim.t).ok
    sim.offboard = TrajectorySetpoint(pos_ned_m=np.array([5.0, 0.0, -3.0]), yaw_rad=0.0)
    sim.run(0.5)
    refused = sim.ap.set_mode(FlightMode.OFFBOARD, sim.t)
    assert not refused.ok and "offboard" in refused.reason
    sim.run(0.6)
    assert sim.ap.set_mode(FlightMode.OFFBOARD, sim.t).ok
    sim.run(8.0)
    assert np.allclose(sim.veh.pos, [5.0, 0.0, -3.0], atol=0.05)


def test_offboard_stream_slower_than_2_hz_is_not_a_stream() -> None:
    sim = Sim({"COM_OF_STREAM_T": 1.0})
    sim.takeoff_to_hold()
    sim.offboard = TrajectorySetpoint(pos_ned_m=np.array([0.0, 0.0, -3.0]))
    sim.stream_period_s = 0.6
    sim.run(3.0)
    assert not sim.ap.set_mode(FlightMode.OFFBOARD, sim.t).ok


@pytest.mark.parametrize("dt", [DT, 0.002])
def test_offboard_loss_triggers_hold_after_com_of_loss_t(dt: float) -> None:
    sim = Sim(dt=dt)
    sim.takeoff_to_hold()
    sim.offboard = TrajectorySetpoint(pos_ned_m=np.array([0.0, 3.0, -3.0]))
    sim.run(1.5)
    assert sim.ap.set_mode(FlightMode.OFFBOARD, sim.t).ok
    sim.run(2.0)
    sim.offboard = None
    last_sent = max(k for k in range(sim.k) if k % round(0.05 / dt) == 0) * dt
    t_fs = sim.run_until(lambda: sim.ap.status().mode is not FlightMode.OFFBOARD, 3.0)
    # The tick that switched ran at t_fs - dt.
    assert t_fs - dt - last_sent == pytest.approx(1.0, abs=DT + 1e-9)
    assert sim.ap.status().mode is FlightMode.AUTO_LOITER
    assert "Offboard signal lost" in sim.texts()


def test_offboard_loss_lands_when_com_obl_rc_act_is_land() -> None:
    sim = Sim({"COM_OBL_RC_ACT": 4.0})
    sim.takeoff_to_hold()
    sim.offboard = RateSetpoint(thrust_01=HOVER, rate_frd_rad_s=np.zeros(3))
    sim.run(1.2)
    assert sim.ap.set_mode(FlightMode.OFFBOARD, sim.t).ok
    sim.offboard = None
    sim.run(1.2)
    assert sim.ap.status().mode is FlightMode.AUTO_LAND


def test_nan_offboard_setpoints_are_ignored_and_state_unchanged() -> None:
    sim = Sim()
    sim.takeoff_to_hold()
    good = TrajectorySetpoint(pos_ned_m=np.array([1.0, 0.0, -3.0]))
    sim.offboard = good
    sim.run(1.2)
    assert sim.ap.set_mode(FlightMode.OFFBOARD, sim.t).ok
    sim.offboard = None
    bad: list[Setpoint] = [
        TrajectorySetpoint(pos_ned_m=np.array([math.nan, 0.0, -3.0])),
        TrajectorySetpoint(pos_ned_m=np.array([math.inf, 0.0, -3.0])),
        AttitudeSetpoint(q_wxyz=np.array([math.nan, 0.0, 0.0, 0.0]), thrust_01=0.5),
        RateSetpoint(thrust_01=math.nan, rate_frd_rad_s=np.zeros(3)),
    ]
    for sp in bad:
        sim.ap.offboard_setpoint(sp, sim.t)
        sim.tick()
        assert sim.sp is good
    sim.run(1.1)  # NaN setpoints do not keep the stream alive
    assert sim.ap.status().mode is FlightMode.AUTO_LOITER


# ------------------------------------------------------------ manual modes --
def _armed_in(mode: FlightMode, stick: tuple[float, float, float, float]) -> Sim:
    sim = Sim()
    sim.stick = stick
    sim.run(0.1)
    assert sim.ap.set_mode(mode, sim.t).ok
    assert sim.ap.arm(sim.t).ok
    return sim


@settings(max_examples=25, deadline=None)
@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(0, 1), st.floats(-1, 1))
def test_acro_maps_sticks_linearly_to_body_rates(x: float, y: float, z: float, r: float) -> None:
    ap = Autopilot(HOME, {})
    est = PointMass().estimate(0.0)
    ap.tick(0.0, est, AuxTelemetry())
    ap.manual_input(x, y, z, r, 0.0)
    assert ap.set_mode(FlightMode.ACRO, 0.0).ok
    assert ap.arm(0.0).ok
    sp = ap.tick(0.004, est, AuxTelemetry())
    assert isinstance(sp, RateSetpoint)
    full = np.radians([220.0, 220.0, 200.0])
    assert np.allclose(sp.rate_frd_rad_s, [y * full[0], -x * full[1], r * full[2]])
    assert 0.0 <= sp.thrust_01 <= 1.0
    assert (sp.thrust_01 > 0.5) == (z > 0.5) or z == 0.5


def test_stabilized_full_stick_tilts_to_mpc_man_tilt_max() -> None:
    sim = _armed_in(FlightMode.STABILIZED, (1.0, -1.0, 0.5, 0.0))
    sim.tick()
    assert isinstance(sim.sp, AttitudeSetpoint)
    roll, pitch, _ = quat_to_euler(list(sim.sp.q_wxyz))
    assert roll == pytest.approx(-math.radians(35.0))
    assert pitch == pytest.approx(-math.radians(35.0))  # stick forward = nose down
    assert sim.sp.thrust_01 == pytest.approx(0.5)  # centre throttle = MPC_THR_HOVER


def test_altctl_centre_throttle_holds_altitude_and_stick_climbs() -> None:
    sim = _armed_in(FlightMode.ALTCTL, (0.0, 0.0, 1.0, 0.0))
    sim.run(2.0)
    assert sim.ap.status().landed_state is LandedState.IN_AIR
    sim.stick = (0.0, 0.2, 0.53, 0.0)  # inside the throttle deadband
    sim.run(1.0)
    held = _height(sim)
    sim.run(4.0)
    assert _height(sim) == pytest.approx(held, abs=0.05)
    assert isinstance(sim.sp, TrajectorySetpoint)
    assert sim.sp.tilt_rp_rad == pytest.approx((0.2 * math.radians(35.0), 0.0))
    sim.stick = (0.0, 0.0, 1.0, 0.0)
    sim.run(0.05)
    assert sim.sp.vel_ned_m_s is not None and sim.sp.vel_ned_m_s[2] == pytest.approx(-3.0)


def test_posctl_releasing_sticks_holds_position() -> None:
    sim = _armed_in(FlightMode.POSCTL, (0.0, 0.0, 1.0, 0.0))
    sim.run(1.5)
    sim.stick = (1.0, 0.0, 0.5, 0.0)
    sim.run(3.0)
    assert sim.veh.vel[0] > 5.0  # full forward stick toward MPC_VEL_MANUAL along +north
    sim.stick = (0.0, 0.0, 0.5, 0.0)
    sim.run(3.0)
    latched = sim.veh.pos.copy()
    sim.run(5.0)
    assert np.linalg.norm(sim.veh.pos - latched) < 0.05


def test_manual_control_loss_triggers_hold_after_com_rc_loss_t() -> None:
    sim = _armed_in(FlightMode.POSCTL, (0.0, 0.0, 1.0, 0.0))
    sim.run(2.0)
    last = max(k for k in range(sim.k) if k % 10 == 0) * DT
    sim.stick = None
    t_fs = sim.run_until(lambda: sim.ap.status().mode is not FlightMode.POSCTL, 2.0)
    assert t_fs - DT - last == pytest.approx(0.5, abs=DT + 1e-9)
    assert sim.ap.status().mode is FlightMode.AUTO_LOITER
    assert "Manual control lost" in sim.texts()


def test_manual_control_loss_without_position_lands() -> None:
    sim = _armed_in(FlightMode.ALTCTL, (0.0, 0.0, 1.0, 0.0))
    sim.run(2.0)
    sim.aux.gps_fix_type = 0
    sim.stick = None
    sim.run(1.0)
    assert sim.ap.status().mode is FlightMode.AUTO_LAND
    assert isinstance(sim.sp, TrajectorySetpoint) and sim.sp.tilt_rp_rad == (0.0, 0.0)


def test_nan_manual_input_is_ignored() -> None:
    sim = _armed_in(FlightMode.ACRO, (0.0, 0.0, 0.6, 0.0))
    sim.stick = None
    sim.ap.manual_input(math.nan, 0.0, 0.5, 0.0, sim.t)
    sim.ap.manual_input(0.0, 3.0, 0.5, 0.0, sim.t)
    sim.run(0.6)
    assert sim.ap.status().mode is not FlightMode.ACRO  # neither counted as input


# --------------------------------------------------------------- failsafes --
def test_gcs_heartbeat_loss_triggers_rtl_after_com_dl_loss_t() -> None:
    sim = Sim({"RTL_RETURN_ALT": 5.0})
    sim.gcs_period_s = 1.0
    sim.takeoff_to_hold()
    last = (sim.k - 1) // 250 * 1.0
    sim.gcs_period_s = None
    t_fs = sim.run_until(lambda: sim.ap.status().mode is FlightMode.AUTO_RTL, 15.0)
    assert t_fs - DT - last == pytest.approx(10.0, abs=DT + 1e-9)
    assert "Data link lost" in sim.texts()


def test_no_gcs_failsafe_before_any_heartbeat_was_seen() -> None:
    sim = Sim()
    sim.takeoff_to_hold()
    sim.run(15.0)
    assert sim.ap.status().mode is FlightMode.AUTO_LOITER


def test_gcs_loss_lands_when_nav_dll_act_is_land() -> None:
    sim = Sim({"NAV_DLL_ACT": 3.0, "COM_DL_LOSS_T": 2.0})
    sim.gcs_period_s = 1.0
    sim.takeoff_to_hold()
    sim.gcs_period_s = None
    sim.run(3.0)
    assert sim.ap.status().mode is FlightMode.AUTO_LAND


def test_low_battery_warns_then_critical_returns() -> None:
    sim = Sim({"RTL_RETURN_ALT": 5.0})
    sim.takeoff_to_hold()
    sim.aux.battery_remaining_pct = 14.0
    sim.run(0.1)
    assert any("Battery low" in t for t in sim.texts())
    assert sim.ap.status().mode is FlightMode.AUTO_LOITER
    sim.aux.battery_remaining_pct = 6.5
    sim.run(0.1)
    assert sim.ap.status().mode is FlightMode.AUTO_RTL
    sim.aux.battery_remaining_pct = 4.0
    sim.run(0.1)
    assert sim.ap.status().mode is FlightMode.AUTO_LAND


def test_gps_loss_in_hold_lands_without_position() -> None:
    sim = Sim()
    sim.takeoff_to_hold()
    sim.ap.param_changed("SIM_GPS_BLOCK", 1.0)
    sim.run(0.1)
    assert sim.ap.status().mode is FlightMode.AUTO_LAND
    assert "GPS lost: no position" in sim.texts()
    assert isinstance(sim.sp, TrajectorySetpoint) and sim.sp.tilt_rp_rad == (0.0, 0.0)
    assert not sim.ap.set_mode(FlightMode.AUTO_LOITER, sim.t).ok
    sim.run_until(lambda: not sim.ap.status().armed, 20.0)


def test_motor_failure_emits_statustext_and_is_reported() -> None:
    sim = Sim()
    sim.ap.param_changed("SIM_MOTOR_FAIL", 2.0)
    assert ("statustext", 2, "Motor 2 failure") in sim.ap.pop_events()
    status = sim.ap.status()
    assert status.motor_failure_index == 2 and not status.sensors_healthy


def test_failsafe_timing_reads_only_the_simulation_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    def fly() -> tuple[float, list[tuple[str, int, str]]]:
        sim = Sim({"RTL_RETURN_ALT": 5.0, "COM_DL_LOSS_T": 3.0})
        sim.gcs_period_s = 1.0
        sim.takeoff_to_hold()
        sim.gcs_period_s = None
        t = sim.run_until(lambda: sim.ap.status().mode is FlightMode.AUTO_RTL, 10.0)
        return t, sim.events

    reference = fly()
    wall = iter(np.cumsum(np.full(10_000_000, 7.3)))  # wall clock racing ahead
    monkeypatch.setattr(time, "time", lambda: float(next(wall)))
    monkeypatch.setattr(time, "monotonic", lambda: float(next(wall)))
    monkeypatch.setattr(time, "perf_counter", lambda: float(next(wall)))
    assert fly() == reference


def test_bad_construction_and_tick_inputs_raise_value_error() -> None:
    with pytest.raises(ValueError, match="home"):
        Autopilot(GeoPoint(100.0, 0.0, 0.0), {})
    with pytest.raises(ValueError, match="MPC_XY_CRUISE"):
        Autopilot(HOME, {"MPC_XY_CRUISE": math.nan})
    ap = Autopilot(HOME, {})
    est = PointMass().estimate(1.0)
    ap.tick(1.0, est, AuxTelemetry())
    with pytest.raises(ValueError, match="backwards"):
        ap.tick(0.5, est, AuxTelemetry())
    with pytest.raises(ValueError, match="finite"):
        ap.tick(math.nan, est, AuxTelemetry())


def test_gcs_loss_with_nav_dll_act_off_only_warns() -> None:
    sim = Sim({"NAV_DLL_ACT": 0.0, "COM_DL_LOSS_T": 2.0})
    sim.gcs_period_s = 1.0
    sim.takeoff_to_hold()
    sim.gcs_period_s = None
    sim.run(3.0)
    assert sim.ap.status().mode is FlightMode.AUTO_LOITER
    assert "Data link lost" in sim.texts()


def test_param_change_takes_effect_in_flight() -> None:
    sim = Sim()
    sim.takeoff_to_hold()
    sim.ap.param_changed("MPC_LAND_SPEED", 0.4)
    assert sim.ap.land(sim.t).ok
    sim.run(1.5)
    assert float(sim.veh.vel[2]) == pytest.approx(0.4, abs=0.03)
    with pytest.raises(ValueError, match="finite"):
        sim.ap.param_changed("MPC_LAND_SPEED", math.inf)
