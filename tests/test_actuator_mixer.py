"""Inverse actuator model (paper 000 eq. 4, 6-7), input decoupling (eq. 10-12), wrench mixer."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.actuator import InverseActuator, f_a, l_iva
from controllers.airframe import Airframe
from controllers.mixer import (
    PAPER_G_PLUS,
    PAPER_H,
    InputDecoupling,
    WrenchMixer,
    decoupling_matrices,
)

FRAMES = ("plus", "x")


# --- L_IVA -------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    u_above=st.floats(0.0, 200.0),
    theta_a=st.floats(1e-5, 1e-2),
    theta_c=st.floats(0.0, 1000.0),
)
def test_inverse_of_actuator_is_identity_on_commands(
    u_above: float, theta_a: float, theta_c: float
) -> None:
    u = theta_c + u_above
    assert l_iva(f_a(u, theta_a, theta_c), theta_a, theta_c) == pytest.approx(u, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(force=st.floats(0.0, 50.0), theta_a=st.floats(1e-5, 1e-2), theta_c=st.floats(0.0, 1e3))
def test_actuator_after_inverse_reproduces_force(
    force: float, theta_a: float, theta_c: float
) -> None:
    """Eq. 7: L_IVA ∘ f_AF ≡ 1 read the other way round, force → PPM → force."""
    assert f_a(l_iva(force, theta_a, theta_c), theta_a, theta_c) == pytest.approx(
        force, rel=1e-9, abs=1e-12
    )


def test_torque_map_through_inverse_is_the_coefficient_ratio() -> None:
    """Eq. 8: applied to the torque map, L_IVA yields M = (θb/θa)·u_s, linear in u_s."""
    af = Airframe()
    for force in (0.5, 1.0, 3.0):
        u = l_iva(force, af.theta_a_n_per_unit2, af.theta_c_unit)
        m = f_a(u, af.theta_b_nm_per_unit2, af.theta_c_unit)
        assert m / force == pytest.approx(af.theta_b_nm_per_unit2 / af.theta_a_n_per_unit2)


def test_negative_force_request_maps_to_dead_band_and_bad_theta_rejected() -> None:
    assert l_iva(-1.0, 7.3e-4, 5.0) == 5.0
    with pytest.raises(ValueError, match="θ̃a"):
        l_iva(1.0, 0.0, 0.0)


@pytest.mark.parametrize("battery_v", [10.5, 11.0, 12.6])
def test_voltage_compensation_delivers_requested_force_on_a_sagging_battery(
    battery_v: float,
) -> None:
    af = Airframe()
    want = [1.0, 2.0, 3.0, 4.0]
    true_theta_a = af.theta_a(battery_v)
    for comp in (False, True):
        ppm = InverseActuator(af, voltage_compensation=comp).command(want, battery_v)
        got = [f_a(float(u), true_theta_a, af.theta_c_unit) for u in ppm]
        expected_ratio = 1.0 if comp else af.voltage_factor(battery_v)
        assert np.allclose(np.array(got) / np.array(want), expected_ratio)


def test_inverse_actuator_clamps_to_ppm_range() -> None:
    af = Airframe(theta_c_unit=10.0)
    ppm = InverseActuator(af).command([-1.0, 0.0, 1e6, 1.0], 12.0)
    assert ppm[0] == ppm[1] == af.u_min_unit
    assert ppm[2] == af.u_max_unit
    assert af.u_min_unit < ppm[3] < af.u_max_unit
    with pytest.raises(ValueError, match="battery voltage"):
        InverseActuator(af, voltage_compensation=True).command([1.0] * 4, float("nan"))


# --- L_I -------------------------------------------------------------------------------


def test_derived_plus_decoupling_is_the_papers_g_and_h() -> None:
    g, h = decoupling_matrices(Airframe(frame="plus"))
    assert np.array_equal(g, PAPER_G_PLUS)
    assert np.allclose(h, PAPER_H)


@pytest.mark.parametrize("frame", FRAMES)
def test_decoupling_gives_eq12_through_allocation_matrix(frame: str) -> None:
    """A·(G u_r + H u_r0) = (4u_r0, 2l·u_r1, 2l·u_r2, 4κ·u_r3) for both frames."""
    af = Airframe(frame=frame)  # type: ignore[arg-type]
    g, h = decoupling_matrices(af)
    a = af.allocation_matrix()
    arm = af.arm_length_m
    kappa = af.theta_b_nm_per_unit2 / af.theta_a_n_per_unit2
    expected = np.zeros((4, 4))
    expected[0, 0] = 4.0
    expected[1:, 1:] = np.diag([2 * arm, 2 * arm, 4 * kappa])
    assert np.allclose(a @ np.hstack([h, g]), expected, atol=1e-12)


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_step_on_one_reference_moves_only_its_rate_on_linear_model(frame: str, axis: int) -> None:
    """Eq. 3/9 with the allocation matrix: u_ri alone accelerates ω_i only."""
    af = Airframe(frame=frame)  # type: ignore[arg-type]
    dec = InputDecoupling(af)
    a_tau = af.allocation_matrix()[1:]
    inv_i = 1.0 / np.array(af.inertia_kg_m2)
    u_r = [0.0, 0.0, 0.0]
    u_r[axis] = 0.7
    omega = np.zeros(3)
    for _ in range(250):
        u_s = np.array(dec.apply(2.9, *u_r))
        omega = omega + 0.004 * inv_i * (a_tau @ u_s)
    others = [i for i in range(3) if i != axis]
    assert abs(omega[axis]) > 1.0
    assert np.all(np.abs(omega[others]) <= 1e-12 * abs(omega[axis]))


# --- wrench mixer ------------------------------------------------------------------------

torque_st = st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-1, 1))


@pytest.mark.parametrize("frame", FRAMES)
def test_mixer_reproduces_feasible_wrench_exactly(frame: str) -> None:
    af = Airframe(frame=frame)  # type: ignore[arg-type]
    mixer = WrenchMixer(af)
    f = mixer.mix(af.weight_n, [0.05, -0.08, 0.02])
    assert np.allclose(mixer.wrench(f), [af.weight_n, 0.05, -0.08, 0.02], atol=1e-12)


@settings(max_examples=80, deadline=None)
@given(thrust=st.floats(-5.0, 40.0), torque=torque_st, frame=st.sampled_from(FRAMES))
def test_mixer_stays_in_range_and_keeps_roll_pitch_direction(
    thrust: float, torque: tuple[float, float, float], frame: str
) -> None:
    af = Airframe(frame=frame)  # type: ignore[arg-type]
    mixer = WrenchMixer(af)
    f_max = mixer.max_motor_thrust_n()
    f = mixer.mix(thrust, torque)
    assert np.all(f >= 0.0) and np.all(f <= f_max + 1e-12)
    _, tx, ty, tz = mixer.wrench(f)
    # Roll/pitch direction is never rotated, only shortened.
    assert tx * torque[1] - ty * torque[0] == pytest.approx(0.0, abs=1e-9)
    assert math.hypot(tx, ty) <= math.hypot(torque[0], torque[1]) + 1e-9
    assert abs(tz) <= abs(torque[2]) + 1e-9 and tz * torque[2] >= -1e-12


@settings(max_examples=60, deadline=None)
@given(thrust=st.floats(0.0, 40.0), torque=torque_st, frame=st.sampled_from(FRAMES))
def test_mixer_gives_up_collective_before_roll_pitch_torque(
    thrust: float, torque: tuple[float, float, float], frame: str
) -> None:
    af = Airframe(frame=frame)  # type: ignore[arg-type]
    mixer = WrenchMixer(af)
    f_max = mixer.max_motor_thrust_n()
    # Roll/pitch alone fits the motor range when its differential spans ≤ f_max.
    rp_only = mixer.mix(2.0 * f_max, (torque[0], torque[1], 0.0))
    _, tx0, ty0, _ = mixer.wrench(rp_only)
    fits = math.isclose(tx0, torque[0], abs_tol=1e-9) and math.isclose(ty0, torque[1], abs_tol=1e-9)
    _, tx, ty, _ = mixer.wrench(mixer.mix(thrust, torque))
    if fits:
        assert tx == pytest.approx(torque[0], abs=1e-9)
        assert ty == pytest.approx(torque[1], abs=1e-9)


def test_mixer_rejects_non_finite_wrench() -> None:
    mixer = WrenchMixer(Airframe())
    with pytest.raises(ValueError, match="finite"):
        mixer.mix(float("nan"), [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="max_motor_thrust_n"):
        mixer.mix(10.0, [0.0, 0.0, 0.0], max_motor_thrust_n=0.0)
