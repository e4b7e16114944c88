"""Vehicle model and command sources against a fake link on a fake clock."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.client import OFFBOARD_LEAD_S, GcsClient
from gcs.commands import MissionItem, Outcome
from gcs.link import FakeLink
from gcs.sticks import StickStyle
from gcs.trajectories import helix
from mavcommon.dialect import mavlink2 as mavlink
from mavcommon.modes import MAIN_SUB_BY_LABEL as PX4_MODE_BY_NAME
from mavcommon.modes import describe_custom_mode as decode_px4_mode
from mavcommon.params import decode_param as param_from_wire
from mavcommon.params import encode_param as param_to_wire

PX4 = mavlink.MAV_AUTOPILOT_PX4


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _hb(custom_mode: int = (3 << 24) | (4 << 16), armed: bool = False):
    base = 1 | (128 if armed else 0)
    return mavlink.MAVLink_heartbeat_message(2, PX4, base, custom_mode, 3, 3)


def _client() -> tuple[GcsClient, FakeLink, Clock]:
    clock = Clock()
    link = FakeLink()
    c = GcsClient(link, clock=clock)
    link.inject(_hb())
    c.step()
    link.clear_sent()
    return c, link, clock


def _ack(command: int, result: int):
    return mavlink.MAVLink_command_ack_message(command, result, 0, 0, 255, 190)


def _advance(c: GcsClient, clock: Clock, seconds: float, dt: float = 0.01) -> None:
    end = clock.t + seconds
    while clock.t < end - 1e-9:
        clock.t += dt
        c.step()


# -- vehicle model --------------------------------------------------------------------


def test_waiting_then_connected_then_lost_after_three_seconds_without_heartbeat():
    clock = Clock()
    link = FakeLink()
    c = GcsClient(link, clock=clock)
    c.step()
    assert not c.model.connected
    assert c.model.connection_text == "waiting for vehicle on fake://vehicle"
    link.inject(_hb())
    c.step()
    assert c.model.connected and c.model.sysid == 1
    assert c.model.mode == "AUTO.LOITER"
    _advance(c, clock, 2.9)
    assert c.model.connected
    _advance(c, clock, 0.2)
    assert not c.model.connected and "lost" in c.model.connection_text


@pytest.mark.parametrize("name", sorted(PX4_MODE_BY_NAME))
def test_px4_custom_mode_decodes_every_mode(name: str):
    main, sub = PX4_MODE_BY_NAME[name]
    assert decode_px4_mode((sub << 24) | (main << 16)) == name


@settings(max_examples=50)
@given(st.integers(min_value=-(2**22), max_value=2**30))
def test_int32_params_travel_bytewise(value: int):
    # Outside this range some bit patterns are signalling NaNs, which a float32 →
    # double round trip may quieten; PX4's integer parameters are far inside it.
    assert param_from_wire(6, param_to_wire(6, value)) == value


def test_model_folds_telemetry_units_and_ignores_other_systems():
    c, link, _clock = _client()
    link.inject(mavlink.MAVLink_local_position_ned_message(0, 1.0, 2.0, -3.0, 0.1, 0.2, -0.3))
    link.inject(
        mavlink.MAVLink_global_position_int_message(
            0, 473977420, 85455940, 491000, 3000, 0, 0, 0, 0
        )
    )
    link.inject(
        mavlink.MAVLink_battery_status_message(0, 0, 0, 0, [16200] + [65535] * 9, 0, -1, -1, 87)
    )
    link.inject(mavlink.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 0, 0, 0, 0, 12))
    link.inject(mavlink.MAVLink_extended_sys_state_message(0, 2))
    link.inject(mavlink.MAVLink_statustext_message(4, b"Low battery"))
    link.inject(mavlink.MAVLink_local_position_ned_message(0, 99.0, 99.0, 99.0, 0, 0, 0), sysid=7)
    c.step()
    m = c.model
    assert np.allclose(m.pos_ned_m, [1, 2, -3])
    assert m.lat_deg == pytest.approx(47.397742) and m.rel_alt_m == pytest.approx(3.0)
    assert m.battery_v == pytest.approx(16.2) and m.battery_pct == 87
    assert m.gps_fix == "3D" and m.gps_sats == 12
    assert m.landed_state == "IN_AIR" and m.in_air
    assert m.statustexts[-1].text == "Low battery"
    assert m.statustexts[-1].severity_name == "WARNING"


def test_flight_time_counts_from_arming():
    c, link, clock = _client()
    link.inject(_hb(armed=True))
    c.step()
    _advance(c, clock, 2.0)
    link.inject(_hb(armed=True))
    c.step()
    assert c.model.flight_time_s == pytest.approx(2.0, abs=0.02)


def test_plot_series_are_time_windowed():
    clock = Clock()
    link = FakeLink()
    c = GcsClient(link, clock=clock, plot_window_s=1.0)
    link.inject(_hb())
    c.step()
    for _ in range(300):
        clock.t += 0.01
        link.inject(mavlink.MAVLink_attitude_quaternion_message(0, 1, 0, 0, 0, 0.1, 0.2, 0.3))
        c.step()
    t, v = c.model.series_rates.arrays()
    assert t[-1] - t[0] <= 1.0 + 1e-9 and len(t) >= 99
    assert np.allclose(v[:, :3], [0.1, 0.2, 0.3])


# -- commands -------------------------------------------------------------------------


def test_arm_is_400_p1_1_and_accepted_on_ack():
    c, link, _clock = _client()
    r = c.do("arm")
    (cmd,) = link.sent_of_type("COMMAND_LONG")
    assert (cmd.command, cmd.param1, cmd.target_system, cmd.target_component) == (400, 1, 1, 1)
    link.inject(_ack(400, mavlink.MAV_RESULT_ACCEPTED))
    c.step()
    assert r.outcome is Outcome.ACCEPTED and r.summary() == "arm: accepted"


def test_denied_carries_the_statustext_reason_sent_with_it():
    c, link, _clock = _client()
    r = c.do("arm")
    link.inject(mavlink.MAVLink_statustext_message(3, b"Arming denied: no GPS fix"))
    link.inject(_ack(400, mavlink.MAV_RESULT_DENIED))
    c.step()
    assert r.outcome is Outcome.DENIED and r.reason == "Arming denied: no GPS fix"


def test_a_refusal_does_not_take_the_reason_of_a_text_sent_before_it_was_asked():
    c, link, clock = _client()
    # The previous refusal's reason, 0.3 s before the arm: inside the reason window.
    link.inject(mavlink.MAVLink_statustext_message(3, b"SIM_ATT_CTRL: 9 outside [0, 2]"))
    c.step()
    _advance(c, clock, 0.3)
    r = c.do("arm")
    link.inject(_ack(400, mavlink.MAV_RESULT_DENIED))
    c.step()
    assert r.outcome is Outcome.DENIED and r.reason == ""
    # Its own reason, arriving just after the ACK, is still attached.
    link.inject(mavlink.MAVLink_statustext_message(3, b"Arming denied: estimator aligning"))
    c.step()
    assert r.reason == "Arming denied: estimator aligning"


def test_unanswered_command_is_retried_three_times_then_timed_out():
    c, link, clock = _client()
    r = c.do("disarm")
    _advance(c, clock, 1.9)
    assert not r.done
    _advance(c, clock, 0.2)
    assert r.outcome is Outcome.TIMED_OUT
    sends = link.sent_of_type("COMMAND_LONG")
    assert len(sends) == 4 and [s.confirmation for s in sends] == [0, 1, 2, 3]


def test_ack_addressed_to_another_gcs_is_ignored():
    c, link, _clock = _client()
    r = c.do("arm")
    link.inject(mavlink.MAVLink_command_ack_message(400, 0, 0, 0, 245, 190))
    c.step()
    assert not r.done


def test_unsupported_is_reported():
    c, link, _clock = _client()
    r = c.do("land")
    link.inject(_ack(21, mavlink.MAV_RESULT_UNSUPPORTED))
    c.step()
    assert r.outcome is Outcome.UNSUPPORTED


def test_kill_and_mode_encoding():
    c, link, _clock = _client()
    c.do("kill")
    (kill,) = link.sent_of_type("COMMAND_LONG")
    assert (kill.command, kill.param1, kill.param2) == (400, 0, 21196)
    link.inject(_hb(armed=True))
    c.step()
    link.clear_sent()
    c.do("rtl")
    (rtl,) = link.sent_of_type("COMMAND_LONG")
    assert (rtl.command, rtl.param1, rtl.param2, rtl.param3) == (176, 129, 4, 5)


def test_takeoff_sets_mis_takeoff_alt_then_sends_22_with_nan():
    c, link, _clock = _client()
    r = c.do("takeoff", altitude_m=7.5)
    (ps,) = link.sent_of_type("PARAM_SET")
    assert ps.param_id == "MIS_TAKEOFF_ALT" and ps.param_value == 7.5 and ps.param_type == 9
    assert not link.sent_of_type("COMMAND_LONG")
    link.inject(mavlink.MAVLink_param_value_message(b"MIS_TAKEOFF_ALT", 7.5, 9, 40, 3))
    c.step()
    (to,) = link.sent_of_type("COMMAND_LONG")
    assert to.command == 22 and all(math.isnan(getattr(to, f"param{i}")) for i in range(1, 8))
    link.inject(_ack(22, 0))
    c.step()
    assert r.ok


def test_param_set_refused_when_echo_differs():
    c, link, _clock = _client()
    link.inject(mavlink.MAVLink_param_value_message(b"SIM_ATT_CTRL", param_to_wire(6, 0), 6, 60, 1))
    c.step()
    r = c.set_param("SIM_ATT_CTRL", 7)
    (ps,) = link.sent_of_type("PARAM_SET")
    assert ps.param_type == 6 and param_from_wire(6, ps.param_value) == 7
    link.inject(mavlink.MAVLink_param_value_message(b"SIM_ATT_CTRL", param_to_wire(6, 0), 6, 60, 1))
    c.step()
    assert r.outcome is Outcome.DENIED and "kept SIM_ATT_CTRL=0" in r.reason


def test_param_get_times_out_after_retries():
    c, link, clock = _client()
    r = c.get_param("MC_ROLL_P")
    _advance(c, clock, 2.1)
    assert r.outcome is Outcome.TIMED_OUT and len(link.sent_of_type("PARAM_REQUEST_READ")) == 4


def test_bad_param_name_raises():
    c, _link, _clock = _client()
    with pytest.raises(ValueError, match=r"1\.\.16 ASCII"):
        c.set_param("A_NAME_LONGER_THAN_16", 1.0)


def _items(n: int) -> list[MissionItem]:
    return [MissionItem(16, 47.39 + i * 1e-5, 8.54, 5.0) for i in range(n)]


def test_mission_upload_answers_requests_and_finishes_on_ack():
    c, link, clock = _client()
    r = c.mission.upload(_items(3), clock.t)
    (count,) = link.sent_of_type("MISSION_COUNT")
    assert count.count == 3
    for seq in range(3):
        link.inject(mavlink.MAVLink_mission_request_int_message(255, 190, seq, 0))
        c.step()
    items = link.sent_of_type("MISSION_ITEM_INT")
    assert [i.seq for i in items] == [0, 1, 2] and items[0].current == 1
    link.inject(mavlink.MAVLink_mission_ack_message(255, 190, 0, 0))
    c.step()
    assert r.ok


def test_mission_ack_before_all_items_is_a_failure_and_nack_is_denied():
    c, link, clock = _client()
    r = c.mission.upload(_items(2), clock.t)
    link.inject(mavlink.MAVLink_mission_ack_message(255, 190, 0, 0))
    c.step()
    assert r.outcome is Outcome.FAILED
    r2 = c.mission.upload(_items(2), clock.t)
    link.inject(mavlink.MAVLink_mission_ack_message(255, 190, mavlink.MAV_MISSION_NO_SPACE, 0))
    c.step()
    assert r2.outcome is Outcome.DENIED and "NO_SPACE" in r2.reason


def test_mission_upload_times_out_after_five_retries():
    c, link, clock = _client()
    r = c.mission.upload(_items(2), clock.t)
    _advance(c, clock, 3.1)
    assert r.outcome is Outcome.TIMED_OUT and len(link.sent_of_type("MISSION_COUNT")) == 6


# -- streaming sources ----------------------------------------------------------------


def test_sticks_stream_manual_control_at_25_hz_then_switch_to_posctl():
    c, link, clock = _client()
    r = c.start_sticks(StickStyle.MANUAL)
    _advance(c, clock, 0.35)
    (mode,) = link.sent_of_type("COMMAND_LONG")
    assert (mode.command, mode.param2, mode.param3) == (176, 3, 0)
    link.inject(_ack(176, 0))
    c.step()
    assert r.ok
    _advance(c, clock, 0.65)
    mc = link.sent_of_type("MANUAL_CONTROL")
    assert 24 <= len(mc) <= 27
    assert all((m.x, m.y, m.z, m.r) == (0, 0, 500, 0) for m in mc)


def test_offboard_trajectory_streams_pva_before_and_after_mode_switch():
    c, link, clock = _client()
    link.inject(mavlink.MAVLink_local_position_ned_message(0, 0.0, 0.0, -3.0, 0, 0, 0))
    link.inject(_hb(armed=True))
    c.step()
    r = c.fly_trajectory(helix(radius_m=2.0, turns=1.0, centre_ned_m=(0, 0, -3)))
    _advance(c, clock, OFFBOARD_LEAD_S - 0.05)
    assert not link.sent_of_type("COMMAND_LONG")
    sp = link.sent_of_type("SET_POSITION_TARGET_LOCAL_NED")
    assert len(sp) >= 30 and all(s.type_mask == 2048 and s.coordinate_frame == 1 for s in sp)
    _advance(c, clock, 0.1)
    (mode,) = link.sent_of_type("COMMAND_LONG")
    assert (mode.param1, mode.param2) == (129, 6)
    link.inject(_ack(176, 0))
    c.step()
    assert r.ok
    n_before = len(link.sent_of_type("SET_POSITION_TARGET_LOCAL_NED"))
    _advance(c, clock, 1.0)
    assert len(link.sent_of_type("SET_POSITION_TARGET_LOCAL_NED")) - n_before >= 29


def test_offboard_refused_by_vehicle_stops_the_stream():
    c, link, clock = _client()
    link.inject(_hb(armed=True))
    c.step()
    r = c.fly_trajectory(helix())
    _advance(c, clock, OFFBOARD_LEAD_S + 0.05)
    link.inject(mavlink.MAVLink_statustext_message(3, b"Offboard denied: no setpoints"))
    link.inject(_ack(176, mavlink.MAV_RESULT_DENIED))
    c.step()
    assert r.outcome is Outcome.DENIED and "Offboard denied" in r.reason
    link.clear_sent()
    _advance(c, clock, 0.5)
    assert not link.sent_of_type("SET_POSITION_TARGET_LOCAL_NED")
