"""Rate-loop gain design (paper 000 §4.3, §5.1) judged by poles, overshoot and settling."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.airframe import Airframe
from controllers.design import (
    DesignError,
    default_pid_gains,
    default_rate_gains,
    design_pi_rate,
    design_pi_rate_from_spec,
    design_rate_controller_meeting_spec,
    paper_design,
    plant_gain,
    second_order_from_spec,
    step_metrics,
)

AF = Airframe()
TS = 0.004


# --- the metric functions against textbook systems --------------------------------------


@settings(max_examples=25, deadline=None)
@given(zeta=st.floats(0.15, 0.85), omega=st.floats(1.0, 20.0))
def test_overshoot_matches_second_order_formula(zeta: float, omega: float) -> None:
    t = np.linspace(0.0, 12.0 / (zeta * omega), 20001)
    # Closed-form step response of ω²/(s² + 2ζωs + ω²).
    wd = omega * math.sqrt(1.0 - zeta**2)
    y = 1.0 - np.exp(-zeta * omega * t) / math.sqrt(1.0 - zeta**2) * np.sin(
        wd * t + math.acos(zeta)
    )
    expected = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))
    assert step_metrics(t, y, 1.0).overshoot_pct == pytest.approx(expected, abs=0.02)


@settings(max_examples=25, deadline=None)
@given(tau=st.floats(0.01, 5.0))
def test_settling_matches_first_order_formula(tau: float) -> None:
    t = np.linspace(0.0, 10.0 * tau, 10001)
    y = 1.0 - np.exp(-t / tau)
    m = step_metrics(t, y, 1.0)
    assert m.overshoot_pct == 0.0
    assert m.settling_5pct_s == pytest.approx(-math.log(0.05) * tau, rel=1e-4)


def test_unsettled_response_reports_infinite_settling() -> None:
    t = np.linspace(0.0, 1.0, 101)
    assert step_metrics(t, np.sin(20 * t), 1.0).settling_5pct_s == math.inf
    with pytest.raises(ValueError, match="final value"):
        step_metrics(t, t, 0.0)


# --- pole placement ----------------------------------------------------------------------


@settings(max_examples=25, deadline=None)
@given(
    zeta=st.floats(0.4, 2.0),
    omega=st.floats(0.5, 15.0),
    axis=st.sampled_from([0, 1, 2]),
    plant=st.sampled_from(["iva", "tangent"]),
)
def test_closed_loop_poles_land_on_reference_polynomial(
    zeta: float, omega: float, axis: int, plant: str
) -> None:
    d = design_pi_rate(AF, zeta, omega, axis, TS, plant=plant, motor_tau_s=0.0)  # type: ignore[arg-type]
    # Continuous: the characteristic polynomial is M_ref (eq. 20) itself.
    assert np.allclose(np.poly(d.poles_s).real, [1.0, 2 * zeta * omega, omega**2], rtol=1e-9)
    # Discrete: Tustin PI + ZOH plant differs from the Tustin image of M_ref only by the
    # half-sample shift between ZOH and Tustin of 1/s, a second-order effect in Ts.
    ref_z = np.poly(d.poles_z_tustin).real
    got_z = np.poly(d.poles_z).real
    assert np.max(np.abs(got_z - ref_z)) <= (2 * zeta * omega * TS) ** 2
    assert max(abs(p) for p in d.poles_z) < 1.0


def test_gains_follow_kp_2zeta_omega_over_theta() -> None:
    for axis in range(3):
        theta = plant_gain(AF, axis)
        d = design_pi_rate(AF, 0.8, 4.0, axis, TS)
        assert d.kp * theta == pytest.approx(2 * 0.8 * 4.0)
        assert d.ki * theta == pytest.approx(16.0)
    kappa = AF.theta_b_nm_per_unit2 / AF.theta_a_n_per_unit2
    assert plant_gain(AF, 0) == pytest.approx(2 * AF.arm_length_m / AF.inertia_kg_m2[0])
    assert plant_gain(AF, 2) == pytest.approx(4 * kappa / AF.inertia_kg_m2[2])


# --- paper 000 Table 1 and its hidden failure ------------------------------------------------


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_paper_design_has_table1_structure(axis: int) -> None:
    d = paper_design(AF, axis)
    assert d.ki_over_kp == pytest.approx(1.5)
    # Table 1: the Tustin-emulated parallel gains equal the continuous ones (DTG = CTG).
    assert d.kp_discrete == pytest.approx(d.kp, rel=1e-9)
    assert d.ki_discrete == pytest.approx(d.ki, rel=1e-9)
    assert d.zero_s == pytest.approx(-1.5)


def test_paper_procedure_maps_negligible_overshoot_and_one_second_to_zeta1_omega3() -> None:
    assert second_order_from_spec(1.0, 0.0) == pytest.approx((1.0, 3.0))
    d = design_pi_rate_from_spec(AF, 1.0, 0.0, 0)
    assert (d.zeta, d.omega_rad_s) == pytest.approx((1.0, 3.0))


def test_paper_design_fails_its_own_specification() -> None:
    d = paper_design(AF, 0)
    # Continuous (6s + 9)/(s + 3)²: y = 1 − e^{−3t} + 3t·e^{−3t}, peak e^{−2} at t = 2/3.
    assert d.overshoot_pct == pytest.approx(100 * math.exp(-2.0), abs=0.3)
    t_settle = scipy.optimize.brentq(lambda t: math.exp(-3 * t) * (3 * t - 1) - 0.05, 0.7, 3.0)
    assert d.settling_5pct_s == pytest.approx(t_settle, abs=0.02)
    assert d.overshoot_pct > 2.0
    assert d.settling_5pct_s > 1.0
    assert not d.meets(1.0, 2.0, with_lag=False)
    # The motor lag the paper neglects (Assumption 2) makes the overshoot worse.
    assert d.overshoot_pct_with_lag > d.overshoot_pct


@pytest.mark.parametrize("plant", ["iva", "tangent"])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_spec_design_meets_spec_with_and_without_motor_lag(plant: str, axis: int) -> None:
    d = design_rate_controller_meeting_spec(AF, 1.0, 2.0, TS, axis=axis, plant=plant)  # type: ignore[arg-type]
    assert d.overshoot_pct <= 2.0 and d.settling_5pct_s <= 1.0
    assert d.overshoot_pct_with_lag <= 2.0 and d.settling_5pct_s_with_lag <= 1.0
    # Dominant poles well below the motor bandwidth 1/τ.
    assert max(abs(p) for p in d.poles_s) < 0.25 / AF.motor_tau_s
    # The weighted zero sits on the double pole: the reference response is first order.
    assert d.zero_s == pytest.approx(d.poles_s[0].real, rel=1e-6)


def test_default_gains_give_the_same_loop_for_iva_and_tangent_plants() -> None:
    iva, pid = default_rate_gains(AF), default_pid_gains(AF)
    for axis in range(3):
        assert iva.kp[axis] * plant_gain(AF, axis, "iva") == pytest.approx(
            pid.kp[axis] * plant_gain(AF, axis, "tangent")
        )
        assert iva.ki[axis] * plant_gain(AF, axis, "iva") == pytest.approx(
            pid.ki[axis] * plant_gain(AF, axis, "tangent")
        )


def test_design_is_frame_independent_for_roll_pitch() -> None:
    x = design_rate_controller_meeting_spec(Airframe(frame="x"), axis=0)
    plus = design_rate_controller_meeting_spec(Airframe(frame="plus"), axis=0)
    assert x.kp == pytest.approx(plus.kp)  # eq. 12 holds for both frames by construction of G


# --- bad input -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        ((0.0, 3.0, 0), {}, "zeta"),
        ((-1.0, 3.0, 0), {}, "zeta"),
        ((1.0, 0.0, 0), {}, "omega"),
        ((1.0, math.nan, 0), {}, "omega"),
        ((1.0, 3.0, 3), {}, "axis"),
        ((1.0, 3.0, 0), {"setpoint_weight": 2.0}, "setpoint_weight"),
        ((1.0, 3.0, 0), {"plant": "linear"}, "plant"),
        ((1.0, 200.0, 0), {}, "too fast"),
    ],
)
def test_bad_design_inputs_raise(args: tuple[float, float, int], kwargs: dict, match: str) -> None:
    with pytest.raises(DesignError, match=match):
        design_pi_rate(AF, *args, **kwargs)


def test_unreachable_or_malformed_spec_raises() -> None:
    with pytest.raises(DesignError, match="unreachable"):
        design_rate_controller_meeting_spec(AF, settling_s=0.05)
    with pytest.raises(DesignError, match="overshoot"):
        design_rate_controller_meeting_spec(AF, overshoot_pct=-1.0)
    with pytest.raises(ValueError, match="settling_s"):
        design_rate_controller_meeting_spec(AF, settling_s=math.nan)
