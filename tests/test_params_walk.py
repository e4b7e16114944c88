"""Every parameter in the table takes effect or is refused.

For each parameter the vehicle flies a short scenario twice on the simulation clock:
with the table's defaults and with one non-default value, written the way a ground
station writes it (through the store, while the vehicle runs; start-up-only
parameters through the vehicle's configuration, as ``sitl run --param`` does). The
recorded flight (mode, arming, landed state, the true state, every STATUSTEXT) must
differ. A parameter the vehicle cannot honour must instead refuse the value and keep
its default. A parameter without a probe here fails the test, so a new entry in the
table cannot go unexercised.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pytest

from controllers.setpoints import TrajectorySetpoint
from sitl.params import PARAM_TABLE, SetError
from sitl.vehicle import DEFAULT_HOME, SitlVehicle, VehicleConfig
from sitl.vehicle_api import FlightMode, GeoPoint, MissionItem

DT_S = 0.004
Trace = tuple[object, ...]


class Flight:
    """A SitlVehicle driven as a ground station and a pilot would, recorded."""

    def __init__(self, config_params: dict[str, float], live: dict[str, float]) -> None:
        self.v = SitlVehicle(VehicleConfig(params=config_params))
        for name, value in live.items():
            result = self.v.params.set(name, value)
            assert result.ok, result.reason
        self.heartbeats = True
        self.sticks: tuple[float, float, float, float] | None = None
        self.offboard: TrajectorySetpoint | None = None
        self.samples: list[object] = []
        self.k = 0
        self.tick()
        # As a ground station waits for "ready to arm" (the navigation filter converges
        # first); bounded: with the GPS blocked it never comes, and arming says why.
        self.run_until(lambda: self.ap.status().prearm_ok, 5.0)

    @property
    def ap(self):
        return self.v.autopilot

    @property
    def t(self) -> float:
        return self.v.t_s

    def tick(self) -> None:
        t = self.t
        if self.heartbeats and self.k % 125 == 0:
            self.ap.gcs_heartbeat(t)
        if self.sticks is not None and self.k % 10 == 0:
            self.ap.manual_input(*self.sticks, t)
        if self.offboard is not None and self.k % 12 == 0:
            self.ap.offboard_setpoint(self.offboard, t)
        self.v.step()
        if self.k % 25 == 0:
            s = self.ap.status()
            self.samples.append(
                (
                    s.mode,
                    s.armed,
                    s.landed_state,
                    tuple(np.round(self.v.state, 9).tolist()),
                    tuple(text for kind, _, text in self.ap.pop_events() if kind == "statustext"),
                )
            )
        self.k += 1

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / DT_S)):
            self.tick()

    def run_until(self, cond: Callable[[], bool], timeout_s: float) -> None:
        for _ in range(round(timeout_s / DT_S)):
            if cond():
                return
            self.tick()

    def airborne(self, alt_m: float | None = None) -> None:
        assert self.ap.arm(self.t).ok
        assert self.ap.takeoff(self.t, alt_m).ok
        self.run_until(lambda: self.ap.status().mode is FlightMode.AUTO_LOITER, 20.0)
        self.run(0.5)

    def mode(self, mode: FlightMode) -> None:
        if self.sticks is not None:  # a pilot's sticks are live before the switch
            self.ap.manual_input(*self.sticks, self.t)
        result = self.ap.set_mode(mode, self.t)
        self.samples.append(("set_mode", mode, result.ok))

    def trace(self) -> Trace:
        return tuple(self.samples)


def _north_east(north_m: float, east_m: float, up_m: float) -> GeoPoint:
    lat = DEFAULT_HOME.lat_deg + north_m / 111_320.0
    lon = DEFAULT_HOME.lon_deg + east_m / (111_320.0 * math.cos(math.radians(DEFAULT_HOME.lat_deg)))
    return GeoPoint(lat, lon, DEFAULT_HOME.alt_amsl_m + up_m)


# --- scenarios -----------------------------------------------------------------------


def takeoff(f: Flight) -> None:
    assert f.ap.arm(f.t).ok
    assert f.ap.takeoff(f.t).ok
    f.run(8.0)


def reposition(f: Flight) -> None:
    f.airborne()
    f.ap.reposition(_north_east(30.0, 30.0, 4.0), 1.0, f.t)
    f.run(8.0)


def _item(seq: int, command: int, north_m: float, east_m: float, alt_m: float) -> MissionItem:
    p = _north_east(north_m, east_m, 0.0)
    return MissionItem(seq, command, (0, 0, 0, math.nan), p.lat_deg, p.lon_deg, alt_m)


def mission(f: Flight) -> None:
    items = [
        _item(0, 22, 0.0, 0.0, 3.0),
        _item(1, 16, 15.0, 0.0, 6.0),
        _item(2, 16, 15.0, 2.0, 1.0),
        _item(3, 21, 15.0, 2.0, 0.0),
    ]
    f.ap.set_mission(items)
    f.mode(FlightMode.AUTO_MISSION)
    f.ap.arm(f.t)
    f.run(25.0)


def rtl(f: Flight) -> None:
    f.airborne(4.0)
    f.ap.reposition(_north_east(12.0, 0.0, 4.0), None, f.t)
    f.run(5.0)
    f.mode(FlightMode.AUTO_RTL)
    f.run(30.0)


def rtl_to_ground(f: Flight) -> None:
    # Return lands on a position-controlled descent; it is also the scenario that
    # reaches the ground for the land detector and auto-disarm probes.
    f.airborne(4.0)
    f.ap.reposition(_north_east(12.0, 0.0, 4.0), None, f.t)
    f.run(5.0)
    f.mode(FlightMode.AUTO_RTL)
    f.run(42.0)


def orbit(f: Flight) -> None:
    # A 40 m orbit (refused with MC_ORBIT_RAD_MAX below it) with param3 NaN, so the yaw
    # follows MC_ORBIT_YAW_MOD.
    f.airborne(4.0)
    result = f.ap.orbit(40.0, 3.0, None, _north_east(40.0, 0.0, 4.0), f.t)
    f.samples.append(("orbit", result.ok))
    f.run(10.0)


def follow(f: Flight) -> None:
    # A target 15 m north of home walking east at 2 m/s, 3 m up: the vehicle swings round
    # behind it (FLW_TGT_FA 180), FLW_TGT_DST off, FLW_TGT_HT up.
    f.airborne()
    f.ap.follow_target(_north_east(15.0, 0.0, 3.0), np.array([0.0, 2.0, 0.0]), f.t)
    f.mode(FlightMode.AUTO_FOLLOW_TARGET)
    for k in range(100):
        east = 2.0 * 0.1 * k
        f.ap.follow_target(_north_east(15.0, east, 3.0), np.array([0.0, 2.0, 0.0]), f.t)
        f.run(0.1)


def land(f: Flight) -> None:
    f.airborne(12.0)
    f.ap.land(f.t)
    f.run(30.0)


def prearm(f: Flight) -> None:
    f.ap.arm(f.t)
    f.run(12.0)


def gcs_loss(f: Flight) -> None:
    f.airborne()
    f.heartbeats = False
    f.run(15.0)


def offboard_loss(f: Flight) -> None:
    f.airborne()
    pos = f.ap.status().pos_ned_m
    f.offboard = TrajectorySetpoint(pos_ned_m=np.array([pos[0] + 2.0, pos[1], pos[2]]))
    f.run(0.5)
    f.mode(FlightMode.OFFBOARD)
    f.run(2.0)
    f.offboard = None
    f.run(4.0)


def posctl(f: Flight) -> None:
    f.airborne()
    f.sticks = (0.6, 0.05, 0.8, 0.3)
    f.mode(FlightMode.POSCTL)
    f.run(3.0)
    f.sticks = (0.0, 0.0, 0.5, 0.05)
    f.run(3.0)
    f.sticks = None
    f.run(4.0)


def altctl(f: Flight) -> None:
    f.airborne()
    f.sticks = (0.5, 0.0, 0.2, 0.0)
    f.mode(FlightMode.ALTCTL)
    f.run(3.0)


def stabilized(f: Flight) -> None:
    f.airborne()
    f.sticks = (0.3, 0.0, 0.8, 0.0)
    f.mode(FlightMode.STABILIZED)
    f.run(2.0)


def acro(f: Flight) -> None:
    f.airborne()
    f.sticks = (0.02, 0.02, 0.5, 0.02)
    f.mode(FlightMode.ACRO)
    f.run(0.4)


def battery(f: Flight) -> None:
    f.airborne()
    f.run(40.0)


def arm_without_gps(f: Flight) -> None:
    f.run(0.5)
    f.mode(FlightMode.STABILIZED)
    f.sticks = (0.0, 0.0, 0.0, 0.0)
    f.run(0.2)
    f.ap.arm(f.t)
    f.run(0.5)


def filter_takeoff(f: Flight) -> None:
    f.run(4.0)  # the navigation filter converges before it may arm
    f.ap.arm(f.t)
    f.ap.takeoff(f.t)
    f.run(6.0)


def motor_failure_injected(f: Flight) -> None:
    from sitl.mavlink.command import Command

    f.airborne()
    # MAV_CMD_INJECT_FAILURE, FAILURE_UNIT_SYSTEM_MOTOR, FAILURE_TYPE_OFF, motor 1.
    f.v.mavlink.command.execute(Command(420, (101, 1, 1, 0, 0, 0, 0), None, 255, 190), f.t, "gcs")
    f.run(3.0)


# --- probes --------------------------------------------------------------------------


@dataclass(frozen=True)
class Probe:
    scenario: Callable[[Flight], None]
    value: float
    # Set at start-up in both flights (what makes the probe observable, e.g. the law
    # that flies); the probed value itself is written while the vehicle runs.
    context: dict[str, float] = field(default_factory=dict)
    at_start: bool = False  # read at start-up only: set through the vehicle's configuration
    xfail: str = ""


REFUSED = "refused"
_PID: dict[str, float] = {"SIM_RATE_CTRL": 1}  # the rate gains must reach the law that is flying
_LOW_RTL: dict[str, float] = {"RTL_RETURN_ALT": 8.0}
_SMALL_PACK = {"BAT1_CAPACITY": 100.0, "SIM_BAT_MIN_PCT": 0.0}
_NO_GPS: dict[str, float] = {"SIM_GPS_BLOCK": 1}

PROBES: dict[str, Probe | str] = {
    "SIM_RATE_CTRL": Probe(reposition, 1),
    "SIM_ATT_CTRL": Probe(reposition, 1),
    **{
        f"MC_{axis}RATE_{term}": Probe(reposition, value, _PID)
        for axis in ("ROLL", "PITCH", "YAW")
        for term, value in (("P", 0.3), ("I", 0.05), ("D", 0.003))
    },
    "MC_ROLLRATE_MAX": Probe(reposition, 5.0),
    "MC_PITCHRATE_MAX": Probe(reposition, 5.0),
    "MC_YAWRATE_MAX": Probe(reposition, 5.0),
    "MC_ROLL_P": Probe(reposition, 3.0),
    "MC_PITCH_P": Probe(reposition, 3.0),
    "MC_YAW_P": Probe(reposition, 1.0),
    "MPC_XY_P": REFUSED,
    "MPC_Z_P": REFUSED,
    "MPC_XY_VEL_P_ACC": REFUSED,
    "MPC_XY_VEL_I_ACC": REFUSED,
    "MPC_XY_VEL_D_ACC": REFUSED,
    "MPC_Z_VEL_P_ACC": REFUSED,
    "MPC_Z_VEL_I_ACC": REFUSED,
    "MPC_Z_VEL_D_ACC": REFUSED,
    "MPC_THR_HOVER": Probe(stabilized, 0.4),
    "MPC_XY_CRUISE": Probe(mission, 3.0),
    "MPC_XY_VEL_MAX": Probe(mission, 2.0),
    "MPC_Z_VEL_MAX_UP": Probe(posctl, 1.0),
    "MPC_Z_VEL_MAX_DN": Probe(land, 0.6),
    "MPC_TKO_SPEED": Probe(takeoff, 3.0),
    "MPC_LAND_SPEED": Probe(land, 1.2),
    "MPC_TILTMAX_AIR": Probe(reposition, 20.0),
    "MIS_TAKEOFF_ALT": Probe(takeoff, 5.0),
    "NAV_ACC_RAD": Probe(mission, 0.05),
    "RTL_RETURN_ALT": Probe(rtl, 8.0),
    "RTL_DESCEND_ALT": Probe(rtl, 2.0, {"RTL_RETURN_ALT": 8.0}),
    "RTL_LAND_DELAY": Probe(rtl_to_ground, 5.0, _LOW_RTL),
    "MC_ORBIT_RAD_MAX": Probe(orbit, 20.0),
    "MC_ORBIT_YAW_MOD": Probe(orbit, 1),
    "GF_ACTION": Probe(reposition, 3, {"GF_MAX_HOR_DIST": 10.0}),
    "FLW_TGT_HT": Probe(follow, 12.0),
    "FLW_TGT_DST": Probe(follow, 12.0),
    "FLW_TGT_FA": Probe(follow, 90.0),
    "FLW_TGT_ALT_M": Probe(follow, 2),
    "FLW_TGT_MAX_VEL": Probe(follow, 1.0),
    "FLW_TGT_RS": Probe(follow, 0.9),
    "GF_MAX_HOR_DIST": Probe(reposition, 10.0),
    "GF_MAX_VER_DIST": Probe(reposition, 3.0),
    "COM_DISARM_LAND": Probe(rtl_to_ground, 5.0, _LOW_RTL),
    "COM_DISARM_PRFLT": Probe(prearm, 3.0),
    "COM_DL_LOSS_T": Probe(gcs_loss, 5),
    "NAV_DLL_ACT": Probe(gcs_loss, 3),
    "COM_OF_LOSS_T": Probe(offboard_loss, 3.0),
    "COM_OBL_RC_ACT": Probe(offboard_loss, 4),
    "COM_OF_STREAM_T": Probe(offboard_loss, 1.0),
    "COM_RC_LOSS_T": Probe(posctl, 2.0),
    "NAV_RCL_ACT": Probe(posctl, 3),
    "COM_LOW_BAT_ACT": Probe(battery, 0, _SMALL_PACK | {"BAT_CRIT_THR": 0.4}),
    "BAT_LOW_THR": Probe(battery, 0.5, _SMALL_PACK),
    "BAT_CRIT_THR": Probe(battery, 0.4, _SMALL_PACK),
    "BAT_EMERGEN_THR": Probe(battery, 0.3, _SMALL_PACK | {"BAT_CRIT_THR": 0.35}),
    "BAT1_CAPACITY": Probe(battery, 100.0, {"SIM_BAT_MIN_PCT": 0.0}, at_start=True),
    "BAT1_N_CELLS": Probe(takeoff, 4, at_start=True),
    "SIM_BAT_FIXED_V": Probe(takeoff, 10.5, at_start=True),
    "SIM_BAT_MIN_PCT": Probe(battery, 90.0, {"BAT1_CAPACITY": 100.0}),
    "SIM_WIND_N": Probe(takeoff, 5.0),
    "SIM_WIND_E": Probe(takeoff, 5.0),
    "SIM_WIND_D": Probe(takeoff, 2.0),
    "SIM_WIND_TURB": Probe(takeoff, 1.0),
    "SIM_DIST_TX": Probe(takeoff, 0.05),
    "SIM_DIST_TY": Probe(takeoff, 0.05),
    "SIM_DIST_TZ": Probe(takeoff, 0.05),
    "SIM_MOTOR_FAIL": Probe(takeoff, 1),
    "SIM_MOTOR_EFF": Probe(takeoff, 0.8, {"SIM_MOTOR_FAIL": 1}),
    "SIM_GPS_BLOCK": Probe(prearm, 1),
    "SIM_NOISE_SCALE": Probe(filter_takeoff, 3.0, {"SIM_EST": 1}, at_start=True),
    "SIM_EST": Probe(prearm, 0, at_start=True),
    "SYS_FAILURE_EN": Probe(motor_failure_injected, 1),
    "MIS_DIST_1WP": Probe(reposition, 5.0),
    "COM_ARM_WO_GPS": Probe(arm_without_gps, 1, _NO_GPS),
    "MPC_ACC_HOR": Probe(mission, 6.0),
    "MPC_ACC_UP_MAX": Probe(mission, 2.0),
    "MPC_ACC_DOWN_MAX": Probe(mission, 2.0),
    "MPC_LAND_CRWL": Probe(rtl_to_ground, 0.6, _LOW_RTL),
    "MPC_LAND_ALT1": Probe(land, 6.0),
    "MPC_LAND_ALT2": Probe(land, 2.0),
    "MPC_LAND_ALT3": Probe(land, 3.0),
    "MPC_MAN_TILT_MAX": Probe(stabilized, 10.0),
    "MPC_MAN_Y_MAX": Probe(posctl, 50.0),
    "MPC_THR_MAX": Probe(stabilized, 0.5),
    "MPC_HOLD_DZ": Probe(posctl, 0.0),
    "MPC_VEL_MANUAL": Probe(posctl, 4.0),
    "MPC_HOLD_MAX_XY": Probe(posctl, 3.0),
    "MC_ACRO_R_MAX": Probe(acro, 50.0),
    "MC_ACRO_P_MAX": Probe(acro, 50.0),
    "MC_ACRO_Y_MAX": Probe(acro, 50.0),
    "NAV_MC_ALT_RAD": Probe(mission, 0.05),
    "LNDMC_TRIG_TIME": Probe(rtl_to_ground, 3.0, _LOW_RTL),
    "LNDMC_Z_VEL_MAX": Probe(rtl_to_ground, 0.1, _LOW_RTL),
    "LNDMC_LOW_T_THR": Probe(land, 0.9),
    "LNDMC_GND_ALT": Probe(rtl_to_ground, 1.0, _LOW_RTL),
    "SIM_XY_KP": Probe(reposition, 1.0),
    "SIM_XY_KI": Probe(reposition, 0.05),
    "SIM_XY_KD": Probe(reposition, 1.0),
    "SIM_Z_KP": Probe(reposition, 2.0),
    "SIM_Z_KI": Probe(reposition, 0.2),
    "SIM_Z_KD": Probe(reposition, 2.0),
}

_baselines: dict[tuple[object, ...], Trace] = {}


def _fly(scenario: Callable[[Flight], None], config: dict[str, float], live: dict[str, float]):
    f = Flight(config, live)
    scenario(f)
    return f.trace()


def _baseline(probe: Probe) -> Trace:
    key = (probe.scenario.__name__, tuple(sorted(probe.context.items())))
    if key not in _baselines:
        _baselines[key] = _fly(probe.scenario, probe.context, {})
    return _baselines[key]


def test_every_parameter_has_a_probe() -> None:
    assert sorted(PROBES) == sorted(d.name for d in PARAM_TABLE)


def _cases() -> list[object]:
    out: list[object] = []
    for d in PARAM_TABLE:
        probe = PROBES.get(d.name)
        marks = []
        if isinstance(probe, Probe) and probe.xfail:
            marks.append(pytest.mark.xfail(strict=True, reason=probe.xfail))
        out.append(pytest.param(d.name, id=d.name, marks=marks))
    return out


@pytest.mark.parametrize("name", _cases())
def test_a_non_default_value_changes_the_flight_or_is_refused(name: str) -> None:
    probe = PROBES[name]
    d = next(d for d in PARAM_TABLE if d.name == name)
    if probe == REFUSED:
        v = SitlVehicle()
        value = d.max if d.max != d.default else d.min
        result = v.params.set(name, value)
        assert not result.ok and result.error is SetError.REFUSED
        assert "unsupported" in result.reason and v.params.get(name) == d.default
        assert d.unsupported, "a refused parameter says why in its description"
        return
    assert isinstance(probe, Probe)
    assert probe.value != d.default and d.min <= probe.value <= d.max
    if probe.at_start:
        changed = _fly(probe.scenario, probe.context | {name: probe.value}, {})
        # ...and it is settled once the vehicle runs: a later write is refused, not ignored.
        running = SitlVehicle(VehicleConfig(params=probe.context))
        result = running.params.set(name, probe.value)
        assert not result.ok and "start-up" in result.reason
    else:
        changed = _fly(probe.scenario, probe.context, {name: probe.value})
    assert changed != _baseline(probe), f"{name}={probe.value:g} changed nothing observable"
