"""Trajectory generators and virtual sticks, tested by their properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.sticks import StickStyle, VirtualSticks
from gcs.trajectories import (
    TrajectoryError,
    YawMode,
    figure_eight,
    helix,
    takeoff_hover_land,
    waypoints,
)


def _check_derivatives(tr, tol_frac: float = 0.02) -> None:
    dt = np.diff(tr.t_s)
    v_num = np.diff(tr.pos_ned_m, axis=0) / dt[:, None]
    v_mid = 0.5 * (tr.vel_ned_m_s[1:] + tr.vel_ned_m_s[:-1])
    scale = max(1e-6, float(np.max(np.abs(tr.vel_ned_m_s))))
    assert np.max(np.abs(v_num - v_mid)) <= tol_frac * scale
    a_num = np.diff(tr.vel_ned_m_s, axis=0) / dt[:, None]
    a_mid = 0.5 * (tr.acc_ned_m_s2[1:] + tr.acc_ned_m_s2[:-1])
    ascale = max(1e-6, float(np.max(np.abs(tr.acc_ned_m_s2))))
    assert np.max(np.abs(a_num - a_mid)) <= 0.05 * ascale


@settings(max_examples=20, deadline=None)
@given(
    r=st.floats(0.5, 10.0), pitch=st.floats(0.0, 3.0), turns=st.floats(0.5, 4.0),
    v=st.floats(0.3, 4.0),
)  # fmt: skip
def test_helix_radius_pitch_speed_and_derivatives(r, pitch, turns, v):
    c = (1.0, -2.0, -3.0)
    tr = helix(r, pitch, turns, v, centre_ned_m=c, dt_s=0.01)
    horiz = np.hypot(tr.pos_ned_m[:, 0] - c[0], tr.pos_ned_m[:, 1] - c[1])
    assert np.allclose(horiz, r, atol=1e-9)
    climb = tr.pos_ned_m[0, 2] - tr.pos_ned_m[-1, 2]
    assert climb == pytest.approx(pitch * turns, rel=1e-6, abs=1e-9)
    assert np.allclose(np.linalg.norm(tr.vel_ned_m_s, axis=1), v, rtol=1e-9)
    _check_derivatives(tr)


def test_helix_tangent_yaw_points_along_the_velocity():
    tr = helix(yaw_mode=YawMode.TANGENT)
    heading = np.arctan2(tr.vel_ned_m_s[:, 1], tr.vel_ned_m_s[:, 0])
    assert np.allclose(np.remainder(tr.yaw_rad - heading + math.pi, 2 * math.pi) - math.pi, 0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"radius_m": -1.0}, "radius_m"),
        ({"speed_m_s": 0.0}, "speed_m_s"),
        ({"turns": math.nan}, "turns"),
        ({"turns": 1000.0}, "at most"),
        ({"centre_ned_m": (0, 0)}, "three finite"),
    ],
)
def test_helix_rejects_bad_parameters_with_a_clear_message(kwargs, match):
    with pytest.raises(TrajectoryError, match=match):
        helix(**kwargs)


def test_takeoff_hover_land_reaches_altitude_hovers_and_returns_continuously():
    tr = takeoff_hover_land(altitude_m=5.0, hover_s=4.0, climb_speed_m_s=1.0)
    assert tr.pos_ned_m[:, 2].min() == pytest.approx(-5.0)
    assert np.allclose(tr.pos_ned_m[-1], 0.0) and np.allclose(tr.vel_ned_m_s[[0, -1]], 0.0)
    assert np.max(np.abs(tr.vel_ned_m_s[:, 2])) <= 1.0 + 1e-9
    hovering = np.abs(tr.pos_ned_m[:, 2] + 5.0) < 1e-9
    assert np.sum(hovering) * (tr.t_s[1] - tr.t_s[0]) >= 4.0 - 0.05
    assert np.max(np.abs(np.diff(tr.pos_ned_m, axis=0))) < 0.05  # no jumps
    _check_derivatives(tr)


def test_figure_eight_and_waypoints_are_continuous_and_consistent():
    fe = figure_eight(size_m=4.0, period_s=10.0, dt_s=0.005)
    assert np.allclose(fe.pos_ned_m[0], fe.pos_ned_m[-1], atol=1e-9)  # closed loop
    _check_derivatives(fe)
    wp = waypoints([(0, 0, -2), (4, 0, -2), (4, 3, -3)], speed_m_s=1.0, hold_s=0.5)
    for p in ((4, 0, -2), (4, 3, -3)):
        assert np.min(np.linalg.norm(wp.pos_ned_m - np.array(p), axis=1)) < 1e-6
    _check_derivatives(wp)
    with pytest.raises(TrajectoryError, match="at least 2"):
        waypoints([(0, 0, 0)])


def test_mission_conversion_spaces_waypoints_relative_to_home():
    tr = helix(radius_m=3.0, turns=1.0, centre_ned_m=(0, 0, -5))
    items = tr.to_mission(47.0, 8.0, spacing_m=2.0)
    length = np.sum(np.linalg.norm(np.diff(tr.pos_ned_m, axis=0), axis=1))
    assert abs(len(items) - length / 2.0) <= 2
    assert all(it.command == 16 and 4.9 <= it.rel_alt_m <= 6.1 for it in items)
    lat_m = (max(i.lat_deg for i in items) - min(i.lat_deg for i in items)) * 111_320
    assert lat_m == pytest.approx(6.0, rel=0.02)


def test_sample_interpolates_and_holds_at_the_ends():
    tr = helix(dt_s=0.02)
    p_end = tr.sample(tr.duration_s + 10)[0]
    assert np.allclose(p_end, tr.pos_ned_m[-1])
    p_mid = tr.sample(0.5 * (tr.t_s[0] + tr.t_s[1]))[0]
    assert np.allclose(p_mid, 0.5 * (tr.pos_ned_m[0] + tr.pos_ned_m[1]))


# -- sticks ---------------------------------------------------------------------------


def test_released_sticks_spring_back_but_throttle_stays():
    s = VirtualSticks(release_after_s=0.4)
    s.move_left(0.8, 0.5, 0.0)
    s.move_right(-0.6, 0.3, 0.0)
    s.tick(0.3)
    assert (s.pitch, s.roll, s.yaw) == (-0.6, 0.3, 0.5)
    s.move_right(-0.6, 0.3, 0.35)  # still held
    assert s.tick(0.45)  # left stick released: yaw centres
    assert s.yaw == 0.0 and s.pitch == -0.6 and s.throttle == 0.8
    s.tick(0.8)
    assert s.centred and s.throttle == 0.8


@settings(max_examples=50)
@given(
    st.floats(-3, 3, allow_nan=False), st.floats(-3, 3, allow_nan=False),
    st.floats(-1, 2, allow_nan=False), st.floats(-3, 3, allow_nan=False),
)  # fmt: skip
def test_manual_control_scaling_and_limits(pitch, roll, thr, yaw):
    s = VirtualSticks()
    s.move_right(pitch, roll, 0.0)
    s.move_left(thr, yaw, 0.0)
    x, y, z, r = s.manual_control_axes()
    assert -1000 <= x <= 1000 and -1000 <= y <= 1000 and -1000 <= r <= 1000 and 0 <= z <= 1000
    assert x == round(max(-1, min(1, pitch)) * 1000)
    assert z == round(max(0, min(1, thr)) * 1000)


def test_centred_sticks_mean_hover_throttle_and_zero_rates():
    s = VirtualSticks()
    assert s.manual_control_axes() == (0, 0, 500, 0)
    s.style = StickStyle.RATES
    msg = s.message(1, 0)
    assert msg.type_mask == 128 and msg.thrust == 0.5
    assert (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate) == (0, 0, 0)
    s.move_right(1.0, 0.0, 0.0)  # stick forward = nose down = negative pitch rate
    assert s.body_rates_frd_rad_s()[1] < 0
    with pytest.raises(ValueError, match="unknown stick axis"):
        s.nudge("elevator", 1, 0.0)
