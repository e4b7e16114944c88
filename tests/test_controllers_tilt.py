"""MPC_TILTMAX_AIR bounds the tilt the vehicle flies, also while the heading turns.

The position loop bounds the commanded tilt; the attitude law must then move the thrust
axis straight to it. With one quaternion error and a yaw gain below the tilt gains the
thrust axis left the great circle during a heading change (a 20° bound flew 45° on a
reposition with a 180° turn)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import tests.test_params_walk as walk
from controllers.attitude import AttitudeP, AttitudePGains, reduced_attitude_split
from controllers.frames import euler_to_quat, quat_multiply, quat_to_euler

angles = st.floats(-1.2, 1.2)


def _body_z_ned(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q.tolist()
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), w * w - x * x - y * y + z * z])


@settings(max_examples=200, deadline=None)
@given(r=angles, p=angles, y=st.floats(-3.1, 3.1), dr=angles, dp=angles, dy=st.floats(-3.1, 3.1))
def test_the_tilt_command_does_not_depend_on_the_heading_error(r, p, y, dr, dp, dy) -> None:
    """Yawing the target about its own thrust axis leaves the roll/pitch rates unchanged
    and the yaw part is a rotation about body z only."""
    q = euler_to_quat(r, p, y)
    qd = euler_to_quat(dr, dp, 0.0)
    qd_yawed = quat_multiply(qd.tolist(), euler_to_quat(0.0, 0.0, dy).tolist())
    tx0, ty0, _, _ = reduced_attitude_split(*q.tolist(), *qd.tolist())
    tx1, ty1, yw, yz = reduced_attitude_split(*q.tolist(), *np.asarray(qd_yawed).tolist())
    assert abs(tx0 - tx1) < 1e-9 and abs(ty0 - ty1) < 1e-9
    assert abs(yw * yw + yz * yz - 1.0) < 1e-9


@settings(max_examples=100, deadline=None)
@given(r=angles, p=angles, y=st.floats(-3.1, 3.1), dr=angles, dp=angles, dy=st.floats(-3.1, 3.1))
def test_the_thrust_axis_moves_along_the_great_circle_to_its_target(r, p, y, dr, dp, dy) -> None:
    """Integrating the law with a slow yaw gain: the thrust axis's angle to the target's
    falls monotonically and it never strays from the arc between start and target."""
    ap = AttitudeP(AttitudePGains(k_1_s=(6.5, 6.5, 1.0), rate_max_rad_s=(50.0, 50.0, 50.0)))
    q = euler_to_quat(r, p, y)
    qd = euler_to_quat(dr, dp, dy)
    z_d = _body_z_ned(qd)
    z0 = _body_z_ned(q)
    arc = math.acos(float(np.clip(np.dot(z0, z_d), -1.0, 1.0)))
    if arc > 2.5:  # near-opposite thrust axes have no unique shortest path
        return
    last = arc
    for _ in range(100):
        w = ap.update(q, qd)
        q = np.asarray(quat_multiply(q.tolist(), euler_to_quat(*(0.004 * np.array(w))).tolist()))
        q /= np.linalg.norm(q)
        z = _body_z_ned(q)
        ang_to_target = math.acos(float(np.clip(np.dot(z, z_d), -1.0, 1.0)))
        ang_from_start = math.acos(float(np.clip(np.dot(z, z0), -1.0, 1.0)))
        assert ang_to_target <= last + 1e-4
        # On the arc: the two angles add up to the arc's length.
        assert ang_to_target + ang_from_start <= arc + 2e-3
        last = ang_to_target


def _max_flown_tilt_deg(tilt_max_deg: float, yaw_rad: float | None) -> float:
    f = walk.Flight({}, {"MPC_TILTMAX_AIR": tilt_max_deg})
    f.airborne()
    f.ap.reposition(walk._north_east(42.4, 42.4, 2.5), yaw_rad, f.t)
    flown = 0.0
    for _ in range(2500):  # 10 s: the acceleration phase and the heading change
        f.tick()
        r, p, _ = quat_to_euler(f.v.state[6:10].tolist())
        flown = max(flown, math.degrees(math.acos(math.cos(r) * math.cos(p))))
    return flown


def test_mpc_tiltmax_air_bounds_the_flown_tilt_through_a_heading_change() -> None:
    # The attitude loop's overshoot (~1.5 % on a step) is the only margin allowed.
    for yaw in (None, math.pi, 1.5):
        flown = _max_flown_tilt_deg(20.0, yaw)
        print(f"MPC_TILTMAX_AIR 20°, heading {yaw}: flown {flown:.1f}°")
        assert flown <= 21.0


@settings(max_examples=100, deadline=None)
@given(r=angles, p=angles, y=st.floats(-3.1, 3.1), d=st.floats(-1.0, 1.0), yaw_only=st.booleans())
def test_pure_tilt_or_pure_yaw_errors_give_the_quaternion_law_rates(r, p, y, d, yaw_only) -> None:
    gains = AttitudePGains(k_1_s=(6.0, 5.0, 2.0), rate_max_rad_s=(50.0, 50.0, 50.0))
    split, single = AttitudeP(gains), AttitudeP(gains, tilt_priority=False)
    q = euler_to_quat(r, p, y)
    # A rotation about body z, or about an axis in the body x-y plane.
    c, s = math.cos(d / 2), math.sin(d / 2)
    offset = [c, 0.0, 0.0, s] if yaw_only else [c, s * 0.8, s * 0.6, 0.0]
    qd = np.asarray(quat_multiply(q.tolist(), offset))
    assert np.allclose(split.update(q, qd), single.update(q, qd), atol=1e-9)


def test_the_stack_splits_the_error_only_where_it_tilts_about_the_yaw_setpoint() -> None:
    from controllers.airframe import DEFAULT_AIRFRAME
    from controllers.stack import FlightStack, StackConfig

    stack = FlightStack(DEFAULT_AIRFRAME, StackConfig())
    assert stack.attitude_p.tilt_priority
    # Tilting about the measured yaw (paper 001's eq. 32) the target's thrust axis is not the
    # one the loop meant during a heading error: there the single quaternion error flies.
    stack.set_config(StackConfig(tilt_about_yaw_setpoint=False))
    assert not stack.attitude_p.tilt_priority
