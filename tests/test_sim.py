"""Lockstep simulation: pacing never changes the result; the seed alone decides it."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.airframe import DEFAULT_AIRFRAME
from controllers.setpoints import VehicleEstimate
from sitl.clock import Pacer, SimClock
from sitl.environment import PAPER001_HELIX_DISTURBANCES, Environment, Wind
from sitl.plant import BatteryConfig, Plant
from sitl.sim import Rates, Recorder, Simulation, run_paced


class DampedTrim:
    """Hover trim with a little rate damping: closed loop, so tiny differences grow."""

    def __init__(self) -> None:
        self.u_hover = DEFAULT_AIRFRAME.hover_command_unit()

    def __call__(self, t_s: float, est: VehicleEstimate) -> np.ndarray:
        p, q, r = est.rate_frd_rad_s
        k = 2.0
        return self.u_hover + k * np.array([q - r, -p + r, -q - r, p + r])


def make_sim(seed: int) -> Simulation:
    plant = Plant(DEFAULT_AIRFRAME, BatteryConfig(), ground_down_m=0.0)
    rng = np.random.default_rng(seed)
    env = Environment(
        *PAPER001_HELIX_DISTURBANCES,
        wind=Wind((1.0, 0.5, 0.0), turbulence_std_m_s=0.8, correlation_time_s=0.5, rng=rng),
    )
    w = DEFAULT_AIRFRAME.hover_command_unit() - DEFAULT_AIRFRAME.theta_c_unit
    state0 = plant.initial_state(pos_ned_m=(0.0, 0.0, -5.0), motor_w_unit=[w] * 4)
    return Simulation(plant, DampedTrim(), state0, environment=env, clock=SimClock())


def trajectory(sim: Simulation, duration_s: float, pacer: Pacer | None) -> np.ndarray:
    rec = Recorder(round(duration_s * 250) + 1)
    if pacer is None:
        sim.run_for(duration_s, rec)
    else:
        run_paced(sim, duration_s, pacer, recorder=rec)
    return np.vstack([rec.state[: rec.n], sim.state])


@pytest.mark.parametrize("speed", [None, 1.0, 5.0])
def test_every_pacing_mode_gives_a_bit_identical_trajectory(speed: float | None) -> None:
    duration_s = 0.4
    reference = trajectory(make_sim(seed=7), duration_s, pacer=None)
    paced = trajectory(make_sim(seed=7), duration_s, pacer=Pacer(speed))
    assert np.array_equal(reference, paced)


def test_same_seed_same_flight_other_seed_other_flight() -> None:
    a = trajectory(make_sim(seed=1), 1.0, None)
    b = trajectory(make_sim(seed=1), 1.0, None)
    c = trajectory(make_sim(seed=2), 1.0, None)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_sim_clock_advances_by_exactly_one_control_period_per_tick() -> None:
    sim = make_sim(0)
    for _ in range(250):
        sim.tick()
    assert sim.clock.now_us() == 1_000_000


def test_failed_motor_produces_no_thrust() -> None:
    sim = make_sim(0)
    sim.motor_health = np.array([0.0, 1.0, 1.0, 1.0])
    for _ in range(250):  # 1 s = 20 motor time constants
        sim.tick()
    thrusts = sim.plant.motor_thrusts_n(sim.state)
    assert thrusts[0] < 1e-9
    assert thrusts[1] > 0.0


@pytest.mark.parametrize(("physics_hz", "control_hz"), [(1000, 300), (0, 250), (1000, -1)])
def test_rates_reject_non_lockstep_ratios(physics_hz: int, control_hz: int) -> None:
    with pytest.raises(ValueError):
        Rates(physics_hz=physics_hz, control_hz=control_hz)
