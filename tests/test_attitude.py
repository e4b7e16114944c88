"""Attitude PD (eq. 33-36) and attitude-P, checked on J ω̇ = τ with the motor lag."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.airframe import Airframe
from controllers.attitude import (
    AttitudeP,
    AttitudePD,
    AttitudePDGains,
    AttitudePGains,
    AttitudeTarget,
    default_attitude_pd_gains,
    design_attitude_pd,
    torque_limits_frd_nm,
)
from controllers.frames import euler_to_quat, quat_multiply, quat_normalize, quat_to_euler

AF = Airframe()
DT = 0.004
J = np.array(AF.inertia_kg_m2)


def _simulate_pd(
    pd: AttitudePD, target: AttitudeTarget, t_end_s: float, tau_m_s: float = AF.motor_tau_s
) -> tuple[np.ndarray, np.ndarray]:
    """Linear eq. 26 per axis with a first-order torque lag, 1 kHz Euler substeps."""
    ang, rate, tau_act = np.zeros(3), np.zeros(3), np.zeros(3)
    angles, torques = [], []
    for _ in range(int(t_end_s / DT)):
        cmd = np.array(pd.update_euler(ang[0], ang[1], ang[2], rate, target))
        for _ in range(4):
            tau_act += (cmd - tau_act) * (0.001 / tau_m_s)
            rate += tau_act / J * 0.001
            ang += rate * 0.001
        angles.append(ang.copy())
        torques.append(cmd)
    return np.array(angles), np.array(torques)


def _settling_time(y: np.ndarray, final: float, band: float = 0.02) -> float:
    outside = np.nonzero(np.abs(y - final) > band * abs(final))[0]
    return 0.0 if len(outside) == 0 else (outside[-1] + 1) * DT


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_pd_10deg_step_settles_with_small_overshoot(axis: int) -> None:
    gains = default_attitude_pd_gains(AF)
    pd = AttitudePD(gains)
    ref = [0.0, 0.0, 0.0]
    ref[axis] = math.radians(10.0)
    angles, torques = _simulate_pd(pd, AttitudeTarget(*ref, thrust_n=AF.weight_n), 3.0)
    y = angles[:, axis]
    assert y[-1] == pytest.approx(ref[axis], rel=1e-3)
    assert y.max() <= 1.05 * ref[axis]
    assert _settling_time(y, ref[axis]) < 1.5
    others = [i for i in range(3) if i != axis]
    assert np.abs(angles[:, others]).max() < 1e-12  # decoupled axes stay still
    assert np.all(np.abs(torques) <= np.array(gains.torque_max_nm) + 1e-12)


def test_pd_design_places_the_requested_poles() -> None:
    j, tau = AF.inertia_kg_m2[0], AF.motor_tau_s
    kp, kd, p = design_attitude_pd(j, tau, 8.0, 0.9)
    poles = np.roots([tau * j, j, kd, kp])
    expected = np.roots(np.polymul([1.0, 2 * 0.9 * 8.0, 64.0], [1.0, p]))
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(expected), rtol=1e-9)
    assert np.all(poles.real < 0)


def test_pd_design_rejects_unreachable_bandwidth() -> None:
    with pytest.raises(ValueError, match="out of reach"):
        design_attitude_pd(AF.inertia_kg_m2[0], 0.05, 15.0, 0.9)


def test_pd_stays_stable_with_slower_motor() -> None:
    # 40 % slower motor than the design model: still converges.
    pd = AttitudePD(default_attitude_pd_gains(AF))
    angles, _ = _simulate_pd(pd, AttitudeTarget(0.1, -0.1, 0.2, AF.weight_n), 6.0, tau_m_s=0.07)
    np.testing.assert_allclose(angles[-1], [0.1, -0.1, 0.2], atol=2e-3)


def test_pd_large_step_respects_torque_limits() -> None:
    # Default limits leave the saturated error (0.6 rad) far from the torque limit,
    # so tighten them until eq. 36 bites.
    gains = replace(default_attitude_pd_gains(AF), torque_max_nm=(0.05, 0.05, 0.01))
    pd = AttitudePD(gains)
    _, torques = _simulate_pd(pd, AttitudeTarget(1.0, -1.0, 3.0, AF.weight_n), 1.0)
    assert np.all(np.abs(torques) <= np.array(gains.torque_max_nm) + 1e-12)
    assert np.any(np.isclose(np.abs(torques), gains.torque_max_nm))  # limits do bite


def test_pd_yaw_error_takes_short_way_across_pi() -> None:
    pd = AttitudePD(default_attitude_pd_gains(AF))
    # At ψ = 179°, target −179° lies 2° further positive.
    tau = pd.update_euler(
        0.0,
        0.0,
        math.radians(179),
        [0.0, 0.0, 0.0],
        AttitudeTarget(0.0, 0.0, math.radians(-179), AF.weight_n),
    )
    assert tau[2] > 0.0
    assert tau[2] == pytest.approx(pd.gains.kp_nm_rad[2] * math.radians(2.0), rel=1e-6)


def test_pd_quaternion_entry_matches_euler_entry() -> None:
    pd = AttitudePD(default_attitude_pd_gains(AF))
    target = AttitudeTarget(0.1, 0.2, -0.3, AF.weight_n)
    q = euler_to_quat(0.05, -0.02, 0.4)
    r, p, y = quat_to_euler(q.tolist())
    rate = np.array([0.1, -0.2, 0.3])
    assert pd.update(q, rate, target) == pytest.approx(pd.update_euler(r, p, y, rate, target))


def test_torque_limits_hold_collective_at_hover() -> None:
    for frame in ("plus", "x"):
        af = Airframe(frame=frame)
        lim = torque_limits_frd_nm(af)
        b = af.allocation_matrix()
        hover = np.full(4, af.weight_n / 4)
        for axis in range(3):
            delta = lim[axis] / np.abs(b[axis + 1]).sum()
            f = hover + delta * np.sign(b[axis + 1])
            wrench = b @ f
            assert wrench[0] == pytest.approx(af.weight_n)
            assert wrench[axis + 1] == pytest.approx(lim[axis])
            assert np.all(f >= -1e-12)
            assert np.all(f <= af.max_thrust_n() / 4 + 1e-12)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"kp_nm_rad": (-1.0, 1.0, 1.0)},
        {"kd_nm_s_rad": (1.0, math.nan, 1.0)},
        {"torque_max_nm": (1.0, 1.0, 0.0)},
        {"err_max_rad": (1.0, 1.0)},
    ],
)
def test_bad_pd_gains_rejected(kwargs: dict[str, tuple[float, ...]]) -> None:
    base: dict[str, tuple[float, ...]] = {
        "kp_nm_rad": (1.0, 1.0, 1.0),
        "kd_nm_s_rad": (1.0, 1.0, 1.0),
    }
    base.update(kwargs)
    with pytest.raises(ValueError):
        AttitudePDGains(**base)  # type: ignore[arg-type]


def test_bad_p_gains_rejected() -> None:
    with pytest.raises(ValueError, match="rate_max_rad_s"):
        AttitudePGains(rate_max_rad_s=(1.0, -1.0, 1.0))


@settings(max_examples=40, deadline=None)
@given(
    r=st.floats(-1.0, 1.0),
    p=st.floats(-1.0, 1.0),
    y=st.floats(-3.0, 3.0),
    dr=st.floats(-0.3, 0.3),
    dp=st.floats(-0.3, 0.3),
    dy=st.floats(-0.3, 0.3),
)
def test_attitude_p_rates_reduce_the_error(
    r: float, p: float, y: float, dr: float, dp: float, dy: float
) -> None:
    """Integrating the commanded body rates for a short time shrinks the rotation error."""
    ap = AttitudeP(AttitudePGains(k_1_s=(5.0, 5.0, 5.0), rate_max_rad_s=(50.0, 50.0, 50.0)))
    q = euler_to_quat(r, p, y)
    qd = quat_multiply(q.tolist(), euler_to_quat(dr, dp, dy).tolist())  # offset in body axes

    def angle(a: np.ndarray, b: np.ndarray) -> float:
        return 2.0 * math.acos(min(1.0, abs(float(np.dot(a, b)))))

    e0 = angle(q, qd)
    for _ in range(50):
        w = ap.update(q, qd)
        # q̇ = ½ q ⊗ (0, ω): body rates.
        q = quat_normalize((q + 0.5 * 0.004 * quat_multiply(q.tolist(), [0.0, *w])).tolist())
    assert angle(q, qd) <= 0.5 * e0 + 1e-6


def test_attitude_p_short_way_and_limits() -> None:
    gains = AttitudePGains(k_1_s=(6.0, 6.0, 3.0), rate_max_rad_s=(1.0, 1.0, 0.8))
    ap = AttitudeP(gains)
    # A 350° yaw is −10°: short way is negative, and q and −q are the same attitude.
    q = euler_to_quat(0, 0, 0)
    for qd in (euler_to_quat(0, 0, math.radians(350)), -euler_to_quat(0, 0, math.radians(-10))):
        w = ap.update(q, qd)
        assert w[2] == pytest.approx(-3.0 * 2 * math.sin(math.radians(5)), rel=1e-9)
    w = ap.update(q, euler_to_quat(1.0, -1.0, 1.0))
    assert all(abs(w[i]) <= gains.rate_max_rad_s[i] + 1e-12 for i in range(3))
