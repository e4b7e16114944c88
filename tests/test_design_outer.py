"""The outer loops are designed from OuterLoopSpec and checked on the linear cascade."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from controllers.airframe import DEFAULT_AIRFRAME, load_airframe
from controllers.design import DesignError, default_attitude_p_gains
from controllers.outer_design import design_outer_loops
from controllers.position import OuterLoopSpec, default_altitude_gains, default_horizontal_gains
from controllers.setpoints import TrajectorySetpoint
from controllers.stack import FlightStack, StackConfig
from sitl.environment import Environment, Wind
from sitl.plant import I_POS, BatteryConfig, Plant
from sitl.sim import Rates, Simulation


@pytest.mark.parametrize("name", ["default", "paper000", "paper001"])
def test_the_default_outer_loops_meet_their_damping_on_the_cascade(name: str) -> None:
    airframe = DEFAULT_AIRFRAME if name == "default" else load_airframe(name)
    d = design_outer_loops(airframe)
    spec = OuterLoopSpec()
    k = d.attitude_gain_1_s
    assert d.horizontal.natural_freq_rad_s == pytest.approx(spec.horizontal_bandwidth_fraction * k)
    for axis in (d.horizontal, d.altitude):
        assert axis.dominant_damping >= 0.7
        assert all(p.real < 0 for p in axis.poles_s)
        assert math.isfinite(axis.step_settling_5pct_s)
        # The observer takes a disturbance step with less error than the PID alone.
        assert axis.disturbance_peak_m_per_m_s2 < 0.6 * axis.disturbance_peak_no_observer_m_per_m_s2


def test_a_horizontal_loop_too_close_to_the_attitude_loop_is_refused() -> None:
    # 0.4 K drags the attitude loop's pair below damping 0.7: two overshoots per manoeuvre.
    fast = OuterLoopSpec(horizontal_bandwidth_fraction=0.4)
    with pytest.raises(DesignError, match="horizontal loop: dominant damping"):
        design_outer_loops(DEFAULT_AIRFRAME, fast)
    assert design_outer_loops(DEFAULT_AIRFRAME, fast, check=False).horizontal.dominant_damping < 0.7


def test_the_integrators_and_the_observer_can_carry_the_design_wind() -> None:
    d = design_outer_loops(DEFAULT_AIRFRAME)
    load_h, load_v = d.design_wind_load_m_s2
    assert load_h > 3.0 and load_v > 1.0  # a 10 m/s wind is a real load on this airframe
    assert d.integral_authority_m_s2[0] >= load_h and d.integral_authority_m_s2[1] >= load_v
    assert d.observer_authority_m_s2[0] >= load_h and d.observer_authority_m_s2[1] >= load_v


def test_the_run_time_gains_follow_the_attitude_gain_they_are_given() -> None:
    k = default_attitude_p_gains(DEFAULT_AIRFRAME).k_1_s[0]
    assert default_horizontal_gains() == default_horizontal_gains(k, airframe=DEFAULT_AIRFRAME)
    slow = default_horizontal_gains(k / 2, airframe=DEFAULT_AIRFRAME)
    fast = default_horizontal_gains(k, airframe=DEFAULT_AIRFRAME)
    assert (
        slow.kp_1_s2 < fast.kp_1_s2
        and slow.observer_bandwidth_rad_s < fast.observer_bandwidth_rad_s
    )
    alt = default_altitude_gains(DEFAULT_AIRFRAME, k)
    assert alt.observer_bandwidth_rad_s > 0 and alt.integral_max_m_s * alt.ki_1_s3 == pytest.approx(
        0.5 * DEFAULT_AIRFRAME.gravity_m_s2
    )


def _hover_in_steady_wind(observer: bool, seconds: float) -> tuple[np.ndarray, FlightStack]:
    af = DEFAULT_AIRFRAME
    plant = Plant(af, BatteryConfig(fixed_voltage_v=12.0))
    stack = FlightStack(af, StackConfig())
    if not observer:
        pos = stack.position
        pos.horizontal.set_gains(
            dataclasses.replace(pos.horizontal.gains, observer_bandwidth_rad_s=0.0)
        )
        pos.altitude.set_gains(
            dataclasses.replace(pos.altitude.gains, observer_bandwidth_rad_s=0.0)
        )
    ref = np.array([0.0, 0.0, -5.0])
    sp = TrajectorySetpoint(ref, np.zeros(3), np.zeros(3), 0.0, 0.0)
    env = Environment(wind=Wind((10.0, 0.0, 0.0), rng=np.random.default_rng(0)))
    sim = Simulation(
        plant, lambda _t, est: stack.update(est, sp), plant.hover_state((0.0, 0.0, -5.0)), env,
        rates=Rates(),
    )  # fmt: skip
    worst = 0.0
    for _ in range(round(seconds / 0.5)):
        sim.run_for(0.5)
        worst = max(worst, float(np.linalg.norm(sim.state[I_POS] - ref)))
    return np.array([worst, float(np.linalg.norm(sim.state[I_POS] - ref))]), stack


def test_the_observer_halves_the_excursion_of_a_wind_switched_on_and_holds_the_point() -> None:
    with_obs, stack = _hover_in_steady_wind(True, 15.0)
    without, _ = _hover_in_steady_wind(False, 15.0)
    print(
        f"10 m/s wind step: peak {with_obs[0]:.3f} m with the observer, {without[0]:.3f} m without"
    )
    assert with_obs[0] < 0.6 * without[0]
    assert with_obs[1] < 0.02  # back on the point: the estimate carries the load, not an error
    d_n, _, d_d = stack.position.disturbance_ned_m_s2
    load_h, load_v = design_outer_loops(DEFAULT_AIRFRAME).design_wind_load_m_s2
    # The estimate is the wind's load, as the linear drag model predicts it (within the
    # translational lift and body drag the model leaves out).
    assert d_n == pytest.approx(load_h, rel=0.3) and d_d == pytest.approx(load_v, rel=0.5)
