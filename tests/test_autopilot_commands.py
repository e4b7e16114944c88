"""MAVLink commands whose meaning PX4 defines beyond the message: take-off altitude floors,
offboard speed limits. The command service on a fake clock, then the whole vehicle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mavlink_harness import GCS_PEER, Harness, decode, of_type
from test_autopilot import Sim

from controllers.setpoints import TrajectorySetpoint
from mavcommon.dialect import mavlink2 as mav
from sitl.vehicle import SitlVehicle, VehicleConfig
from sitl.vehicle_api import FlightMode

NAN = math.nan


def _texts(replies: list) -> list[str]:
    return [m.text for m in of_type(replies, "STATUSTEXT")]


@pytest.mark.parametrize("amsl_m", [5.0, 488.0 + 1.0, 0.0])
def test_takeoff_below_mis_takeoff_alt_is_raised_to_it_and_said(amsl_m: float) -> None:
    h = Harness()
    h.ap.armed = True
    replies = h.send(h.command_long(mav.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, amsl_m))
    acks = of_type(replies, "COMMAND_ACK")
    assert [a.result for a in acks] == [mav.MAV_RESULT_ACCEPTED]
    assert h.ap.calls[-1][0::2] == ("takeoff", None)  # None: MIS_TAKEOFF_ALT
    assert "Using minimum takeoff altitude: 2.50 m" in _texts(replies)


def test_takeoff_below_the_minimum_still_needs_an_armed_vehicle() -> None:
    h = Harness()
    replies = h.send(h.command_long(mav.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, 5.0))
    assert of_type(replies, "COMMAND_ACK")[0].result != mav.MAV_RESULT_ACCEPTED
    assert not [t for t in _texts(replies) if "minimum takeoff" in t]


class _Vehicle:
    """The whole vehicle on its sim clock, a ground station as sysid 245."""

    def __init__(self) -> None:
        self.v = SitlVehicle(VehicleConfig())
        self.enc = mav.MAVLink(None, srcSystem=245, srcComponent=190)
        self.step(50)
        # As a ground station waits for "ready to arm": the navigation filter converges.
        for _ in range(250 * 10):
            if self.v.autopilot.status().prearm_ok:
                break
            self.step(1)

    def step(self, ticks: int) -> None:
        for _ in range(ticks):
            self.v.step()
            self.v.outgoing()

    def send(self, msg: mav.MAVLink_message) -> list:
        return [m for m, _ in decode(self.v.receive(msg.pack(self.enc), GCS_PEER))]

    def command(self, command: int, *p: float) -> list:
        params = list(p) + [0.0] * (7 - len(p))
        return self.send(mav.MAVLink_command_long_message(1, 1, command, 0, *params))


def test_mavproxy_takeoff_5_climbs_to_the_minimum_takeoff_altitude() -> None:
    veh = _Vehicle()
    arm = veh.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert [m.result for m in arm if m.get_type() == "COMMAND_ACK"] == [mav.MAV_RESULT_ACCEPTED]
    # MAVProxy's "takeoff 5": COMMAND_LONG param7 = 5, an AMSL altitude 483 m below home.
    replies = veh.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 5.0)
    acks = [m for m in replies if m.get_type() == "COMMAND_ACK"]
    assert [a.result for a in acks] == [mav.MAV_RESULT_ACCEPTED]
    veh.step(250 * 8)
    st = veh.v.autopilot.status()
    assert st.mode is FlightMode.AUTO_LOITER and st.armed
    assert -st.pos_ned_m[2] == pytest.approx(2.5, abs=0.2)  # MIS_TAKEOFF_ALT


def test_autopilot_takeoff_below_the_minimum_climbs_to_mis_takeoff_alt() -> None:
    sim = Sim()
    assert sim.ap.arm(sim.t).ok
    assert sim.ap.takeoff(sim.t, 1.0).ok
    sim.run_until(lambda: sim.ap.status().mode is FlightMode.AUTO_LOITER, 20.0)
    sim.run(2.0)
    assert -sim.veh.pos[2] == pytest.approx(2.5, abs=0.1)
    assert "Using minimum takeoff altitude: 2.50 m" in sim.texts()


@pytest.mark.parametrize(
    ("vel", "limited"),
    [
        ((0.0, 0.0, 3.0), (0.0, 0.0, 1.5)),  # MPC_Z_VEL_MAX_DN
        ((0.0, 0.0, -5.0), (0.0, 0.0, -3.0)),  # MPC_Z_VEL_MAX_UP
        ((16.0, 12.0, 0.0), (9.6, 7.2, 0.0)),  # MPC_XY_VEL_MAX 12 on the norm
        ((1.0, -2.0, 0.5), (1.0, -2.0, 0.5)),  # inside: unchanged
    ],
)
def test_offboard_velocity_setpoints_are_limited_as_px4_limits_them(
    vel: tuple[float, float, float], limited: tuple[float, float, float]
) -> None:
    sim = Sim()
    sim.takeoff_to_hold(20.0)
    sim.offboard = TrajectorySetpoint(pos_ned_m=np.full(3, NAN), vel_ned_m_s=np.array(vel))
    sim.run(0.2)
    assert sim.ap.set_mode(FlightMode.OFFBOARD, sim.t).ok
    sim.tick()
    assert isinstance(sim.sp, TrajectorySetpoint) and sim.sp.vel_ned_m_s is not None
    assert np.allclose(sim.sp.vel_ned_m_s, limited)


def test_offboard_descent_in_the_whole_vehicle_holds_mpc_z_vel_max_dn() -> None:
    veh = _Vehicle()
    ap = veh.v.autopilot
    ap.param_changed("MIS_TAKEOFF_ALT", 25.0)
    assert ap.arm(veh.v.t_s).ok and ap.takeoff(veh.v.t_s).ok
    while ap.status().mode is not FlightMode.AUTO_LOITER and veh.v.t_s < 40:
        veh.step(1)
    down = TrajectorySetpoint(pos_ned_m=np.full(3, NAN), vel_ned_m_s=np.array([0, 0, 3.0]))
    vz: list[float] = []
    for k in range(250 * 6):
        if k % 5 == 0:
            ap.offboard_setpoint(down, veh.v.t_s)
        if k == 1:
            assert ap.set_mode(FlightMode.OFFBOARD, veh.v.t_s).ok
        veh.step(1)
        vz.append(float(ap.status().vel_ned_m_s[2]))
    steady = np.mean(vz[-500:])
    print(f"offboard vz 3 m/s asked: steady {steady:.3f} m/s, peak {max(vz):.3f} m/s")
    assert steady == pytest.approx(1.5, abs=0.05)  # was 3.0 before the limit
    assert max(vz) < 1.5 * 1.2  # the step response's overshoot, not the request
